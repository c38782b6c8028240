"""Figures of one run (analogues of the paper's Figs 3 and 4) and its top-down animation."""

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
    ``sensor_fault.png`` (the faulty joint's reading, its correction, truth) and, with ``replay: true``,
    ``animation.gif`` (:func:`write_animation`). A ``run_id`` in ``summary`` is written into each PNG's
    metadata (text key ``coopft_run_id``)."""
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
    if scenario.replay:  # drawing the GIF costs about what the PNGs cost: only when views were asked for
        written.append(write_animation(fig_dir / "animation.gif", data, scenario, summary))
    return written


ANIMATION_MAX_FRAMES = 100
"""Frames of ``animation.gif`` at most (spread evenly over the run)."""
ANIMATION_FPS = 10.0
"""[frames/s] of ``animation.gif``'s playback and, up to ANIMATION_MAX_FRAMES, of its sampling."""


def arm_points(q: np.ndarray, geometry) -> np.ndarray:
    """(m, 4, 2) base and the three joint-chain points (joints 2, 3, wrist) of each arm at stacked joint
    angles ``q`` (the planar direct kinematics of eq 4: cumulative angles from the base yaw)."""
    m = geometry.num_arms
    pts = np.zeros((m, 4, 2))
    for i in range(m):
        bx, by, yaw = geometry.bases[i]
        a = yaw + np.cumsum(q[3 * i : 3 * i + 3])
        steps = geometry.link_lengths[:, None] * np.stack([np.cos(a), np.sin(a)], axis=1)
        pts[i] = np.vstack([[bx, by], [bx, by] + np.cumsum(steps, axis=0)])
    return pts


def write_animation(path: Path, data: dict, scenario, summary=None) -> Path:
    """Writes ``path`` (animation.gif): the run seen from above, drawn with matplotlib from the logs
    (``q_true``/``true_time``, ``load_pose_desired``, the declarations of ``summary["detections"]``):
    the arms as polylines, the load's pose (a bar along its x axis between the grasps) and the desired
    one dashed, a declared fault's joint marked in red from its declaration, the time in the title. At
    most ANIMATION_MAX_FRAMES frames at ANIMATION_FPS (the same figure as ``replay.html``, for readers
    who stay in a notebook or a file browser)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from coopft_drake.plant.cooperative import default_geometry
    from coopft_drake.simulation.visualization import top_down_view

    geometry = default_geometry(scenario.plant)
    t_log, q_log = np.asarray(data["true_time"]), np.asarray(data["q_true"])
    desired, pose_true = np.asarray(data["load_pose_desired"]), np.asarray(data["load_pose_true"])
    n = int(min(ANIMATION_MAX_FRAMES, max(1, np.floor(t_log[-1] * ANIMATION_FPS) + 1))) if len(t_log) else 1
    rows = np.linspace(0, max(len(t_log) - 1, 0), n).round().astype(int)
    detections = [d for d in (summary or {}).get("detections", []) if d.get("arm") and d.get("joint")]
    half_bar = float(np.max(np.linalg.norm(geometry.grasps[:, :2], axis=1)))  # load origin to a grasp

    fig, ax = plt.subplots(figsize=(4.0, 3.0), dpi=80)
    center, half_x, half_y = top_down_view(geometry)
    ax.set_xlim(center[0] - half_x, center[0] + half_x)
    ax.set_ylim(center[1] - half_y, center[1] + half_y)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{scenario.plant.arms} arms, seen from above", fontsize=9)
    style = {"animated": True}  # drawn per frame over the static background (blitting)
    arms = [ax.plot([], [], "-o", color="#cc7f19", linewidth=3, markersize=3, **style)[0] for _ in range(geometry.num_arms)]
    (want,) = ax.plot([], [], "--", color="#1ab233", linewidth=2, alpha=0.6, label="desired load", **style)
    (load,) = ax.plot([], [], "-", color="#1ab233", linewidth=4, label="load", **style)
    (fault,) = ax.plot([], [], "o", color="red", markersize=8, label="declared fault", **style)
    clock = ax.text(0.02, 0.95, "", transform=ax.transAxes, fontsize=8, va="top", **style)
    ax.legend(handles=[load, want, fault], loc="upper right", fontsize=6)
    fig.tight_layout()
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)

    def bar(pose):
        x, y, th = pose
        d = half_bar * np.array([np.cos(th), np.sin(th)])
        return [x - d[0], x + d[0]], [y - d[1], y + d[1]]

    frames = []
    for r in rows:
        t = float(t_log[r]) if len(t_log) else 0.0
        pts = arm_points(q_log[r], geometry) if len(q_log) else np.zeros((geometry.num_arms, 4, 2))
        for i, line in enumerate(arms):
            line.set_data(pts[i, :, 0], pts[i, :, 1])
        load.set_data(*bar(pose_true[r]))
        want.set_data(*bar(desired[r]))
        marks = [pts[d["arm"] - 1, d["joint"] - 1] for d in detections if d["time"] <= t + 1e-9]
        fault.set_data([p[0] for p in marks], [p[1] for p in marks])
        clock.set_text(f"t = {t:.2f} s")
        canvas.restore_region(background)
        for artist in (*arms, want, load, fault, clock):
            ax.draw_artist(artist)
        rgb = Image.frombuffer("RGBA", canvas.get_width_height(), bytes(canvas.buffer_rgba())).convert("RGB")
        frames.append(rgb.quantize(colors=32))
    plt.close(fig)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / ANIMATION_FPS), loop=0)
    return Path(path)
