"""The top-down animation of one run (``figures/animation.gif``), drawn with matplotlib from its logs."""

from pathlib import Path

import numpy as np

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
