"""``coopft servo``: the servo-board stand-in, i.e. the simulated station behind LCM.

The board's process owns the plant, the sensor models and the fault schedule (its own scenario; the
controller side never sees them). Its diagram, named ``servo_board``:

    command_decoder (:class:`ServoCommandDecoder`) -> station (:func:`coopft_drake.plant.station.make_station`:
    plant, encoders, velocity filter, wrist F/T, fault injection) -> status_sampler (:class:`ServoStatusSampler`)

and :class:`ServoBoard` runs it. There is no LCM subscriber in the diagram: the board's run loop checks
every message of ``link.command_channel`` (:func:`coopft_drake.hardware.link.check_command`) and only an
admitted command reaches the decoder's input (fixed there by the loop).

At every control tick t_k it publishes the station's readings at t_k (what the in-process controller reads
at its tick), and applies the command of tick k from the plant step after t_k on (the step at t_k still uses
the command of tick k-1, as in the in-process diagram); brakes and locked-joint faults act inside the
station (coopft_drake/plant/brakes.py). Modes (``link.mode``):

- ``lockstep``: the board waits for the command of tick k before it simulates the period after t_k, so
  the result equals the in-process simulation (tests/test_hardware_lockstep.py);
- ``realtime``: the board advances plant step by plant step on the wall clock and applies a command from
  the step after it arrives; its watchdog engages every brake (zero torque) and ends the run when no new
  command came for more than ``link.max_missed_periods`` periods.

Pairing (docs/lcm_link.md): the board draws a random 63-bit nonce at start and publishes it in every
status; the controller side copies it into every command. A command with another nonce, out of sequence
(lock-step: exactly the current tick's seq; an exact re-send of the last one is ignored), of the wrong
size, non-finite, or bytes that do not decode is a link fault: the board engages every brake with zero
torque for good, never applies it, counts it per reason (``commands_refused`` in the summary and in every
later status, ``command_fault`` says which came first), publishes that status and ends the run
(``link_fault``, ``completed: false``).

Both stop at the scenario's ``duration``, when no command came for ``link.command_timeout`` s of wall
time (the watchdog of either mode), or on a refused command (above) -- every brake engaged first -- and
write ``summary.json`` / ``log.npz`` with the true plant motion. A tripped watchdog always means
``completed: false`` and a ``stop_reason``.
For tests, ``link.faults`` makes the board itself break the link (:func:`injected_status`).
"""

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from coopft_drake.hardware.interface import open_lcm
from coopft_drake.hardware.lcmtypes import servo_command_t
from coopft_drake.hardware.servo_link import BoardLinkEnd, active_link_faults, draw_nonce, injected_status
from coopft_drake.hardware.servo_systems import ServoCommandDecoder, ServoStatusSampler
from coopft_drake.kinematics.planar import loop_closure_errors
from coopft_drake.plant.station import make_station
from coopft_drake.scenario import Scenario
from coopft_drake.simulation import metrics
from coopft_drake.simulation.diagram import nominal_plan
from coopft_drake.simulation.stepping import control_tick_boundaries, plant_divergence

__all__ = [
    "SAMPLE_DELAY_FRACTION",
    "ServoBoard",
    "ServoCommandDecoder",
    "ServoStatusSampler",
    "active_link_faults",
    "draw_nonce",
    "injected_status",
    "step_boundaries",
]

log = logging.getLogger("coopft_drake")


SAMPLE_DELAY_FRACTION = 1e-2
"""The board publishes the status of tick t_k at t_k + this fraction of the plant step (after the tick's
events: the plant's step from t_k and the sampler's update), and latches a command that arrived then from
that instant on: the plant's next step at t_k + h uses it, as in the in-process diagram."""


def step_boundaries(scenario: Scenario) -> tuple:
    """(Where the board stops, the subset where it publishes a status). Stops: the in-process run loop's
    boundaries (:func:`coopft_drake.simulation.stepping.control_tick_boundaries`: rounded control ticks and the end),
    plus t_k + delta for each tick, delta = SAMPLE_DELAY_FRACTION * plant step (the publish
    points); none after the end (a rounded tick may lie a hair past it)."""
    d, period = scenario.duration, scenario.control.period
    k_max = int(np.floor(d / period + 1e-9))
    delta = SAMPLE_DELAY_FRACTION * scenario.plant.time_step
    publish = {k * period + delta for k in range(k_max) if k * period + delta < d}
    return sorted(t for t in set(control_tick_boundaries(scenario)) | publish if t <= d), sorted(publish)


@dataclass
class _Watchdog:
    time: float
    reason: str


class ServoBoard(BoardLinkEnd):
    """The servo-board stand-in on the bus ``lcm`` (a DrakeLcm; None = open ``scenario.lcm_url``).

    Blocking use: :meth:`run`. In one process with the controller side (tests over ``memq://``):
    :meth:`start`, then :meth:`poll` whenever the controller waits (lock-step only), then :meth:`finish`.
    The state here is the run loop's (messages seen, wall clocks), not a System's: the diagram's state is
    all in its Context. ``nonce``: the pairing nonce (default: :func:`draw_nonce`; tests fix it).
    """

    def __init__(self, scenario: Scenario, lcm=None, nonce: int | None = None):
        self.scenario = scenario
        self.lcm = open_lcm(scenario.lcm_url) if lcm is None else lcm
        n = 3 * scenario.plant.arms
        self._n, self._T = n, scenario.control.period
        self.nonce = draw_nonce() if nonce is None else int(nonce)
        if not 0 < self.nonce < 2**63:
            raise ValueError(f"a pairing nonce is an int64 > 0, not {self.nonce}")
        builder = DiagramBuilder()
        self.station = make_station(scenario)
        station = builder.AddNamedSystem("station", self.station.diagram)
        self._decoder = builder.AddNamedSystem("command_decoder", ServoCommandDecoder(n))
        self._encoder = builder.AddNamedSystem("status_sampler", ServoStatusSampler(n, self._T))
        for name in ("joint_torque_commanded", "joint_brake_commanded"):
            builder.Connect(self._decoder.GetOutputPort(name), station.GetInputPort(name))
        for name in ("joint_position_measured", "joint_velocity_estimated", "wrist_wrench_measured"):
            builder.Connect(station.GetOutputPort(name), self._encoder.GetInputPort(name))
        builder.Connect(
            self._decoder.GetOutputPort("joint_brake_commanded"), self._encoder.GetInputPort("joint_brake_applied")
        )
        builder.Connect(self._decoder.GetOutputPort("command_seq"), self._encoder.GetInputPort("command_seq"))
        self.diagram = builder.Build()
        self.diagram.set_name("servo_board")
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self._dec_ctx = self._decoder.GetMyMutableContextFromRoot(self.context)
        self._decoder.GetInputPort("servo_command").FixValue(self._dec_ctx, servo_command_t())  # none yet
        self._boundaries, self._publish_points = step_boundaries(scenario)
        self._init_link(scenario)
        self._k = 0
        self._started = self._done = False
        self._watchdog = None
        self._link_fault = None
        self._stop_reason = None
        self._samples = []  # (t, true q) at each tick
        self.summary = None

    @property
    def cooperative(self):
        return self.station.cooperative

    # -- shared steps -----------------------------------------------------------------------------------
    def start(self) -> None:
        """Initializes the simulation and publishes the status of tick 0."""
        self._wall0 = time.perf_counter()
        self.simulator.Initialize()
        self._record_sample()
        self._advance_to(self._publish_points[0])  # the events of t = 0: the plant's first step, the sample
        self._publish_status()
        self._started = True
        self._wait_start = self._resend_at = time.perf_counter()

    def _true_q(self) -> np.ndarray:
        plant = self.cooperative.plant
        x = plant.get_state_output_port().Eval(plant.GetMyContextFromRoot(self.context))
        return self.cooperative.stacked_positions(x[: plant.num_positions()])

    def _record_sample(self) -> None:
        self._samples.append((self.context.get_time(), self._true_q()))

    def _advance_to(self, t_next: float) -> str | None:
        """Simulates to t_next through the boundaries; a divergence reason or None."""
        for b in self._boundaries:
            if self.context.get_time() + 1e-12 < b <= t_next + 1e-12:
                self.simulator.AdvanceTo(b)
        return plant_divergence(self, self.context)

    def trip_watchdog(self, reason: str) -> None:
        """Engages every brake with zero torque for good, and records why."""
        if self._watchdog is not None:
            return
        self._decoder.trip(self._decoder.GetMyMutableContextFromRoot(self.context))
        self._watchdog = _Watchdog(self.context.get_time(), reason)
        log.warning("servo board: every brake engaged at t = %.3f s: %s", self.context.get_time(), reason)

    # -- lock-step ------------------------------------------------------------------------------------
    def poll(self) -> bool:
        """One non-blocking lock-step step: if the command of the current tick has arrived, simulate one
        period and publish the next status; else re-send the status or time out. True when finished."""
        if self._done:
            return True
        if self._stop_if_refused():
            return True
        now = time.perf_counter()
        link = self.scenario.link
        if self._command_seq == self._k:  # the command of this tick was admitted (check_command)
            last = self._k + 1 >= len(self._publish_points)
            t_next = self.scenario.duration if last else self._publish_points[self._k + 1]
            why = self._advance_to(t_next)
            self._k += 1
            self._record_sample()
            if why is not None:
                self.trip_watchdog(f"plant diverged: {why}")
                self.finish(f"plant diverged: {why}")
                return True
            if last:
                self.finish(None)
                return True
            self._publish_status()
            self._wait_start = self._resend_at = now
            return False
        limit = link.connect_timeout if self._commands == 0 else link.command_timeout
        if now - self._wait_start > limit:
            self.trip_watchdog(f"no command for {limit:g} s of wall time")
            self.finish(f"no command for {limit:g} s")
            return True
        if self._last_sent is not None and now - self._resend_at > link.resend_interval:
            self._resend_status()
            self._resend_at = now
        return False

    # -- real time ------------------------------------------------------------------------------------
    def _run_realtime(self) -> None:
        link = self.scenario.link
        h = self.scenario.plant.time_step
        while self._commands == 0:  # publish status 0 until the controller answers
            if self._stop_if_refused():
                return
            if time.perf_counter() - self._wait_start > link.connect_timeout:
                self.trip_watchdog(f"no command for {link.connect_timeout:g} s of wall time")
                self.finish(f"no command for {link.connect_timeout:g} s")
                return
            self.lcm.HandleSubscriptions(int(1000 * link.resend_interval))
            if self._commands == 0 and self._refusal is None:
                self._resend_status()
        wall0 = time.perf_counter() - self.context.get_time()  # board time now = the first command's arrival
        d = self.scenario.duration
        plant_steps = {j * h for j in range(1, int(np.floor(d / h + 1e-9)) + 1)}
        steps = sorted(t for t in set(self._boundaries) | plant_steps if self.context.get_time() + 1e-12 < t <= d)
        publish = set(self._publish_points)
        seq_at_tick, missed = self._command_seq, 0
        for t_next in steps:
            while (wait := wall0 + t_next - time.perf_counter()) > 0:
                self.lcm.HandleSubscriptions(max(1, int(1000 * wait)))
            if self._stop_if_refused():
                return
            self.simulator.AdvanceTo(t_next)
            if t_next not in publish:
                continue
            self._k += 1
            self._record_sample()
            why = plant_divergence(self, self.context)
            if why is not None:
                self.trip_watchdog(f"plant diverged: {why}")
                self.finish(f"plant diverged: {why}")
                return
            if time.perf_counter() - self._command_wall > link.command_timeout:
                self.trip_watchdog(f"no command for {link.command_timeout:g} s of wall time")
                self.finish(f"no command for {link.command_timeout:g} s")
                return
            missed = missed + 1 if self._command_seq == seq_at_tick else 0
            seq_at_tick = self._command_seq
            if missed > link.max_missed_periods:
                reason = f"no new command for {missed} control periods (limit {link.max_missed_periods})"
                self.trip_watchdog(reason)
                self.finish(reason)
                return
            self._publish_status()
        self._record_sample()
        self.finish(None)

    # -- either mode ----------------------------------------------------------------------------------
    def run(self, out_dir=None) -> dict:
        """Runs the board until the end of its scenario or a timeout; returns (and writes) the summary.

        On any exception, KeyboardInterrupt included (``coopft servo`` turns SIGTERM into one), the board
        first engages every brake with zero torque (the watchdog), then writes its outputs with the reason
        in ``stop_reason`` (and ``error``), then re-raises."""
        error = None
        try:
            self.start()
            if self.scenario.link.mode == "realtime":
                self._run_realtime()
            else:
                while not self.poll():
                    self.lcm.HandleSubscriptions(5)
        except BaseException as e:
            error = e
            raise
        finally:
            if error is not None:
                self._stop_on_error(error)
            if out_dir is not None:
                self.write_outputs(out_dir)
        return self.summary

    def _stop_on_error(self, error: BaseException) -> None:
        """The safe stop of :meth:`run` when ``error`` interrupts it (never raises: the outputs come next)."""
        if isinstance(error, KeyboardInterrupt):
            reason = f"interrupted ({str(error) or 'KeyboardInterrupt'})"
            log.warning("servo board %s at t = %.3f s", reason, self.context.get_time())
        else:
            reason = f"error: {type(error).__name__}: {error}"
            log.error("servo board failed at t = %.3f s: %s", self.context.get_time(), reason)
        try:
            self.trip_watchdog(reason)
        except Exception as e:  # a broken context must not keep the outputs from being written
            log.error("servo board: the watchdog could not engage the brakes: %s", e)
        if self._done:  # the error came after the run had finished (e.g. while writing the outputs)
            return
        try:
            self.finish(reason)
        except Exception as e:
            log.error("servo board: summary failed: %s", e)
            self._done = True
            self.summary = {"role": "servo_board", "completed": False, "stop_reason": reason, "summary_error": str(e)}
        if not isinstance(error, KeyboardInterrupt):
            self.summary["error"] = f"{type(error).__name__}: {error}"

    def finish(self, stop_reason) -> dict:
        """Ends the run (idempotent) and builds the summary."""
        if self._done:
            return self.summary
        self._done = True
        self._stop_reason = stop_reason
        self.summary = self._make_summary()
        return self.summary

    def _make_summary(self) -> dict:
        s = self.scenario
        cp = self.cooperative
        q = np.array([x[1] for x in self._samples]).reshape(len(self._samples), self._n)
        pose = metrics.load_pose_series(q, cp.geometry) if len(q) else np.zeros((0, 3))
        goal = nominal_plan(s).goal
        sim_time = float(self.context.get_time())
        wall = time.perf_counter() - self._wall0 if self._started else 0.0
        return {
            "role": "servo_board",
            "completed": self._stop_reason is None and self._watchdog is None and sim_time >= s.duration - 1e-9,
            "stop_reason": self._stop_reason,
            "mode": s.link.mode,
            "lcm_url": s.lcm_url,
            "sim_time": sim_time,
            "wall_time": float(wall),
            "realtime_rate": float(sim_time / wall) if wall > 0 else None,
            "ticks": int(self._k),
            "commands_received": int(self._commands),
            "duplicate_commands": int(self._duplicates),
            "commands_refused": {r: int(c) for r, c in self._refused.items()},
            "nonce": int(self.nonce),
            "watchdog": None if self._watchdog is None else {"time": self._watchdog.time, "reason": self._watchdog.reason},
            "link_fault": self._link_fault,
            "undecodable_commands": int(self._refused["undecodable"]),
            "faults_injected": [
                {"kind": f.kind, "arm": f.arm, "joint": f.joint, "onset": f.onset, "clear": f.clear} for f in s.faults
            ],
            "link_faults_injected": [{"kind": f.kind, "onset": f.onset, "clear": f.clear} for f in s.link.faults],
            "final_load_pose": pose[-1].tolist() if len(pose) else None,
            "final_load_error_vs_scenario_goal": metrics.final_pose_error(pose[-1], goal) if len(pose) else None,
            "max_loop_closure_error": float(max(loop_closure_errors(x, cp.geometry).max() for x in q)) if len(q) else 0.0,
        }

    def log_data(self) -> dict:
        """True joint angles and load pose at each tick (and the end)."""
        t = np.array([x[0] for x in self._samples])
        q = np.array([x[1] for x in self._samples]).reshape(len(self._samples), self._n)
        return {"time": t, "q_true": q, "load_pose_true": metrics.load_pose_series(q, self.cooperative.geometry)}

    def write_outputs(self, out_dir) -> None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(out / "log.npz", **self.log_data())
        (out / "summary.json").write_text(json.dumps(self.summary, indent=2, allow_nan=True) + "\n")
