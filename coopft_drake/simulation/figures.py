"""Figures of one run (analogues of the paper's Figs 3 and 4)."""

from pathlib import Path

import numpy as np


def write_figures(fig_dir: Path, data: dict, scenario) -> list:
    """Writes ``load_pose.png`` (load pose vs desired, Fig 3) and ``squeeze.png`` (Fig 4)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    written = []
    t = data["true_time"]
    pose, want = data["load_pose_true"], data["load_pose_desired"]
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 6))
    for k, (ax, label) in enumerate(zip(axes, ("x [m]", "y [m]", "theta [rad]"), strict=True)):
        ax.plot(t, pose[:, k], label="load")
        ax.plot(t, want[:, k], "--", label="desired")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"Load pose ({scenario.plant.arms} arms, load {scenario.plant.load_mass} kg)")
    fig.tight_layout()
    fig.savefig(fig_dir / "load_pose.png", dpi=110)
    plt.close(fig)
    written.append(fig_dir / "load_pose.png")

    ts = data["time"]
    sq = data["squeeze_wrench"]
    m = scenario.plant.arms
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 6))
    for k, (ax, label) in enumerate(zip(axes, ("fx [N]", "fy [N]", "mz [N m]"), strict=True)):
        for i in range(m):
            ax.plot(ts, sq[:, 3 * i + k] if len(sq) else np.zeros(0), label=f"arm {i + 1}")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Squeeze components of the wrist wrenches (world axes)")
    fig.tight_layout()
    fig.savefig(fig_dir / "squeeze.png", dpi=110)
    plt.close(fig)
    written.append(fig_dir / "squeeze.png")
    return written
