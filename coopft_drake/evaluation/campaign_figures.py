"""Figures of a Table 1 campaign: detection-time histogram and kind confusion matrices."""

from pathlib import Path

import numpy as np

from coopft_drake.evaluation import counting


def write_campaign_figures(fig_dir: Path, records: list, result: dict) -> list:
    """``detection_times.png`` (first declaration - onset, per set and kind) and ``confusion.png`` (injected
    kind against the first declared kind after the onset, one matrix per set). Returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    sets = [s["set"] for s in result["sets"]]
    written = []

    fig, axes = plt.subplots(1, len(sets), figsize=(4.2 * len(sets), 3.4), squeeze=False, sharey=True)
    all_delays = [d for r in records for ds in counting.detection_delays([r]).values() for d in ds]
    top = max([0.5, *all_delays])
    bins = np.linspace(0.0, top, 21)
    for ax, s in zip(axes[0], result["sets"], strict=True):
        delays = counting.detection_delays([r for r in records if r["set"] == s["set"]])
        kinds = [k for k in counting.KINDS if k in delays]
        if kinds:
            ax.hist([delays[k] for k in kinds], bins=bins, stacked=True, label=kinds)
        if s["mtd"] is not None:
            ax.axvline(s["mtd"], color="k", linestyle="--", linewidth=1.0, label="MTD")
        ax.axvline(s["paper"]["mtd"], color="r", linestyle=":", linewidth=1.0, label="paper's MTD")
        ax.legend(loc="best", fontsize=8)
        ax.set_title(f"set {s['set']} ({s['load_mass']} kg): MTD {_fmt_mtd(s)} (paper {s['paper']['mtd']} s)", fontsize=9)
        ax.set_xlabel("first declaration - onset [s]")
        ax.grid(True, alpha=0.3)
    axes[0][0].set_ylabel("runs")
    fig.tight_layout()
    fig.savefig(fig_dir / "detection_times.png", dpi=110)
    plt.close(fig)
    written.append(fig_dir / "detection_times.png")

    fig, axes = plt.subplots(1, len(sets), figsize=(4.2 * len(sets), 3.6), squeeze=False)
    for ax, s in zip(axes[0], result["sets"], strict=True):
        conf = s["confusion"]
        rows = list(conf)
        cols = list(conf[rows[0]]) if rows else []
        m = np.array([[conf[r][c] for c in cols] for r in rows], dtype=float).reshape(len(rows), len(cols))
        ax.imshow(m, cmap="Blues", vmin=0)
        for i in range(len(rows)):
            for j in range(len(cols)):
                dark = m[i, j] > 0.6 * m.max()
                ax.text(j, i, f"{int(m[i, j])}", ha="center", va="center", fontsize=9, color="w" if dark else "k")
        ax.set_xticks(range(len(cols)), cols)
        ax.set_yticks(range(len(rows)), rows)
        ax.set_xlabel("first declared after the onset")
        ax.set_ylabel("injected")
        ax.set_title(f"set {s['set']} ({s['load_mass']} kg)", fontsize=9)
    fig.tight_layout()
    fig.savefig(fig_dir / "confusion.png", dpi=110)
    plt.close(fig)
    written.append(fig_dir / "confusion.png")
    return written


def _fmt_mtd(s: dict) -> str:
    return "–" if s["mtd"] is None else f"{s['mtd']:.3f} s"
