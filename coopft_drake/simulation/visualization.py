"""Meshcat views of a run: a live visualizer on the station's scene graph, and ``replay.html``, a
self-contained Meshcat recording made from a run's logs.

The replay is made after the run from the logs (``log.npz``'s arrays), not by systems publishing during
it: the simulation then carries no visualization systems at all (its cost with ``replay: false`` is
nil and with ``replay: true`` it is one pass over the logged frames), the overlays read exactly what was
logged, and a recorded hardware run can be replayed the same way. Both views are top-down (Meshcat's
2-D render mode looking down the world z axis, the plane the arms move in).

What the replay shows, besides the plant's illustration geometry (arms, wrist sensors, load):

- the desired load pose as a translucent ghost of the load (``/overlay/desired_load``);
- each wrist F/T sensor's in-plane force reading (world axes) as a bar from the wrist along the force
  (``FORCE_BAR_LENGTH`` for the largest force of the run; ``/overlay/wrist_force/arm{i}``);
- every declared fault, from its declaration on: the faulty link (FSJF, LJF) and its joint coloured by the
  fault kind (``FAULT_COLORS``; ``/overlay/fault{k}``);
- the time, the supervisor's phase and the declarations so far as text over the view (an HTML overlay
  that follows the recording's clock; Meshcat has no text objects).
"""

import contextlib
import html
import json
import logging
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    Cylinder,
    Meshcat,
    MeshcatParams,
    Rgba,
    Role,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

from coopft_drake.control.modes import Phase
from coopft_drake.plant.meshcat import (  # noqa: F401 (the view's names, re-exported)
    VIEW_ASPECT,
    VISUALIZER_NAME,
    add_meshcat_visualizer,
    set_top_down,
    top_down_view,
)

REPLAY_FPS = 25.0
"""[frames/s] of the replay's recording (the plant's log is sampled at these times)."""
FORCE_BAR_LENGTH = 0.15
"""[m] length of the largest wrist-force bar of a run (the others in proportion)."""
FORCE_BAR_RADIUS = 0.006
"""[m] radius of a wrist-force bar."""
FORCE_COLOR = Rgba(0.1, 0.3, 0.9, 1.0)
GHOST_COLOR = Rgba(0.1, 0.7, 0.2, 0.3)
"""The desired load pose: the load's green, translucent."""
FAULT_COLORS = {
    "FSJF": Rgba(0.9, 0.05, 0.05, 1.0),
    "LJF": Rgba(0.55, 0.1, 0.8, 1.0),
    "JPF": Rgba(0.95, 0.85, 0.0, 1.0),
    "JVF": Rgba(0.0, 0.8, 0.8, 1.0),
}
"""Colour of a declared fault's link and joint by kind (sensor faults colour the joint only)."""
OVERLAY_LIFT = 0.05
"""[m] the overlays sit this far above the plane, in front of the arms in the top-down view."""
PARKED_DEPTH = -50.0
"""[m] where a fault's overlay waits (below the plane, behind the arms and out of the camera's depth
range) until its declaration."""


def open_meshcat(port=None) -> Meshcat:
    """A Meshcat server on ``port`` (None: the first free one from 7000 on; 0: any free one), without
    drake's log line about it (the caller says where it is). Raises RuntimeError when no port can be
    opened."""
    with _drake_quiet():
        return Meshcat(port=port) if port is not None else Meshcat()


@contextlib.contextmanager
def _drake_quiet():
    """drake's INFO messages held back within the block."""
    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(logging.WARNING)
    try:
        yield
    finally:
        logger.setLevel(level)


def write_replay(path, scenario, data: dict, summary: dict | None = None) -> None:
    """Writes ``path`` (replay.html): the run of ``scenario`` from its logs ``data`` (the arrays of
    log.npz: ``q_true``/``true_time``, ``load_pose_desired``, ``wrist_wrench_world``/``time``, and
    ``supervisor_mode`` when supervised) with the declarations of ``summary["detections"]``, recorded
    in a private Meshcat (an ephemeral localhost port, closed when done) and saved as its static HTML,
    which needs no server and fetches nothing."""
    from coopft_drake.plant.cooperative import add_cooperative_plant, planar_transform

    builder = DiagramBuilder()
    cp = add_cooperative_plant(builder, scenario.plant)
    with _drake_quiet():
        meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    vis = add_meshcat_visualizer(builder, cp.scene_graph.get_query_output_port(), meshcat)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant, plant_ctx = cp.plant, cp.plant.GetMyContextFromRoot(context)
    vis_ctx = vis.GetMyContextFromRoot(context)
    set_top_down(meshcat, cp.geometry)
    inspector = cp.scene_graph.model_inspector()

    t_log, q_log = np.asarray(data["true_time"]), np.asarray(data["q_true"])
    if not len(t_log):
        raise ValueError("no logged joint angles to replay")
    duration = float(t_log[-1])
    frames = np.arange(0.0, duration + 0.5 / REPLAY_FPS, 1.0 / REPLAY_FPS)
    q_rows = _rows_at(t_log, frames)
    desired = np.asarray(data["load_pose_desired"])
    forces = np.asarray(data.get("wrist_wrench_world", np.zeros((0, 3 * cp.num_arms))))
    f_rows = _rows_at(np.asarray(data.get("time", np.zeros(0))), frames) if len(forces) else None
    f_max = max(float(np.max(np.hypot(forces[:, 0::3], forces[:, 1::3]))) if len(forces) else 0.0, 1e-9)
    lift = RigidTransform([0.0, 0.0, OVERLAY_LIFT])
    lift_forces = RigidTransform([0.0, 0.0, 2.0 * OVERLAY_LIFT])  # above the ghost

    load_shape, X_LG = _illustration(inspector, plant, cp.load_body)[0]
    meshcat.SetObject("/overlay/desired_load", load_shape, GHOST_COLOR)
    for i in range(cp.num_arms):
        meshcat.SetObject(f"/overlay/wrist_force/arm{i + 1}/bar", Cylinder(FORCE_BAR_RADIUS, 1.0), FORCE_COLOR)
        meshcat.SetTransform(  # the cylinder's axis along the parent's x, from 0 to 1
            f"/overlay/wrist_force/arm{i + 1}/bar", RigidTransform(RotationMatrix.MakeYRotation(np.pi / 2), [0.5, 0.0, 0.0])
        )
    faults = _fault_overlays(meshcat, inspector, cp, (summary or {}).get("detections", []))

    q_plant = plant.GetPositions(plant_ctx).copy()
    meshcat.StartRecording(REPLAY_FPS, set_visualizations_while_recording=False)
    for k, t in enumerate(frames):
        t = float(t)
        q_plant[cp.position_indices] = q_log[q_rows[k]]
        plant.SetPositions(plant_ctx, q_plant)
        context.SetTime(t)
        vis.ForcedPublish(vis_ctx)
        meshcat.SetTransform("/overlay/desired_load", lift @ planar_transform(*desired[q_rows[k]]) @ X_LG, t)
        for i in range(cp.num_arms):
            fx, fy = forces[f_rows[k], 3 * i : 3 * i + 2] if f_rows is not None else (0.0, 0.0)
            wrist = plant.EvalBodyPoseInWorld(plant_ctx, cp.sensor_bodies[i]).translation()
            X = RigidTransform(RotationMatrix.MakeZRotation(float(np.arctan2(fy, fx))), wrist)
            meshcat.SetTransform(f"/overlay/wrist_force/arm{i + 1}", lift_forces @ X, t)
            scale = max(FORCE_BAR_LENGTH * float(np.hypot(fx, fy)) / f_max, 1e-4)
            meshcat.SetProperty(f"/overlay/wrist_force/arm{i + 1}", "scale", [scale, 1.0, 1.0], t)
        for f in faults:  # parked out of view until declared (a recorded "visible" does not reach the page)
            at = lift if t >= f["time"] else RigidTransform([0.0, 0.0, PARKED_DEPTH])
            for sub, X_WB in f["poses"](plant_ctx).items():
                meshcat.SetTransform(f"{f['path']}/{sub}", at @ X_WB, t)
    meshcat.StopRecording()
    animation = meshcat.get_mutable_recording()
    animation.set_autoplay(True)
    meshcat.PublishRecording()
    page = meshcat.StaticHtml()
    text = _text_track(data, summary, duration)
    Path(path).write_text(_with_text_overlay(page, text))


def _rows_at(times: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Index of the last log row at or before each time of ``at`` (the first row before the log starts)."""
    if not len(times):
        return np.zeros(len(at), dtype=int)
    return np.clip(np.searchsorted(times, at + 1e-9, side="right") - 1, 0, len(times) - 1)


def _illustration(inspector, plant, body) -> list:
    """[(shape, X_BG)] of ``body``'s illustration geometries."""
    frame = plant.GetBodyFrameIdOrThrow(body.index())
    return [(inspector.GetShape(g), inspector.GetPoseInFrame(g)) for g in inspector.GetGeometries(frame, Role.kIllustration)]


def _fault_overlays(meshcat: Meshcat, inspector, cp, detections: list) -> list:
    """The overlay objects of each declared fault (hidden until its declaration): a sphere on the joint
    and, for an actuator fault, a copy of the link the joint drives, in the kind's colour. Returns, per
    fault, its path, declaration time and a function giving the world poses of its parts in a plant
    context."""
    out = []
    for k, d in enumerate(detections):
        kind, arm, joint, time = d.get("kind"), d.get("arm"), d.get("joint"), d.get("time")
        if kind not in FAULT_COLORS or arm is None or joint is None or time is None:
            continue
        j = cp.joints[int(arm) - 1][int(joint) - 1]
        color, path = FAULT_COLORS[kind], f"/overlay/fault{k}"
        meshcat.SetObject(f"{path}/joint", Sphere(0.03), color)
        parts = {"joint": (j.frame_on_child(), RigidTransform())}
        if kind in ("FSJF", "LJF"):
            for n, (shape, X_BG) in enumerate(_illustration(inspector, cp.plant, j.child_body())):
                meshcat.SetObject(f"{path}/link{n}", shape, color)
                parts[f"link{n}"] = (j.child_body().body_frame(), X_BG)

        def poses(plant_ctx, parts=parts):
            return {sub: frame.CalcPoseInWorld(plant_ctx) @ X for sub, (frame, X) in parts.items()}

        out.append({"path": path, "time": float(time), "poses": poses})
    return out


def _text_track(data: dict, summary: dict | None, duration: float) -> list:
    """[(from time [s], text)] of the overlay: the supervisor's phase at each change and the faults
    declared so far."""
    events = []
    modes, mode_t = data.get("supervisor_mode"), data.get("supervisor_mode_time")
    if modes is not None and len(modes):
        phases = np.asarray(modes)[:, 0].astype(int)
        change = np.flatnonzero(np.r_[True, phases[1:] != phases[:-1]])
        events += [(float(mode_t[i]), "phase", Phase(phases[i]).name) for i in change]
    else:
        events.append((0.0, "phase", "unsupervised"))
    for d in (summary or {}).get("detections", []):
        events.append((float(d["time"]), "fault", f"{d['kind']} arm {d['arm']} joint {d['joint']} at {d['time']:.2f} s"))
    events.sort(key=lambda e: e[0])
    track, phase, declared = [], "NORMAL", []
    for t, what, value in events:
        if what == "phase":
            phase = value
        else:
            declared.append(value)
        text = f"phase: {phase}" + (f" | declared: {', '.join(declared)}" if declared else "")
        track.append((max(0.0, min(t, duration)), text))
    return track


def _with_text_overlay(page: str, track: list) -> str:
    """``page`` with a text box over the view that shows the recording's time and the ``track`` entry in
    force at that time (read from the Meshcat viewer's animation). ``replay.html#t=2.5`` opens the
    recording paused at 2.5 s."""
    box = (
        '<div id="coopft-overlay" style="position:fixed;bottom:8px;left:8px;z-index:10;font:14px monospace;'
        'background:rgba(255,255,255,0.8);padding:4px 8px;border-radius:4px;white-space:pre"></div>'
    )
    script = (
        "<script>(function(){const track=" + json.dumps(track) + ";"
        "const box=document.getElementById('coopft-overlay');"
        "const m=/[#&]t=([0-9.]+)/.exec(location.hash);let held=m?parseFloat(m[1]):null;"
        "function now(){const a=viewer.animator;return a.actions.length?Math.max(...a.actions.map(x=>x.time)):0;}"
        "function show(){const a=viewer.animator;"
        "if(held!==null&&a.actions.length){a.pause();a.seek(held);held=null;}"
        "const t=now();let s=track.length?track[0][1]:'';for(const [t0,txt] of track){if(t0<=t+1e-9){s=txt;}}"
        "box.textContent='t = '+t.toFixed(2)+' s | '+s;}"
        "show();setInterval(show,50);})();</script>"
    )
    marker = "</body>"
    at = page.rfind(marker)
    title = f"<title>{html.escape('coopft replay')}</title>"
    page = page.replace("<head>", "<head>" + title, 1) if "<title>" not in page else page
    return page[:at] + box + script + page[at:] if at >= 0 else page + box + script
