"""The log and the summary of a run, one builder for simulated and hardware runs.

A simulated run has the plant truth (``truth=True``): the logged true plant state, the fault schedule.
The controller side of a hardware run (``truth=False``) has neither -- the board owns them -- so its log
puts the encoders' view where the truth would be, and its summary says ``"fault_schedule":
"servo_board"``: ``faults_injected`` ``[]``, ``false_alarm`` false, ``first_detection_delay``,
``isolated_correctly``, ``max_stray`` null, ``final_load_error`` from the encoders
(``final_load_error_source: "encoders"``); ``link`` gives its ``lcm_url``, ``link_mode`` and
``link_fault``.
"""

from dataclasses import dataclass, field

import numpy as np

from coopft_drake.control.modes import Phase, controller_mode
from coopft_drake.control.trajectory import evaluate_plan
from coopft_drake.evaluation.counting import confirmed_isolation
from coopft_drake.kinematics.planar import arm_kinematics_terms, mean_load_pose
from coopft_drake.scenario import Scenario
from coopft_drake.simulation import metrics
from coopft_drake.simulation.diagram import CONTROL_LOG_DELAY, CoopftDiagram, nominal_plan
from coopft_drake.supervisor.records import Event, read_transitions

SQUEEZE_TRANSIENT = 0.5
"""[s] after the start: the squeeze loop builds up from zero within this time (summary field
``squeeze_error_after_transient`` covers the rest of the run)."""


@dataclass
class RunResult:
    summary: dict
    log: dict = field(default_factory=dict)


def collect_log(built: CoopftDiagram, context, *, truth: bool = True) -> dict:
    """Logged signals as numpy arrays, time along axis 0 (arrays of shape (N, dim)).

    ``truth``: the diagram logs the true plant state (``plant_state``; a simulated run): ``q_true``,
    ``v_true``, ``load_pose_true``, ``loop_closure_error`` come from it at the plant's log times
    (``true_time``). Without (the controller side of a hardware run) the encoder readings stand in for
    the truth at the control ticks (``q_true`` = the measured joints, ``load_pose_true`` =
    ``load_pose_measured``, ``loop_closure_error`` = ``loop_closure_error_measured``; no ``v_true``)."""
    cp = built.cooperative
    period = built.scenario.control.period
    out = {}
    for name, sink in built.loggers.items():  # name -> LoggedSignal
        t, data = sink.read(context)
        t, data = t.copy(), data.T.copy()
        if name != "plant_state":  # control-rate logs: the value of tick k is published at tick k + 1
            t = t - CONTROL_LOG_DELAY * period
            keep = t > -1e-9
            t, data = np.maximum(t[keep], 0.0), data[keep]
        out[f"{name}_time"] = t
        out[name] = data
    q_at = out["joint_position_measured"]
    if truth:
        nq = cp.plant.num_positions()
        x = out.pop("plant_state")
        out["true_time"] = out.pop("plant_state_time")
        out["q_true"] = x[:, cp.position_indices] if len(x) else np.zeros((0, 3 * cp.num_arms))
        out["v_true"] = x[:, nq + cp.position_indices] if len(x) else np.zeros((0, 3 * cp.num_arms))
        out["load_pose_true"] = metrics.load_pose_series(out["q_true"], cp.geometry)
        out["load_pose_desired"] = _desired_pose(built, out, out["true_time"])
        out["loop_closure_error"] = metrics.loop_closure_series(out["q_true"], cp.geometry)
    else:
        out["load_pose_desired"] = _desired_pose(built, out, out["joint_position_measured_time"])
        out["loop_closure_error_measured"] = metrics.loop_closure_series(q_at, cp.geometry)
    # The wrenches in world axes and their squeeze part, rotated with the joint angles read at the same tick.
    h_world = metrics.world_wrenches(q_at, out["wrist_wrench_measured"], cp.geometry)
    out["wrist_wrench_world"] = h_world
    out["squeeze_wrench"] = metrics.squeeze_series(q_at, h_world, cp.geometry)
    out["squeeze_force"] = metrics.squeeze_force_magnitude(out["squeeze_wrench"], cp.num_arms)
    out["time"] = out["joint_position_measured_time"]
    # What the controller estimated: the load pose from the measured joints (mean over the arms, eq 4).
    phi = ([term[1] for term in arm_kinematics_terms(q, cp.geometry)] for q in q_at)  # eq 4 of every arm
    out["load_pose_measured"] = np.array([mean_load_pose(p) for p in phi]).reshape(-1, 3)
    if not truth:  # the figures plot "true" against desired: here the encoders' view stands in for the truth
        out["true_time"] = out["time"]
        out["q_true"] = q_at
        out["load_pose_true"] = out["load_pose_measured"]
        out["loop_closure_error"] = out["loop_closure_error_measured"]
    return out


def _desired_pose(built: CoopftDiagram, out: dict, times: np.ndarray) -> np.ndarray:
    """(N, 3) the load pose the controller was sent to at ``times``: the hybrid controller's nominal plan,
    replaced from each tick on by what the trajectory source gave it (a supervisor's replan included;
    after the last logged tick the plan's own end, or a replanned goal held); the start pose otherwise."""
    s = built.scenario
    if s.control.controller != "hybrid":
        return np.tile(np.asarray(s.plant.load_initial_pose, dtype=float), (len(times), 1))
    plan = nominal_plan(s)
    want = np.zeros((len(times), 3))
    td, xd = out["load_desired_time"], out["load_desired"][:, :3]
    inside = np.zeros(len(times), dtype=bool)
    if len(td):
        k = np.searchsorted(td, times + 1e-9) - 1
        inside = (k >= 0) & (times <= td[-1] + 1e-9)
        want[inside] = xd[k[inside]]
    outside = np.flatnonzero(~inside)  # before the first logged tick and after the last: the plan itself
    want[outside] = np.array([evaluate_plan(plan, t)[0] for t in times[outside]]).reshape(-1, 3)
    if len(td) and np.abs(xd[-1] - evaluate_plan(plan, td[-1])[0]).max() > 1e-9:
        want[~inside & (times > td[-1])] = xd[-1]  # replanned: after the log ends, hold the replanned goal
    return want


def make_summary(
    built: CoopftDiagram,
    data: dict,
    sim_time: float,
    wall: float,
    error,
    *,
    divergence: str | None = None,
    truth: bool = True,
    link_fault: dict | None = None,
) -> dict:
    """The summary of a run (docs/interface.md §2) (``data``: :func:`collect_log` with the same ``truth``, plus
    :func:`controller_side_final_state`). ``divergence``: why the run was stopped as diverged, or None;
    ``error``: the exception that ended it, or None. ``truth=False`` (the controller side of a hardware
    run, see the module docstring) adds the link fields (``link_fault``: None or {time, kind, detail}) and
    does not judge the fault fields."""
    s = built.scenario
    hybrid = s.control.controller == "hybrid"
    pose, want = data["load_pose_true"], data["load_pose_desired"]
    if len(pose):
        final_err = metrics.final_pose_error(pose[-1], want[-1])
    else:
        nan = float("nan") if truth else None
        final_err = {"position": nan, "orientation": nan}
    stopped = divergence is not None or link_fault is not None
    summary = {
        "completed": error is None and not stopped and sim_time >= s.duration - 1e-9,
        "diverged": divergence is not None,
        "divergence_reason": divergence,
        "sim_time": float(sim_time),
        "wall_time": float(wall),
        "realtime_rate": float(sim_time / wall) if wall > 0 else None,
    }
    if not truth:
        summary |= {
            "hardware": True,
            "lcm_url": s.lcm_url,
            "link_mode": s.link.mode,
            "link_fault": link_fault,
            "fault_schedule": "servo_board",
        }
    summary |= fault_fields(s, data, truth=truth)
    summary["final_load_error"] = final_err
    if not truth:
        summary["final_load_error_source"] = "encoders"
    summary |= {
        "max_squeeze_force": float(np.max(data["squeeze_force"])) if len(data["squeeze_force"]) else 0.0,
        "max_loop_closure_error": float(np.max(data["loop_closure_error"])) if len(data["loop_closure_error"]) else 0.0,
        "controller": s.control.controller,
        "tracking_rms": metrics.tracking_rms(pose, want),
        "squeeze_force_desired": s.control.squeeze_force if hybrid else None,
        "remaining_goal_error": _remaining_goal_error(s, data),
        "squeeze_force_final": float(np.mean(data["squeeze_force"][-10:])) if len(data["squeeze_force"]) else None,
        "squeeze_error_after_transient": metrics.squeeze_relative_error(
            data["time"], data["squeeze_wrench"], s.plant.arms, s.control.squeeze_force, SQUEEZE_TRANSIENT
        )
        if hybrid
        else None,
        "arms": s.plant.arms,
        "load_mass": s.plant.load_mass,
        "seed": s.seed,
    }
    if error is not None:
        summary["error"] = f"{type(error).__name__}: {error}" if str(error) else type(error).__name__
    return summary


def _remaining_goal_error(s: Scenario, data: dict):
    """How far the goal the load was finally sent to lies from the scenario's goal (a replan after an LJF
    aims at the nearest goal reachable with the joint locked); None without a replan."""
    mode = data.get("controller_mode")
    if mode is None or controller_mode(mode).phase == Phase.NORMAL or not len(data["load_pose_desired"]):
        return None
    return metrics.final_pose_error(data["load_pose_desired"][-1], nominal_plan(s).goal)


def controller_side_final_state(built: CoopftDiagram, context) -> dict:
    """The FDIs' latched declarations and the supervisor's final mode and transitions at the end of a run
    (what the summary's fault fields are made from; the same for simulated and hardware runs)."""
    out = {"sensor_fault_times": state_output(built, "kinematic_fdi", "sensor_faults", context)}
    if built.diagram.HasSubsystemNamed("neural_fdi"):
        out["joint_fault_times"] = state_output(built, "neural_fdi", "joint_faults", context)
    if built.diagram.HasSubsystemNamed("supervisor"):
        out["controller_mode"] = state_output(built, "supervisor", "controller_mode", context)
        out["transitions"] = state_output(built, "supervisor", "transitions", context)
    return out


def state_output(built: CoopftDiagram, system: str, port: str, context) -> np.ndarray:
    """A copy of the value of output ``port`` of the diagram's subsystem ``system`` in the root ``context``."""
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
    time, the law that runs from then on (``controller``: passive, locked, braking, testing, stopped), the
    trajectory strategy, the event and, for a switch, the fault it answers (a safe stop: the reason; an
    active test: its outcome, the joint it found and ``fault_found``, the fault the switch after it answers,
    None when it cancelled the declaration)."""
    if transitions is None:
        return []
    out, law = [], "fault_free"
    for tr in read_transitions(transitions):
        j = tr.joint
        entry = {"time": tr.time, "event": tr.event.label, "strategy": tr.strategy.label if tr.strategy is not None else None}
        if tr.event in (Event.PASSIVE, Event.LOCKED):
            law = "passive" if tr.event is Event.PASSIVE or law == "passive" else "locked"
            kind = "FSJF" if tr.event is Event.PASSIVE else "LJF"
            entry |= {"controller": law, "fault": f"{kind} arm {j // 3 + 1} joint {j % 3 + 1}"}
        elif tr.event in (Event.BRAKE, Event.ALARM, Event.CHECK):  # every brake (after an alarm, the hedge's test)
            entry |= {"controller": "braking"}
        elif tr.event is Event.SEARCH:  # lost tracking: every brake, then a test for a further fault
            entry |= {"controller": "braking", "reason": tr.reason.label if tr.reason is not None else None}
        elif tr.event is Event.TEST:  # active isolation: the joint the test found, and whether it moved the fault
            entry |= {
                "controller": "testing",
                "outcome": tr.reason.label,
                "reason": tr.reason.label,
                "joint_found": f"arm {j // 3 + 1} joint {j % 3 + 1}",
            }
        elif tr.event in (Event.RELEASE, Event.CANCEL):  # a cancelled declaration: the law before it again
            entry |= {"controller": law}
        else:
            entry |= {"controller": "stopped", "reason": tr.reason.label if tr.reason is not None else None}
        out.append(entry)
    for k, entry in enumerate(out):
        if entry["event"] == Event.TEST.label:
            after = out[k + 1] if k + 1 < len(out) else {}
            entry["fault_found"] = after.get("fault")
    return out


def active_test_fields(reconfigurations: list, data: dict) -> dict | None:
    """The first active isolation test of the run: its start (the brake) and end (the decision) [s], its
    outcome, and the load's largest motion [m, rad] while the brakes stop the chain (``stop_motion``: the
    first tick, from the pose at the start) and during the test proper (``test_motion``: from the pose
    one control period later to the decision); None without a test."""
    test = next((r for r in reconfigurations if r.get("event") == Event.TEST.label), None)
    if test is None:
        return None
    start = max(
        (r["time"] for r in reconfigurations if r.get("event") == Event.BRAKE.label and r["time"] <= test["time"]),
        default=test["time"],
    )
    out = {
        "start": start,
        "end": test["time"],
        "duration": test["time"] - start,
        "outcome": test["outcome"],
        "stop_motion": None,
        "test_motion": None,
    }
    t, pose = data["true_time"], data["load_pose_true"]
    period = data["time"][1] - data["time"][0] if len(data["time"]) > 1 else 0.0
    for name, t0, t1 in (("stop_motion", start, start + period), ("test_motion", start + period, test["time"])):
        sel = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
        if np.any(sel):
            dev = metrics.pose_difference(pose[sel], pose[np.flatnonzero(sel)[0]])
            out[name] = {
                "position": float(np.linalg.norm(dev[:, :2], axis=1).max()),
                "orientation": float(np.abs(dev[:, 2]).max()),
            }
    return out


def fault_fields(s: Scenario, data: dict, *, truth: bool = True) -> dict:
    """The fault part of the summary (docs/interface.md §2, counting rules of §4). ``truth=False`` (no fault
    schedule on this side: a hardware run's controller) lists this side's detections and
    reconfigurations but judges nothing: ``faults_injected`` ``[]``, ``false_alarm`` false,
    ``first_detection_delay``, ``isolated_correctly``, ``max_stray`` null.

    ``time_to_confirmed_isolation`` [s]: from the onset to the first reconfiguration that answers a
    fault (coopft_drake.evaluation.counting.confirmed_isolation: after an active test the fault it
    confirmed or corrected; without one the FDI's declaration as switched on); null when there is none.
    ``confirmed_isolation``: that reconfiguration's kind, arm and joint (and time), ``active_test``:
    :func:`active_test_fields`."""
    injected = [
        {"kind": f.kind, "arm": f.arm, "joint": f.joint, "onset": f.onset, "clear": f.clear}
        | ({"mode": f.mode, "magnitude": f.magnitude} if f.kind in ("JPF", "JVF") else {})
        for f in (s.faults if truth else ())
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
    law = "fault_free"  # a substituted reading leaves the law in force (e.g. the passive law of an earlier FSJF)
    for r in reconfigurations:
        if r["strategy"] == "estimated_reading":
            r["controller"] = law
        else:
            law = r["controller"]
    out = {
        "faults_injected": injected,
        "detections": detections,
        "first_detection_delay": None,
        "time_to_confirmed_isolation": None,
        "isolated_correctly": None,
        "confirmed_isolation": None,
        "false_alarm": False,
        "reconfigurations": reconfigurations,
        "safe_stop": next(
            ({"time": r["time"], "reason": r["reason"]} for r in reconfigurations if r["controller"] == "stopped"), None
        ),
        "max_stray": None,
        "active_test": active_test_fields(reconfigurations, data) if len(data.get("time", ())) else None,
    }
    if not truth:
        return out
    if not injected:
        out["false_alarm"] = bool(detections)
        return out
    first = min(s.faults, key=lambda f: f.onset)
    before = [d for d in detections if d["time"] < first.onset - 1e-9]
    after = [d for d in detections if d["time"] >= first.onset - 1e-9]
    out["false_alarm"] = bool(before)
    record = {"fault": {"onset": first.onset}, "reconfigurations": reconfigurations}
    confirmed = confirmed_isolation(record)
    if confirmed is not None:
        out["confirmed_isolation"] = confirmed
        out["time_to_confirmed_isolation"] = confirmed["time"] - first.onset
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
