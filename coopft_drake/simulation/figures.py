"""Figures of one run: analogues of the paper's Figs 3-6, the tracking error and the faulty joint.

Every ``plot_*`` function takes a run's log (``log.npz`` as a dict of arrays, see
:func:`load_figure_data`) and its ``summary.json`` and returns a matplotlib Figure, so a notebook draws
exactly what ``coopft simulate`` writes into ``figures/``. Each figure marks the run's events
(:func:`run_events`: fault onset, detection, confirmation by an active test, controller switch) and its
title names the fault. Hardware runs (``fault_schedule: servo_board``) know no injected faults: their
figures use the declared ones.
"""

import json
from pathlib import Path

import numpy as np

from coopft_drake.kinematics.planar import pose_difference

EVENT_STYLES = {
    "onset": {"color": "k", "linestyle": ":"},
    "detection": {"color": "tab:red", "linestyle": ":"},
    "confirmation": {"color": "tab:green", "linestyle": "-."},
    "switch": {"color": "tab:blue", "linestyle": "--"},
}
"""How each kind of event is drawn (a vertical line)."""
JOINT_FAULTS, SENSOR_FAULTS = ("FSJF", "LJF"), ("JPF", "JVF")


def load_figure_data(directory) -> tuple:
    """(log as a dict of arrays, summary) of a run directory written by ``coopft simulate``."""
    d = Path(directory)
    with np.load(d / "log.npz") as log:
        data = {k: log[k] for k in log.files}
    summary = json.loads((d / "summary.json").read_text())
    summary["faults_injected"] = summary.get("faults_injected") or []
    return data, summary


def _faults(summary: dict) -> list:
    """The run's faults: injected ones, or on a hardware run the declared ones (onset = declaration)."""
    injected = (summary or {}).get("faults_injected") or []
    if injected:
        return injected
    return [dict(d, onset=d["time"]) for d in (summary or {}).get("detections") or []]


def fault_label(summary: dict) -> str:
    """The run's faults in words, for titles: e.g. "FSJF arm 1 joint 1 at 1.0 s"; "fault-free"."""
    if (summary or {}).get("fault_schedule") == "servo_board":
        declared = (summary or {}).get("detections") or []
        return (
            "declared " + ", ".join(f"{d['kind']} arm {d['arm']} joint {d['joint']} at {d['time']:.2f} s" for d in declared)
            if declared
            else "no fault declared"
        )
    faults = (summary or {}).get("faults_injected") or []
    return ", ".join(f"{f['kind']} arm {f['arm']} joint {f['joint']} at {f['onset']} s" for f in faults) or "fault-free"


def run_events(summary: dict) -> dict:
    """{kind: times} of the events figures mark: ``onset`` (injected faults), ``detection`` (every
    declaration), ``confirmation`` (active tests that ended), ``switch`` (controller changes)."""
    s = summary or {}
    recon = s.get("reconfigurations") or []
    return {
        "onset": sorted(f["onset"] for f in s.get("faults_injected") or []),
        "detection": sorted(d["time"] for d in s.get("detections") or []),
        "confirmation": sorted(r["time"] for r in recon if r.get("event") == "test"),
        "switch": sorted(r["time"] for r in recon if r.get("event") in ("passive", "locked", "stopped")),
    }


def mark_events(ax, events: dict, legend: bool = False) -> None:
    """Vertical lines at the run's events (:data:`EVENT_STYLES`), labelled once when ``legend``."""
    for kind, times in events.items():
        for k, t in enumerate(times):
            ax.axvline(t, linewidth=1.0, label=kind if legend and k == 0 else None, **EVENT_STYLES[kind])


def describe_run(summary: dict) -> str:
    """The run in four lines: faults, declarations, reconfigurations, final load error."""
    s = summary
    if s.get("fault_schedule") == "servo_board":
        f = "on the servo board (its own summary.json lists them)"
    else:
        f = (
            ", ".join(f"{x['kind']} arm {x['arm']} joint {x['joint']} at {x['onset']} s" for x in s["faults_injected"])
            or "none"
        )
    d = ", ".join(f"{x['kind']} arm {x['arm']} joint {x['joint']} at {x['time']:.2f} s" for x in s["detections"]) or "none"
    r = ", ".join(f"{x['controller']} ({x.get('strategy')}) at {x['time']:.2f} s" for x in s["reconfigurations"]) or "none"
    e = s["final_load_error"]
    return (
        f"faults: {f}\ndeclared: {d}\nreconfigured: {r}\n"
        f"final load error {1e3 * e['position']:.2f} mm / {1e3 * e['orientation']:.2f} mrad, sim time {s['sim_time']} s"
    )


def _plt():
    import matplotlib.pyplot as plt

    return plt


def _legend(ax, **kwargs) -> None:
    if ax.get_legend_handles_labels()[0]:  # a fault-free run marks no events
        ax.legend(**kwargs)


def _finish(fig, axes, title: str):
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def plot_load_pose(data: dict, summary: dict):
    """Fig 3 / Fig 6 (top): the load pose against the desired one."""
    plt = _plt()
    t, pose, want = data["true_time"], data["load_pose_true"], data["load_pose_desired"]
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 6))
    for k, (ax, label) in enumerate(zip(axes, ("x [m]", "y [m]", "theta [rad]"), strict=True)):
        ax.plot(t, pose[:, k], label="load")
        ax.plot(t, want[:, k], "--", label="desired")
        mark_events(ax, run_events(summary), legend=(k == 0))
        ax.set_ylabel(label)
    _legend(axes[0], loc="best", fontsize=7)
    return _finish(fig, axes, f"Load pose: {fault_label(summary)}")


def plot_tracking_error(data: dict, summary: dict):
    """The load's distance from its desired pose: position [mm] and orientation [mrad] (the desired pose
    of each control tick carried on at its desired velocity until the next)."""
    plt = _plt()
    t, pose, want = data["true_time"], data["load_pose_true"], np.array(data["load_pose_desired"], dtype=float)
    td, xd = data.get("load_desired_time"), data.get("load_desired")
    if td is not None and len(td):  # between ticks the plan moves on at its velocity (no sawtooth of the held sample)
        k = np.searchsorted(td, t + 1e-9) - 1
        inside = (k >= 0) & (t <= td[-1] + (td[1] - td[0] if len(td) > 1 else 0.0))
        ki = np.clip(k[inside], 0, len(td) - 1)
        want[inside] = want[inside] + xd[ki, 3:6] * (t[inside] - td[ki])[:, None]
    d = pose_difference(pose, want)
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 4.5))
    axes[0].plot(t, 1e3 * np.linalg.norm(d[:, :2], axis=1))
    axes[0].set_ylabel("position error [mm]")
    axes[1].plot(t, 1e3 * np.abs(d[:, 2]))
    axes[1].set_ylabel("orientation error [mrad]")
    for k, ax in enumerate(axes):
        mark_events(ax, run_events(summary), legend=(k == 0))
    _legend(axes[0], loc="best", fontsize=7)
    return _finish(fig, axes, f"Tracking error: {fault_label(summary)}")


def plot_faulty_joint(data: dict, summary: dict):
    """The first joint fault's joint (FSJF / LJF): its angle and velocity, true and as the controller
    read them; None when the run has no joint fault."""
    faults = [f for f in _faults(summary) if f["kind"] in JOINT_FAULTS]
    if not faults:
        return None
    plt = _plt()
    f = faults[0]
    j = 3 * (f["arm"] - 1) + (f["joint"] - 1)
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 4.5))
    axes[0].plot(data["true_time"], data["q_true"][:, j], label="true")
    axes[0].plot(data["time"], data["joint_position_measured"][:, j], ".", markersize=3, label="encoder")
    axes[0].set_ylabel("angle [rad]")
    if "v_true" in data:
        axes[1].plot(data["true_time"], data["v_true"][:, j], label="true")
    axes[1].plot(data["time"], data["joint_velocity_estimated"][:, j], ".", markersize=3, label="estimate")
    axes[1].set_ylabel("velocity [rad/s]")
    for k, ax in enumerate(axes):
        mark_events(ax, run_events(summary), legend=(k == 0))
    _legend(axes[0], loc="best", fontsize=7)
    return _finish(fig, axes, f"Arm {f['arm']} joint {f['joint']} ({f['kind']}): {fault_label(summary)}")


def plot_squeeze(data: dict, summary: dict):
    """Fig 4: the squeeze components of the wrist wrenches (world axes)."""
    plt = _plt()
    ts, sq = data["time"], data["squeeze_wrench"]
    m = sq.shape[1] // 3 if sq.ndim == 2 and sq.shape[1] else int((summary or {}).get("arms") or 2)
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 6))
    for k, (ax, label) in enumerate(zip(axes, ("fx [N]", "fy [N]", "mz [N m]"), strict=True)):
        for i in range(m):
            ax.plot(ts, sq[:, 3 * i + k] if len(sq) else np.zeros(0), label=f"arm {i + 1}")
        mark_events(ax, run_events(summary))
        ax.set_ylabel(label)
    _legend(axes[0], loc="best", fontsize=7)
    return _finish(fig, axes, f"Squeeze components of the wrist wrenches: {fault_label(summary)}")


def plot_residuals(data: dict, summary: dict):
    """Fig 5: the neural FDI residuals (eq 12) and the commanded torques; None without the neural FDI."""
    if "residual" not in data or not len(data["residual"]):
        return None
    plt = _plt()
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    for j in range(data["residual"].shape[1]):
        axes[0].plot(data["residual_time"], data["residual"][:, j], label=f"a{j // 3 + 1}j{j % 3 + 1}")
    axes[0].set_ylabel("residual [rad/s]")
    tau = data["joint_torque_commanded"]
    for j in range(tau.shape[1]):
        axes[1].step(data["joint_torque_commanded_time"], tau[:, j], where="post", label=f"a{j // 3 + 1}j{j % 3 + 1}")
    axes[1].set_ylabel("torque [N m]")
    for ax in axes:
        mark_events(ax, run_events(summary))
        _legend(ax, fontsize=6, ncol=3)
    return _finish(fig, axes, f"Neural FDI residuals and commanded torques: {fault_label(summary)}")


def plot_sensor_fault(data: dict, summary: dict):
    """Fig 6: the load pose and the first sensor fault's reading, the FDI's estimate and the truth;
    None when the run has no sensor fault."""
    faults = [f for f in _faults(summary) if f["kind"] in SENSOR_FAULTS]
    if not faults:
        return None
    plt = _plt()
    f = faults[0]
    j = 3 * (f["arm"] - 1) + (f["joint"] - 1)
    position = f["kind"] == "JPF"
    reading, corrected, true, unit = (
        ("joint_position_measured", "joint_position_corrected", "q_true", "rad")
        if position
        else ("joint_velocity_estimated", "joint_velocity_corrected", "v_true", "rad/s")
    )
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(7, 8))
    for k, (ax, label) in enumerate(zip(axes[:3], ("x [m]", "y [m]", "theta [rad]"), strict=True)):
        ax.plot(data["true_time"], data["load_pose_true"][:, k], label="load")
        ax.plot(data["true_time"], data["load_pose_desired"][:, k], "--", label="desired")
        ax.set_ylabel(label)
    ax = axes[3]
    if true in data:
        ax.plot(data["true_time"], data[true][:, j], label="true")
    ax.plot(data["time"], data[reading][:, j], ".", markersize=3, label="reading")
    ax.plot(data[f"{corrected}_time"], data[corrected][:, j], label="used (FDI estimate)")
    ax.set_ylabel(f"arm {f['arm']} joint {f['joint']} [{unit}]")
    for k, a in enumerate(axes):
        mark_events(a, run_events(summary), legend=(k == 0))
    _legend(axes[0], loc="best", fontsize=7)
    _legend(axes[3], loc="best", fontsize=7)
    return _finish(fig, axes, f"{f['kind']}: {fault_label(summary)}")


FIGURES = (
    ("load_pose.png", plot_load_pose),
    ("tracking_error.png", plot_tracking_error),
    ("squeeze.png", plot_squeeze),
    ("residuals.png", plot_residuals),
    ("faulty_joint.png", plot_faulty_joint),
    ("sensor_fault.png", plot_sensor_fault),
)
"""What :func:`write_figures` writes: file name and the function that draws it (None: not for this run)."""


def write_figures(fig_dir: Path, data: dict, scenario, summary=None) -> list:
    """Writes the :data:`FIGURES` that apply to the run into ``fig_dir`` and, with ``replay: true``,
    ``animation.gif`` (:func:`coopft_drake.simulation.animation.write_animation`). A ``run_id`` in
    ``summary`` is written into each PNG's metadata (text key ``coopft_run_id``)."""
    import matplotlib

    matplotlib.use("Agg")
    plt = _plt()
    summary = summary or {}
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    run_id = summary.get("run_id")
    png_meta = {"coopft_run_id": str(run_id)} if run_id else None  # which run of a directory the PNGs are
    written = []
    for name, plot in FIGURES:
        fig = plot(data, summary)
        if fig is None:
            continue
        fig.savefig(fig_dir / name, dpi=110, metadata=png_meta)
        plt.close(fig)
        written.append(fig_dir / name)
    if scenario.replay:  # drawing the GIF costs about what the PNGs cost: only when views were asked for
        from coopft_drake.simulation.animation import write_animation

        written.append(write_animation(fig_dir / "animation.gif", data, scenario, summary))
    return written
