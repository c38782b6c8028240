"""The controller side's run loop for ``hardware: true`` (``coopft simulate`` dispatches here).

Lock-step (``link.mode: lockstep``), per control tick t_k:

1. wait for a new status (sequence number not seen yet) for at most ``link.status_timeout`` s of wall time
   (``link.connect_timeout`` for the first); a re-sent status means our last command was lost: send it
   again;
2. ``AdvanceTo(t_k + 2 * offset)``: the subscriber latches the status, every controller-side system updates
   at t_k reading it, and the command publisher sends the tick's command ``offset`` after t_k
   (:data:`coopft_drake.hardware.interface.COMMAND_OFFSET_FRACTION`);
3. if ``link_status`` reports a link fault (the supervisor and the command encoder have already engaged
   every brake in that command) or the measured chain diverged: log why, send the safe command (zero
   torque, every brake) and stop.

Pairing (docs/lcm_link.md): the status decoder pairs with the nonce of the first status it accepts and
the command encoder copies it into every command; a status with another nonce is a ``foreign`` link
fault. When the paired board reports that it refused a command (``servo_status_t.command_fault``, seen on
any status, a re-send included) the run stops the same way with ``link_fault.kind: refused_by_board``;
``link.board_commands_refused`` has the board's counts per reason.

Real time (``link.mode: realtime``): the same, but the wait for tick k ends at the wall-clock deadline
t0 + t_k + period / 2 (t0: when the first status arrived) whether or not a new status came.

An exception or an interrupt (Ctrl-C; ``coopft servo``-style SIGTERM handling is the caller's) sends the
safe command too, and the outputs are written before it is re-raised (``error`` in the summary).

The summary has the fields of docs/interface.md §2 with their types, as far as this side can know them: the fault
schedule and the true plant state are the board's (its own summary.json has them), so
``"fault_schedule": "servo_board"`` says the fault fields are not judged here: ``faults_injected`` is
``[]``, ``false_alarm`` false, ``first_detection_delay``, ``isolated_correctly`` and ``max_stray`` null
(``detections`` and ``reconfigurations`` are this side's own). ``final_load_error`` /
``max_loop_closure_error`` come from the encoder readings (``final_load_error_source: "encoders"``).
``link_fault`` is null or {time, kind, detail}.
"""

import dataclasses
import logging
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

from coopft_drake.hardware.interface import COMMAND_OFFSET_FRACTION, join_nonce, limits_from_scenario
from coopft_drake.hardware.lcmtypes import servo_status_t
from coopft_drake.hardware.link import COMMAND_REFUSALS, LINK_FAULT_NAMES, LINK_MISSING, LINK_OK, describe_link_fault
from coopft_drake.hardware.messages import safe_command
from coopft_drake.kinematics.planar import loop_closure_errors
from coopft_drake.scenario import Scenario
from coopft_drake.simulation.diagram import CoopftDiagram, build_diagram
from coopft_drake.simulation.interrupts import poll
from coopft_drake.simulation.outputs import write_outputs
from coopft_drake.simulation.stepping import DIVERGENCE_LOOP_ERROR
from coopft_drake.simulation.summary import (
    RunResult,
    collect_log,
    controller_side_final_state,
    make_summary,
    state_output,
)

log = logging.getLogger("coopft_drake")


class StatusMonitor:
    """What the run loop knows of the status stream: newest sequence number, message count, duplicates,
    undecodable messages, and what the board says of our commands: ``board_fault`` (None, or the reason
    of the first command it refused, from a status carrying the nonce of the first status seen) and
    ``board_refused`` (its counts per reason). (The diagram's subscriber holds the message itself; its
    decoder does the pairing checks.)"""

    UNDECODABLE_SEQ = -(2**62)
    """``latest_seq`` after bytes that do not decode: differs from any seen, so the wait ends and the next
    step's checks see the subscriber's stand-in message (a ``malformed`` link fault)."""

    def __init__(self, lcm, channel: str):
        self.count = 0
        self.latest_seq = None
        self.duplicates = 0
        self.undecodable = 0
        self.nonce = None
        self.board_fault = None
        self.board_refused = dict.fromkeys(COMMAND_REFUSALS, 0)
        lcm.Subscribe(channel, self._on_message)

    def _on_message(self, data: bytes) -> None:
        try:
            msg = servo_status_t.decode(data)
            seq = int(msg.seq)
        except Exception:  # a handler must not throw; the subscriber's TolerantSerializer makes it a stand-in
            seq = self.UNDECODABLE_SEQ
            self.undecodable += 1
        else:
            if self.nonce is None and msg.nonce != 0:
                self.nonce = int(msg.nonce)
            if msg.nonce == self.nonce:
                self.board_refused = {r: int(c) for r, c in zip(COMMAND_REFUSALS, msg.commands_refused, strict=True)}
                if 0 < msg.command_fault <= len(COMMAND_REFUSALS) and self.board_fault is None:
                    self.board_fault = COMMAND_REFUSALS[msg.command_fault - 1]
        if seq == self.latest_seq:
            self.duplicates += 1
        self.count += 1
        self.latest_seq = seq


def wait_for_status(lcm, monitor: StatusMonitor, seen_seq, deadline: float, idle=None, on_duplicate=None) -> bool:
    """Pumps ``lcm`` until a status with a sequence number other than ``seen_seq`` arrives (True) or the
    wall clock passes ``deadline`` (False). ``idle`` is called between pumps (in-process tests run the
    board there); ``on_duplicate`` when the newest status is a re-send of ``seen_seq``."""
    duplicates = monitor.duplicates
    while True:
        if (monitor.count > 0 and monitor.latest_seq != seen_seq) or monitor.board_fault is not None:
            return True
        if monitor.duplicates != duplicates:
            duplicates = monitor.duplicates
            if on_duplicate is not None:
                on_duplicate()
        remaining = deadline - time.perf_counter()
        if remaining <= 0:
            return False
        if idle is not None:
            idle()
            lcm.HandleSubscriptions(0 if monitor.latest_seq != seen_seq else 1)
        else:
            lcm.HandleSubscriptions(max(1, min(10, int(1000 * remaining))))


def _measured_divergence(built: CoopftDiagram, context) -> str | None:
    """Why the joint readings say the chain is tearing apart, or None (the run loop's stop test). The
    readings are the kinematic FDI's ``joint_position_corrected`` (what the controller uses): a raw
    encoder reading with a JPF breaks the loop closure by itself although the chain is intact."""
    q = state_output(built, "kinematic_fdi", "joint_position_corrected", context)
    if loop_closure_errors(q, built.cooperative.geometry).max() > DIVERGENCE_LOOP_ERROR:
        return f"measured loop-closure error above {DIVERGENCE_LOOP_ERROR} m (FDI-corrected joint readings)"
    return None


def simulate_hardware(scenario: Scenario, out_dir=None, *, lcm=None, idle=None, progress: bool = False):
    """Runs the controller side of ``scenario`` against a servo board on ``lcm`` (None = ``scenario.lcm_url``).

    ``idle``: called while waiting for a status (in-process tests pass the board's ``poll``). Returns a
    :class:`coopft_drake.simulation.summary.RunResult`; writes summary.json, log.npz, figures/ like
    :func:`coopft_drake.simulation.run.simulate`.
    """
    wall0 = time.perf_counter()
    built = build_diagram(scenario, lcm=lcm)
    s = built.scenario
    lcm = built.lcm
    link = s.link
    period = s.control.period
    n = 3 * s.plant.arms
    monitor = StatusMonitor(lcm, link.status_channel)
    simulator = Simulator(built.diagram)
    context = simulator.get_mutable_context()
    encoder = built.station.diagram.GetSubsystemByName("command_encoder")
    status_decoder = built.station.diagram.GetSubsystemByName("status_decoder")
    ticks = int(np.floor(s.duration / period + 1e-9))
    after_tick = 2.0 * COMMAND_OFFSET_FRACTION * period
    stop = {"link_fault": None, "divergence": None}
    resent = [0]
    error = None

    def resend_command():
        msg = encoder.GetOutputPort("servo_command").Eval(encoder.GetMyContextFromRoot(context))
        lcm.Publish(link.command_channel, msg.encode())
        resent[0] += 1

    def paired_nonce() -> int:
        """The nonce the status decoder paired with (that of the first status seen before its first tick)."""
        pair = status_decoder.GetOutputPort("pairing").Eval(status_decoder.GetMyContextFromRoot(context))
        return join_nonce(pair) or (monitor.nonce or 0)

    def stop_safely(k: int):
        nonce = paired_nonce()
        for _ in range(3):  # UDP may drop one
            lcm.Publish(link.command_channel, safe_command(k * period, k, n, nonce).encode())

    seen = None
    k = -1
    t0_wall = loop_end = None
    try:
        if not wait_for_status(lcm, monitor, None, time.perf_counter() + link.connect_timeout, idle):
            detail = f"no status from the servo board within link.connect_timeout = {link.connect_timeout:g} s"
            stop["link_fault"] = {"time": 0.0, "kind": LINK_FAULT_NAMES[LINK_MISSING], "detail": detail}
            log.warning("link fault before the first tick: %s (nothing was commanded)", detail)
        else:
            t0_wall = time.perf_counter()
            simulator.Initialize()
            for k in range(ticks):
                t_k = k * period
                if k > 0:
                    if link.mode == "lockstep":
                        deadline = time.perf_counter() + link.status_timeout
                    else:
                        deadline = t0_wall + t_k + 0.5 * period
                    wait_for_status(lcm, monitor, seen, deadline, idle, resend_command)
                seen = monitor.latest_seq
                if monitor.board_fault is not None:
                    detail = (
                        f"the servo board refused a command ({monitor.board_fault}) and braked for good; "
                        f"refused per reason: {monitor.board_refused}"
                    )
                    stop["link_fault"] = {"time": t_k, "kind": "refused_by_board", "detail": detail}
                    log.warning("link fault at t = %.3f s (refused_by_board): %s; run stopped", t_k, detail)
                    stop_safely(k)
                    break
                poll()  # a Ctrl-C or SIGTERM recorded by the CLI stops the run here (brakes on, outputs written)
                simulator.AdvanceTo(t_k + after_tick)
                status = state_output(built, "station", "link_status", context)
                if int(status[0]) != LINK_OK:
                    detail = describe_link_fault(status, limits_from_scenario(s))
                    kind = LINK_FAULT_NAMES[int(status[0])]
                    stop["link_fault"] = {"time": float(status[1]), "kind": kind, "detail": detail}
                    log.warning("link fault at t = %.3f s (%s): %s; every brake engaged, run stopped", status[1], kind, detail)
                    stop_safely(k)
                    break
                why = _measured_divergence(built, context)
                if why is not None:
                    stop["divergence"] = why
                    log.warning("run diverged at t = %.3f s: %s; every brake engaged, run stopped", t_k, why)
                    stop_safely(k)
                    break
            else:
                simulator.AdvanceTo(s.duration)  # the logs of the last tick are published at its end
            loop_end = time.perf_counter()
    except BaseException as e:  # Ctrl-C included: the safe command first, then the outputs, then re-raised
        error = e
        if isinstance(e, KeyboardInterrupt):
            log.warning("hardware run interrupted at t = %.4f s: safe command sent", context.get_time())
        else:
            log.error("hardware run failed at t = %.4f s: %s", context.get_time(), e)
        try:
            stop_safely(max(k, 0))
        except Exception as e2:
            log.error("the safe command could not be sent: %s", e2)
    wall = time.perf_counter() - wall0
    data = collect_log(built, context, truth=False)
    data.update(controller_side_final_state(built, context))
    summary = make_summary(
        built, data, context.get_time(), wall, error, divergence=stop["divergence"], truth=False, link_fault=stop["link_fault"]
    )
    summary["link"] = {
        "statuses_received": monitor.count,
        "duplicate_statuses": monitor.duplicates,
        "undecodable_statuses": monitor.undecodable,
        "board_commands_refused": dict(monitor.board_refused),
        "commands_resent": resent[0],
        "ticks": k + 1,
        "loop_wall_time": None if loop_end is None else loop_end - t0_wall,  # first status to the end
    }
    if out_dir is not None:
        write_outputs(Path(out_dir), built, summary, data)
    if error is not None:
        raise error
    return RunResult(summary=summary, log=data)


def simulate_in_process(scenario: Scenario, board_scenario: Scenario | None = None, out_dir=None):
    """Both sides in this process over one ``memq://`` DrakeLcm (a memq bus is not shared between
    instances): the board (``board_scenario``, default the same scenario with ``hardware: false``) runs in
    lock-step from the controller's waits. Returns (controller RunResult, board ServoBoard)."""
    from pydrake.lcm import DrakeLcm

    from coopft_drake.hardware.servo import ServoBoard

    lcm = DrakeLcm("memq://")
    board_scenario = dataclasses.replace(scenario, hardware=False) if board_scenario is None else board_scenario
    controller = dataclasses.replace(scenario, hardware=True, lcm_url="memq://")
    board = ServoBoard(dataclasses.replace(board_scenario, lcm_url="memq://"), lcm)
    board.start()
    try:
        result = simulate_hardware(controller, out_dir, lcm=lcm, idle=board.poll)
        lcm.HandleSubscriptions(0)  # the last command: the board simulates the last period
        board.poll()
    finally:
        board.finish("the controller side stopped")  # no-op when the board has finished its run
    return result, board
