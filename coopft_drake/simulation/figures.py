"""Figures of one run (analogues of the paper's Figs 3 and 4)."""

from pathlib import Path

import numpy as np


def _mark_events(ax, onsets, detections, label=False):
    """Dotted vertical lines: a = fault onset, b = first detection (as in the paper's Figs 3 and 6)."""
    for t in onsets:
        ax.axvline(t, color="k", linestyle=":", linewidth=1.0, label="onset (a)" if label else None)
    for t in detections[:1]:
        ax.axvline(t, color="r", linestyle=":", linewidth=1.0, label="detection (b)" if label else None)


def write_figures(fig_dir: Path, data: dict, scenario, summary=None) -> list:
    """Writes ``load_pose.png`` (load pose vs desired, Figs 3 and 6), ``squeeze.png`` (Fig 4),
        ``residuals.png`` when the neural FDI ran (Fig 5) and, when a sensor fault was injected,
        ``sensor_fault.png`` (the faulty joint's reading, its correction, truth). A ``run_id`` in ``summary`` is
    written into each PNG's metadata (text key ``coopft_run_id``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    written = []
    run_id = (summary or {}).get("run_id")
    png_meta = {"coopft_run_id": str(run_id)} if run_id else None  # which run of a directory the PNGs are
    t = data["true_time"]
    pose, want = data["load_pose_true"], data["load_pose_desired"]
    onsets = sorted({f.onset for f in scenario.faults})
    detections = [d["time"] for d in (summary or {}).get("detections", [])]
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 6))
    for k, (ax, label) in enumerate(zip(axes, ("x [m]", "y [m]", "theta [rad]"), strict=True)):
        ax.plot(t, pose[:, k], label="load")
        ax.plot(t, want[:, k], "--", label="desired")
        _mark_events(ax, onsets, detections, label=(k == 0))
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"Load pose ({scenario.plant.arms} arms, load {scenario.plant.load_mass} kg)")
    fig.tight_layout()
    fig.savefig(fig_dir / "load_pose.png", dpi=110, metadata=png_meta)
    plt.close(fig)
    written.append(fig_dir / "load_pose.png")

    ts = data["time"]
    sq = data["squeeze_wrench"]
    m = scenario.plant.arms
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 6))
    for k, (ax, label) in enumerate(zip(axes, ("fx [N]", "fy [N]", "mz [N m]"), strict=True)):
        for i in range(m):
            ax.plot(ts, sq[:, 3 * i + k] if len(sq) else np.zeros(0), label=f"arm {i + 1}")
        _mark_events(ax, onsets, detections)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Squeeze components of the wrist wrenches (world axes)")
    fig.tight_layout()
    fig.savefig(fig_dir / "squeeze.png", dpi=110, metadata=png_meta)
    plt.close(fig)
    written.append(fig_dir / "squeeze.png")

    if "residual" in data and len(data["residual"]):
        # Fig 5: the residual components until the detection (all of them when none)
        tr, res = data["residual_time"], data["residual"]
        t_end = detections[0] if detections else tr[-1]
        sel = tr <= t_end + 1e-9
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for j in range(res.shape[1]):
            ax.plot(tr[sel], res[sel, j], label=f"arm {j // 3 + 1} joint {j % 3 + 1}")
        _mark_events(ax, onsets, detections)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("residual r = q̇ - MLP [rad/s]")
        ax.set_title("Neural FDI residuals (eq 12) until the detection")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7, ncol=2)
        fig.tight_layout()
        fig.savefig(fig_dir / "residuals.png", dpi=110, metadata=png_meta)
        plt.close(fig)
        written.append(fig_dir / "residuals.png")

    sensor = [f for f in scenario.faults if f.kind in ("JPF", "JVF")]
    if sensor:
        f = sensor[0]
        idx = 3 * (f.arm - 1) + (f.joint - 1)
        pos = f.kind == "JPF"
        key, corr, true, unit = (
            ("joint_position_measured", "joint_position_corrected", "q_true", "rad")
            if pos
            else ("joint_velocity_estimated", "joint_velocity_corrected", "v_true", "rad/s")
        )
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(data["true_time"], data[true][:, idx], label="true")
        ax.plot(data["time"], data[key][:, idx], ".", markersize=3, label="reading")
        ax.plot(data[f"{corr}_time"], data[corr][:, idx], "-", label="used by the controller (FDI-corrected)")
        _mark_events(ax, [f.onset], detections)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"arm {f.arm} joint {f.joint} [{unit}]")
        ax.set_title(f"{f.kind} ({f.mode}, magnitude {f.magnitude:g})")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        fig.savefig(fig_dir / "sensor_fault.png", dpi=110, metadata=png_meta)
        plt.close(fig)
        written.append(fig_dir / "sensor_fault.png")
    return written
