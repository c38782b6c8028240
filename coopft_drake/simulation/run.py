"""Running a scenario: simulate, detect divergence, write summary.json, log.npz and figures."""

import contextlib
import json
import logging
import os
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

from coopft_drake.control.trajectory import evaluate_plan
from coopft_drake.kinematics.planar import chain_kinematics, loop_closure_errors
from coopft_drake.scenario import Scenario, dump_scenario
from coopft_drake.simulation import metrics
from coopft_drake.simulation.diagram import CONTROL_LOG_DELAY, CoopftDiagram, build_diagram, nominal_plan

log = logging.getLogger("coopft_drake")

DIVERGENCE_LOOP_ERROR = 5e-3
"""A loop-closure error above this [m] means the chain is tearing apart: the run is stopped as diverged."""
SQUEEZE_TRANSIENT = 0.5
"""[s] after the start: the squeeze loop builds up from zero within this time (summary field
``squeeze_error_after_transient`` covers the rest of the run)."""
DIVERGENCE_JOINT_SPEED = 30.0
"""A true joint speed above this [rad/s] (5x the SDF velocity limit) means divergence."""


@dataclass
class RunResult:
    summary: dict
    log: dict = field(default_factory=dict)


def _divergence(built: CoopftDiagram, root_context) -> str | None:
    """Why the true plant state counts as diverged, or None."""
    cp = built.cooperative
    plant = cp.plant
    nq = plant.num_positions()
    x = plant.get_state_output_port().Eval(plant.GetMyContextFromRoot(root_context))
    if not np.all(np.isfinite(x)):
        return "non-finite plant state"
    if np.abs(x[nq:]).max() > DIVERGENCE_JOINT_SPEED:
        return f"joint speed above {DIVERGENCE_JOINT_SPEED} rad/s"
    if loop_closure_errors(cp.stacked_positions(x[:nq]), cp.geometry).max() > DIVERGENCE_LOOP_ERROR:
        return f"loop-closure error above {DIVERGENCE_LOOP_ERROR} m"
    return None


def simulate(scenario: Scenario, out_dir=None, progress: bool = True) -> RunResult:
    """Runs ``scenario``; writes ``summary.json``, ``log.npz`` and ``figures/`` into ``out_dir`` if given.

    Divergence stops the run early (``diverged: true``); an exception inside the simulation is logged,
    recorded in the summary (``error``) and re-raised after the outputs are written. A ``hardware: true``
    scenario runs the controller side against a servo board over LCM instead
    (:func:`coopft_drake.hardware.run.simulate_hardware`).
    """
    if scenario.hardware:
        from coopft_drake.hardware.run import simulate_hardware

        return simulate_hardware(scenario, out_dir, progress=progress)
    wall0 = time.perf_counter()
    built = build_diagram(scenario)
    diagram = built.diagram
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    reason: list = []
    error = None
    try:
        simulator.Initialize()
        _advance_with_progress(simulator, built, scenario.duration, progress, reason)
    except BaseException as e:  # recorded (Ctrl-C included), then re-raised once the outputs exist
        error = e
        log.error("simulation failed at t = %.4f s: %s", context.get_time(), str(e) or type(e).__name__)
    wall = time.perf_counter() - wall0
    data = collect_log(built, context)
    data.update(controller_side_final_state(built, context))
    summary = make_summary(built, data, context.get_time(), wall, reason, error)
    if summary.get("safe_stop"):
        log.warning("safe stop at t = %.3f s: %s (brakes on for the rest of the run)", *summary["safe_stop"].values())
    if out_dir is not None:
        write_outputs(Path(out_dir), built, summary, data)  # an interrupt in there leaves out_dir as it was
    if error is not None:
        if out_dir is not None:
            _tag_outputs(error, out_dir)
        raise error
    return RunResult(summary=summary, log=data)


def _step_boundaries(scenario: Scenario):
    """Where the run loop stops to check for divergence, in order, generated as they are reached (no list
    of every tick in memory): every control tick before the end, then the end. (Brakes, locks and faults
    act inside the diagram: nothing is applied between these steps.)"""
    period, duration = scenario.control.period, scenario.duration
    for k in range(1, int(np.floor(duration / period + 1e-9)) + 1):
        t = round(k * period, 12)
        if t < duration:
            yield t
    yield duration


def _advance_with_progress(simulator: Simulator, built: CoopftDiagram, duration: float, progress: bool, reason: list) -> None:
    """Advances from control tick to control tick, checking for divergence at each (a per-step monitor
    would cost a Python call every plant step)."""
    from tqdm import tqdm

    context = simulator.get_mutable_context()
    boundaries = _step_boundaries(built.scenario)
    with tqdm(total=duration, unit="s", desc="simulating", delay=3.0, disable=not progress, leave=False) as bar:
        for k, t in enumerate(boundaries):
            simulator.AdvanceTo(t)
            if k % 10 == 0 or t >= duration:
                bar.update(context.get_time() - bar.n)
            why = _divergence(built, context)
            if why is not None:
                reason.append(why)
                log.warning("run diverged at t = %.3f s: %s", context.get_time(), why)
                break


def collect_log(built: CoopftDiagram, context) -> dict:
    """Logged signals as numpy arrays, time along axis 0 (arrays of shape (N, dim))."""
    cp = built.cooperative
    nq = cp.plant.num_positions()
    out = {}
    period = built.scenario.control.period
    for name, sink in built.loggers.items():  # name -> LoggedSignal
        t, data = sink.read(context)
        t, data = t.copy(), data.T.copy()
        if name != "plant_state":  # control-rate logs: the value of tick k is published at tick k + 1
            t = t - CONTROL_LOG_DELAY * period
            keep = t > -1e-9
            t, data = np.maximum(t[keep], 0.0), data[keep]
        out[f"{name}_time"] = t
        out[name] = data
    x = out.pop("plant_state")
    out["true_time"] = out.pop("plant_state_time")
    out["q_true"] = x[:, cp.position_indices] if len(x) else np.zeros((0, 3 * cp.num_arms))
    out["v_true"] = x[:, nq + cp.position_indices] if len(x) else np.zeros((0, 3 * cp.num_arms))
    out["load_pose_true"] = metrics.load_pose_series(out["q_true"], cp.geometry)
    if built.scenario.control.controller == "hybrid":
        # The nominal plan, replaced from each tick on by what the trajectory source gave the controller
        # (a supervisor's replan included); after the last logged tick the plan's own end.
        plan = nominal_plan(built.scenario)
        want = np.array([evaluate_plan(plan, t)[0] for t in out["true_time"]]).reshape(-1, 3)
        td, xd = out["load_desired_time"], out["load_desired"][:, :3]
        if len(td):
            k = np.searchsorted(td, out["true_time"] + 1e-9) - 1
            inside = (k >= 0) & (out["true_time"] <= td[-1] + 1e-9)
            want[inside] = xd[k[inside]]
            replanned = np.abs(xd[-1] - evaluate_plan(plan, td[-1])[0]).max() > 1e-9
            if replanned:  # after the log ends, hold the replanned goal rather than the nominal one
                want[~inside & (out["true_time"] > td[-1])] = xd[-1]
        out["load_pose_desired"] = want
    else:
        out["load_pose_desired"] = np.tile(np.asarray(built.scenario.plant.load_initial_pose, dtype=float), (len(x), 1))
    out["loop_closure_error"] = metrics.loop_closure_series(out["q_true"], cp.geometry)
    # The wrenches in world axes and their squeeze part, rotated with the joint angles read at the same tick.
    t_ctrl = out["wrist_wrench_measured_time"]
    q_at = out["joint_position_measured"]
    h_world = metrics.world_wrenches(q_at, out["wrist_wrench_measured"], cp.geometry)
    out["wrist_wrench_world"] = h_world
    out["squeeze_wrench"] = metrics.squeeze_series(q_at, h_world, cp.geometry)
    out["squeeze_force"] = metrics.squeeze_force_magnitude(out["squeeze_wrench"], cp.num_arms)
    out["time"] = t_ctrl
    # What the controller estimated: the load pose from the measured joints (mean over the arms, eq 4).
    out["load_pose_measured"] = np.array([chain_kinematics(q, cp.geometry).load_pose() for q in q_at]).reshape(-1, 3)
    return out


def make_summary(built: CoopftDiagram, data: dict, sim_time: float, wall: float, reason: list, error) -> dict:
    """The SPEC §4 summary of a run."""
    s = built.scenario
    diverged = bool(reason)
    if len(data["load_pose_true"]):
        final_err = metrics.final_pose_error(data["load_pose_true"][-1], data["load_pose_desired"][-1])
    else:
        final_err = {"position": float("nan"), "orientation": float("nan")}
    summary = {
        "completed": error is None and not diverged and sim_time >= s.duration - 1e-9,
        "diverged": diverged,
        "divergence_reason": reason[-1] if reason else None,
        "sim_time": float(sim_time),
        "wall_time": float(wall),
        "realtime_rate": float(sim_time / wall) if wall > 0 else None,
        **fault_fields(s, data),
        "final_load_error": final_err,
        "max_squeeze_force": float(np.max(data["squeeze_force"])) if len(data["squeeze_force"]) else 0.0,
        "max_loop_closure_error": float(np.max(data["loop_closure_error"])) if len(data["loop_closure_error"]) else 0.0,
        "controller": s.control.controller,
        "tracking_rms": metrics.tracking_rms(data["load_pose_true"], data["load_pose_desired"]),
        "squeeze_force_desired": s.control.squeeze_force if s.control.controller == "hybrid" else None,
        "remaining_goal_error": _remaining_goal_error(built, data),
        "squeeze_force_final": float(np.mean(data["squeeze_force"][-10:])) if len(data["squeeze_force"]) else None,
        "squeeze_error_after_transient": metrics.squeeze_relative_error(
            data["time"], data["squeeze_wrench"], s.plant.arms, s.control.squeeze_force, SQUEEZE_TRANSIENT
        )
        if s.control.controller == "hybrid"
        else None,
        "arms": s.plant.arms,
        "load_mass": s.plant.load_mass,
        "seed": s.seed,
    }
    if error is not None:
        summary["error"] = f"{type(error).__name__}: {error}" if str(error) else type(error).__name__
    return summary


def _remaining_goal_error(built: CoopftDiagram, data: dict):
    """How far the goal the load was finally sent to lies from the scenario's goal (a replan after an LJF
    aims at the nearest goal reachable with the joint locked); None without a replan."""
    mode = data.get("controller_mode")
    if mode is None or int(mode[0]) == 0 or not len(data["load_pose_desired"]):
        return None
    plan = nominal_plan(built.scenario)
    return metrics.final_pose_error(data["load_pose_desired"][-1], plan.goal)


def controller_side_final_state(built: CoopftDiagram, context) -> dict:
    """The FDIs' latched declarations and the supervisor's final mode and transitions at the end of a run
    (what the summary's fault fields are made from; the same for simulated and hardware runs)."""
    out = {"sensor_fault_times": _state_output(built, "kinematic_fdi", "sensor_faults", context)}
    if built.diagram.HasSubsystemNamed("neural_fdi"):
        out["joint_fault_times"] = _state_output(built, "neural_fdi", "joint_faults", context)
    if built.diagram.HasSubsystemNamed("supervisor"):
        out["controller_mode"] = _state_output(built, "supervisor", "controller_mode", context)
        out["transitions"] = _state_output(built, "supervisor", "transitions", context)
    return out


def _state_output(built: CoopftDiagram, system: str, port: str, context) -> np.ndarray:
    sys_ = built.diagram.GetSubsystemByName(system)
    return sys_.GetOutputPort(port).Eval(sys_.GetMyContextFromRoot(context)).copy()


def detections_from_fdi(sensor_fault_times: np.ndarray, joint_fault_times=None) -> list:
    """[{"time", "kind", "arm", "joint"}] from the FDIs' latched declaration times (2n vectors each:
    JPF then JVF from the kinematic FDI, FSJF then LJF from the neural FDI)."""
    out = []
    for times, kinds in ((sensor_fault_times, ("JPF", "JVF")), (joint_fault_times, ("FSJF", "LJF"))):
        if times is None:
            continue
        n = len(times) // 2
        for k, t in enumerate(times):
            if np.isfinite(t):
                idx = k % n
                out.append(
                    {"time": float(t), "kind": kinds[0] if k < n else kinds[1], "arm": idx // 3 + 1, "joint": idx % 3 + 1}
                )
    return sorted(out, key=lambda d: (d["time"], d["kind"], d["arm"], d["joint"]))


def supervisor_transitions(transitions) -> list:
    """summary.json ``reconfigurations`` entries from the supervisor's ``transitions`` output: each has the
    time, the law that runs from then on (``controller``: passive, locked, braking, stopped), the
    trajectory strategy, the event and, for a switch, the fault it answers (a safe stop: the reason)."""
    from coopft_drake.supervisor.supervisor import decode_transitions

    if transitions is None:
        return []
    out, law = [], "fault_free"
    for tr in decode_transitions(transitions):
        j = tr["joint"]
        entry = {"time": tr["time"], "event": tr["event"], "strategy": tr["strategy"]}
        if tr["event"] in ("passive", "locked"):
            law = "passive" if tr["event"] == "passive" or law == "passive" else "locked"
            kind = "FSJF" if tr["event"] == "passive" else "LJF"
            entry |= {"controller": law, "fault": f"{kind} arm {j // 3 + 1} joint {j % 3 + 1}"}
        elif tr["event"] == "brake":
            entry |= {"controller": "braking"}
        elif tr["event"] == "test":  # active isolation: the joint the test found, and whether it moved the fault
            entry |= {"controller": "testing", "outcome": tr["reason"], "joint_found": f"arm {j // 3 + 1} joint {j % 3 + 1}"}
        elif tr["event"] == "release":
            entry |= {"controller": law}
        else:
            entry |= {"controller": "stopped", "reason": tr["reason"]}
        out.append(entry)
    return out


def fault_fields(s: Scenario, data: dict) -> dict:
    """The fault part of the summary (SPEC §4, counting rules of SPEC §5)."""
    injected = [
        {"kind": f.kind, "arm": f.arm, "joint": f.joint, "onset": f.onset, "clear": f.clear}
        | ({"mode": f.mode, "magnitude": f.magnitude} if f.kind in ("JPF", "JVF") else {})
        for f in s.faults
    ]
    detections = detections_from_fdi(data.get("sensor_fault_times", np.zeros(0)), data.get("joint_fault_times"))
    reconfigurations = [
        {
            "time": d["time"],
            "controller": "fault_free",
            "strategy": "estimated_reading",
            "fault": f"{d['kind']} arm {d['arm']} joint {d['joint']}",
        }
        for d in detections
        if d["kind"] in ("JPF", "JVF")
    ]
    reconfigurations += supervisor_transitions(data.get("transitions"))
    reconfigurations.sort(key=lambda r: r["time"])
    out = {
        "faults_injected": injected,
        "detections": detections,
        "first_detection_delay": None,
        "isolated_correctly": None,
        "false_alarm": False,
        "reconfigurations": reconfigurations,
        "safe_stop": next(
            ({"time": r["time"], "reason": r["reason"]} for r in reconfigurations if r["controller"] == "stopped"), None
        ),
        "max_stray": None,
    }
    if not injected:
        out["false_alarm"] = bool(detections)
        return out
    first = min(s.faults, key=lambda f: f.onset)
    before = [d for d in detections if d["time"] < first.onset - 1e-9]
    after = [d for d in detections if d["time"] >= first.onset - 1e-9]
    out["false_alarm"] = bool(before)
    if after:
        d = after[0]
        out["first_detection_delay"] = d["time"] - first.onset
        out["isolated_correctly"] = (d["kind"], d["arm"], d["joint"]) == (first.kind, first.arm, first.joint)
    else:
        out["isolated_correctly"] = False
    switches = [r["time"] for r in reconfigurations if r["time"] >= first.onset - 1e-9]
    t_end = switches[0] if switches else (after[0]["time"] if after else float("inf"))
    t = data["true_time"]
    sel = (t >= first.onset - 1e-9) & (t <= t_end + 1e-9)
    if np.any(sel):
        dev = metrics.pose_difference(data["load_pose_true"][sel], data["load_pose_desired"][sel])
        out["max_stray"] = {
            "position": float(np.linalg.norm(dev[:, :2], axis=1).max()),
            "orientation": float(np.abs(dev[:, 2]).max()),
        }
    return out


OUTPUT_NAMES = ("summary.json", "log.npz", "scenario.yaml", "figures")
"""What :func:`write_outputs` puts in a directory: one set, replaced as a whole (summary.json first out,
last in)."""
STAGING_PREFIX = ".coopft-tmp-"
"""Hidden folder in the output directory where a set is written before it is moved into place."""


def write_outputs(out_dir: Path, built: CoopftDiagram, summary: dict, data: dict) -> None:
    """summary.json, log.npz, scenario.yaml and figures/ in ``out_dir``, as one set.

    Everything is written first into ``out_dir/.coopft-tmp-XXXX/new/``; then, with SIGINT and SIGTERM
    held back (handed to their handlers once it is over), the old set is moved aside (summary.json
    first), the new one moved in (summary.json last) with ``os.replace``, and the temporary folder
    removed. An interrupt while writing removes the temporary folder and leaves the directory as it was;
    any error while swapping moves the old set back. So the directory holds either the complete old set
    or the complete new one, never a mix (a SIGKILL or power loss inside the swap itself, a few renames,
    can leave a set without its summary.json: summary.json present means the set is complete). Each set carries a
    ``run_id`` (summary.json, log.npz, a comment at the top of scenario.yaml, the PNGs' metadata).
    Leftover temporary folders (a killed process) are removed by the next call."""
    import shutil
    import tempfile
    import uuid

    from coopft_drake.simulation.figures import write_figures

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for stale in out_dir.glob(f"{STAGING_PREFIX}*"):
        shutil.rmtree(stale, ignore_errors=True)
    run_id = uuid.uuid4().hex
    summary["run_id"] = run_id
    staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out_dir))
    new, old = staging / "new", staging / "old"
    committed = False
    try:
        new.mkdir()
        old.mkdir()
        (new / "scenario.yaml").write_text(f"# coopft simulate run_id: {run_id}\n" + dump_scenario(built.scenario))
        np.savez_compressed(new / "log.npz", **data, run_id=np.array(run_id))
        (new / "figures").mkdir()
        try:
            write_figures(new / "figures", data, built.scenario, summary)
        except Exception as e:  # a plotting problem must not lose the summary
            log.error("figures failed: %s", e)
            summary["figures_error"] = str(e)
        (new / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=True) + "\n")
        with _signals_deferred():
            _swap_in(out_dir, new, old)
            committed = True
            shutil.rmtree(staging, ignore_errors=True)
    except BaseException as e:
        if committed:  # a signal held back during the swap, raised once it was over: the new set is in place
            _tag_outputs(e, out_dir)
        else:
            with _signals_deferred():
                shutil.rmtree(staging, ignore_errors=True)
        raise


def _rename(src: Path, dst: Path) -> None:
    os.replace(src, dst)


def _swap_in(out_dir: Path, new: Path, old: Path) -> None:
    """Moves the old set (whatever of OUTPUT_NAMES is there) into ``old`` and the new one from ``new``
    into ``out_dir``; on any error moves everything back where it was and re-raises."""
    moved_out, moved_in = [], []
    try:
        for name in OUTPUT_NAMES:  # summary.json first: the old summary never sits beside new files
            if os.path.lexists(out_dir / name):
                _rename(out_dir / name, old / name)
                moved_out.append(name)
        for name in reversed(OUTPUT_NAMES):  # summary.json last: it marks the set complete
            _rename(new / name, out_dir / name)
            moved_in.append(name)
    except BaseException:
        try:
            for name in reversed(moved_in):
                _rename(out_dir / name, new / name)
            for name in reversed(moved_out):
                _rename(old / name, out_dir / name)
        except OSError as e:
            log.error("could not restore the previous outputs in %s: %s", out_dir, e)
        raise


@contextlib.contextmanager
def _signals_deferred():
    """Holds SIGINT and SIGTERM back within the block (main thread): their handlers are swapped for one
    that only notes the signal; when the block ends the previous handlers are back and a noted signal is
    passed to its own (Ctrl-C: KeyboardInterrupt, raised there). (Blocking the signal with
    pthread_sigmask is not enough: another thread of the process, drake's or BLAS's, would take it.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    noted, previous = [], {}
    try:
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, lambda n, frame: noted.append(n))
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in dict.fromkeys(noted):
            handler = previous[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), signum)


def _tag_outputs(e: BaseException, out_dir) -> None:
    """Records on an exception that the outputs were written to ``out_dir`` (read by the CLI's message)."""
    try:
        e.coopft_outputs = str(out_dir)
    except (AttributeError, TypeError):
        pass
