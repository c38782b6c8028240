"""The supervisor as a Drake system (paper §3, Fig 1): the decisions of
:func:`coopft_drake.supervisor.logic.step`, with their state kept in the context.
"""

import dataclasses

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from coopft_drake.control.modes import BRAKED_PHASES, Phase, controller_mode, encode_mode
from coopft_drake.control.trajectory import decode_plan, encode_plan
from coopft_drake.fdi.kinematic import SENSOR_ALARM_SIZE, SensorAlarm
from coopft_drake.fdi.neural_decision import FAULT_ALARM_SIZE, FaultAlarm
from coopft_drake.fdi.standstill import STANDSTILL_CONSECUTIVE, STANDSTILL_SETTLE_TICKS
from coopft_drake.kinematics.planar import CooperativeGeometry
from coopft_drake.sensors.link_status import LINK_STATUS_SIZE, LinkStatus
from coopft_drake.supervisor.logic import (
    BRAKE_HOLD,  # noqa: F401 (tests/test_control.py reads it here)
    SupervisorInputs,
    SupervisorParams,
    SupervisorState,
    brake_command,
    fast_joint,
    hedge_wanted,
    initial_state,
    step,
)
from coopft_drake.supervisor.records import PROGRESS_SIZE, Progress


class Supervisor(LeafSystem):
    """Switches the controller and replans when joint faults are declared (paper §3, Fig 1; the decisions
    are :func:`~coopft_drake.supervisor.logic.step`).

    .. pydrake_system::

        name: Supervisor
        input_ports:
        - joint_faults
        - joint_position
        - joint_velocity
        - wrist_wrench (optional: read by active isolation tests only)
        - fault_alarm (optional: read by the hedge only)
        - sensor_alarm (optional: read by the sensor check only)
        - link_status (only with ``link_input=True``)
        output_ports:
        - controller_mode
        - replan
        - joint_brake_commanded
        - transitions
        - joint_faults_found
        - joint_faults_cancelled

    ``controller_mode`` = the ControllerMode record (coopft_drake.control.modes: phase, JointStatus of
    each joint, test torque of each joint); ``replan`` = the replanned trajectory (a PlanRecord,
    coopft_drake.control.trajectory), inactive until a replan; ``joint_brake_commanded`` = 1.0 per joint
    the supervisor wants braked (:func:`~coopft_drake.supervisor.logic.brake_command`), wired to the
    station's ``joint_brake_commanded``: in simulation the brakes are inside the diagram
    (coopft_drake.plant.brakes.JointBrakes) and grip after their pneumatic delay, on hardware the
    command encoder sends it to the servo board; ``transitions`` = every transition so far (TransitionRow records, see
    :func:`~coopft_drake.supervisor.records.decode_transitions`); ``joint_faults_found`` = per joint the
    time a hedge's active test found it faulty (2n: FSJF then LJF, NaN: none; the detector's
    ``joint_faults`` layout), wired back to the detector, which counts them as declared;
    ``joint_faults_cancelled`` = per FSJF/LJF column the time a test found every joint healthy after the
    detector's declaration there (NaN: never), wired back to the detector, which withdraws it.

    With ``hedge=True`` a ``fault_alarm`` (a FaultAlarm record: the detector's first anomalous vote and
    its joint) that :func:`~coopft_drake.supervisor.triggers.hedge_wanted` accepts brakes every joint at
    once: ``joint_brake_commanded`` depends on that input directly, so the brakes are commanded in the
    tick the alarm is raised, and the next update starts the active test.

    With ``sensor_check`` k > 0, a ``sensor_alarm`` (the kinematic FDI's SensorAlarm record) whose
    velocity alarm has been open for k samples without a joint isolated brakes every joint under the
    fault-free law (:func:`~coopft_drake.supervisor.triggers.check_wanted`) for the standstill test's ticks,
    STANDSTILL_SETTLE_TICKS + STANDSTILL_CONSECUTIVE + 1 periods: the kinematic FDI, reading the same
    brake command, declares the held joint whose velocity reading is not zero.

    All state is discrete state of the context, changed only by the periodic update every ``period``:
    each tick unpacks it and the inputs, calls ``step`` and writes the new state back.
    Strategy ``brake``: all brakes on at an FSJF declaration, released BRAKE_HOLD later with a replan
    from rest; ``current_velocity``: replan at once from the current load velocity; ``auto``:
    :func:`~coopft_drake.supervisor.checks.choose_strategy`; ``none``: never switch.

    With ``link_input=True`` (hardware runs, coopft_drake/hardware) a link fault on ``link_status``
    (``LinkStatus.code`` > 0, see :mod:`coopft_drake.sensors.link_status`) is a safe stop (every brake
    on for good, StopReason.LINK_FAULT) at the tick it is reported, whatever the phase; the hardware run
    loop (coopft_drake/hardware/run.py) then logs why and ends the run.

    With ``velocity_limit`` (n,) (the joints' limits; the station's SDF values in a built diagram) a
    measured ``joint_velocity`` above a joint's limit, while the measured joint angles close the chain
    (:func:`~coopft_drake.supervisor.triggers.over_speed`), is a safe stop too (StopReason.SPEED_LIMIT), at
    any tick and in any phase (braking and testing included) whatever was declared, except with strategy
    ``none``: a chain running away through faults no detector declared is braked before it tears. A
    velocity reading that passes the limit because its sensor fails (a JVF of several rad/s, before the
    kinematic FDI isolates it) stops the run too: an implausible reading is a reason to stop as well.
    """

    def __init__(
        self,
        geometry: CooperativeGeometry,
        goal: np.ndarray,
        nominal_end: float,
        period: float,
        strategy: str,
        joint_lower=None,
        joint_upper=None,
        link_input: bool = False,
        active_isolation: bool = False,
        hedge: bool = False,
        hedge_votes: int = 1,
        velocity_limit=None,
        sensor_check: int = 0,
    ):
        super().__init__()
        n = 3 * geometry.num_arms
        self._n = n
        self._params = SupervisorParams(
            geometry,
            float(nominal_end),
            strategy,
            joint_lower,
            joint_upper,
            bool(active_isolation),
            bool(hedge),
            int(hedge_votes),
            None if velocity_limit is None else np.asarray(velocity_limit, dtype=float).reshape(n),
            int(sensor_check),
            (STANDSTILL_SETTLE_TICKS + STANDSTILL_CONSECUTIVE + 1) * float(period),
        )
        self._faults = self.DeclareVectorInputPort("joint_faults", 2 * n)
        self._q = self.DeclareVectorInputPort("joint_position", n)
        self._v = self.DeclareVectorInputPort("joint_velocity", n)
        self._h = self.DeclareVectorInputPort("wrist_wrench", n)
        self._alarm = self.DeclareVectorInputPort("fault_alarm", FAULT_ALARM_SIZE)
        self._sensor_alarm = self.DeclareVectorInputPort("sensor_alarm", SENSOR_ALARM_SIZE)
        self._link = self.DeclareVectorInputPort("link_status", LINK_STATUS_SIZE) if link_input else None
        # one discrete state group per record of the state (see _vectors), initially the fault-free state
        self._groups = tuple(self.DeclareDiscreteState(BasicVector(v)) for v in _vectors(initial_state(n, goal)))
        (self._mode, self._test, self._test_q, self._handled, self._plan, self._progress) = self._groups[:6]
        self._events, self._found, self._cancelled = self._groups[6:]
        self.DeclareStateOutputPort("controller_mode", self._mode)
        self.DeclareStateOutputPort("replan", self._plan)
        brake_tickets = {self.xd_ticket()} | ({self._alarm.ticket(), self.time_ticket()} if hedge else set())
        self.DeclareVectorOutputPort("joint_brake_commanded", n, self._calc_brake, prerequisites_of_calc=brake_tickets)
        self.DeclareStateOutputPort("transitions", self._events)
        self.DeclareStateOutputPort("joint_faults_found", self._found)
        self.DeclareStateOutputPort("joint_faults_cancelled", self._cancelled)
        # the nominal plan's end time: a per-run value (set_run), so a context parameter
        self._end = self.DeclareNumericParameter(BasicVector([float(nominal_end)]))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._tick)

    @property
    def params(self) -> SupervisorParams:
        """The construction parameters (``nominal_end``: the default; a run's is in its context)."""
        return self._params

    def run_params(self, context) -> SupervisorParams:
        """The parameters of the run in ``context`` (its nominal plan's end time)."""
        end = float(context.get_numeric_parameter(self._end).GetAtIndex(0))
        return self._params if end == self._params.nominal_end else dataclasses.replace(self._params, nominal_end=end)

    def set_run(self, context, goal, nominal_end: float) -> None:
        """Sets a run in ``context``: the initial state (fault-free law, the load sent to ``goal``) and the
        nominal plan's end time ``nominal_end`` [s]. A fresh context has the constructor's."""
        context.get_mutable_numeric_parameter(self._end).SetAtIndex(0, float(nominal_end))
        self.write_state(initial_state(self._n, goal), context.get_mutable_discrete_state())

    def state(self, context) -> SupervisorState:
        """The supervisor's state in ``context`` (copies)."""
        mode = controller_mode(context.get_discrete_state(self._mode).value().copy())
        progress = Progress(context.get_discrete_state(self._progress).value().copy())
        return SupervisorState(
            phase=Phase(int(mode.phase)),
            status=mode.status.copy(),
            test_torque=mode.test_torque.copy(),
            test=context.get_discrete_state(self._test).value().copy(),
            test_q=context.get_discrete_state(self._test_q).value().copy(),
            handled=context.get_discrete_state(self._handled).value().copy(),
            plan=decode_plan(context.get_discrete_state(self._plan).value().copy()),
            release_time=float(progress.release_time),
            goal=np.array(progress[2:5]),
            transitions=context.get_discrete_state(self._events).value().copy(),
            transition_count=int(progress.transition_count),
            found=context.get_discrete_state(self._found).value().copy(),
            cancelled=context.get_discrete_state(self._cancelled).value().copy(),
            hedge_after=float(progress.hedge_after),
            check_armed=bool(progress.check_armed > 0.5),
        )

    def write_state(self, s: SupervisorState, discrete_state) -> None:
        """Store ``s`` in ``discrete_state`` (the context's, or an update's output)."""
        for index, value in zip(self._groups, _vectors(s), strict=True):
            discrete_state.get_mutable_vector(index).SetFromVector(value)

    def _inputs(self, context) -> SupervisorInputs:
        link_fault = False
        if self._link is not None and self._link.HasValue(context):
            link_fault = bool(LinkStatus(self._link.Eval(context)).code > 0.5)
        return SupervisorInputs(
            time=context.get_time(),
            joint_faults=self._faults.Eval(context),
            q=self._q.Eval(context),
            v=self._v.Eval(context),
            wrist_wrench=self._h.Eval(context) if self._h.HasValue(context) else None,
            link_fault=link_fault,
            alarm_joint=self._alarm_joint(context),
            velocity_alarm_samples=self._velocity_alarm(context),
        )

    def _velocity_alarm(self, context) -> int:
        """The samples of the kinematic FDI's open velocity alarm (0 without checks or the input)."""
        if not self._params.sensor_check or not self._sensor_alarm.HasValue(context):
            return 0
        return int(round(float(SensorAlarm(self._sensor_alarm.Eval(context)).velocity_samples)))

    def _alarm_joint(self, context) -> int | None:
        """The joint the ``fault_alarm`` input votes for; None without an alarm of ``hedge_votes`` samples
        (or without the hedge)."""
        if not self._params.hedge or not self._alarm.HasValue(context):
            return None
        alarm = FaultAlarm(self._alarm.Eval(context))
        return int(alarm.joint) if alarm.active > 0.5 and alarm.votes >= self._params.hedge_votes - 0.5 else None

    def _calc_brake(self, context, output):
        phase = Phase(int(context.get_discrete_state(self._mode).value()[0]))
        if phase == Phase.TESTING:  # the test's step decides which brakes grip
            output.SetFromVector(brake_command(self.state(context)))
        elif (alarm := self._alarm_joint(context)) is not None and hedge_wanted(
            self.state(context), alarm, context.get_time(), self._params
        ):  # the hedge: every brake from the alarm's own tick (the test starts at the next update)
            output.SetFromVector(np.ones(output.size()))
        else:
            output.SetFromVector(np.full(output.size(), 1.0 if phase in BRAKED_PHASES else 0.0))

    def _quiet(self, context) -> bool:
        """A tick of the NORMAL phase with nothing declared, no link fault and no joint over its speed
        limit: :func:`step` changes nothing then (its common tick), so it is told without building the
        state."""
        if context.get_discrete_state(self._mode).value()[0] != Phase.NORMAL:
            return False
        if self._link is not None and self._link.HasValue(context) and LinkStatus(self._link.Eval(context)).code > 0.5:
            return False
        if self._params.strategy != "none" and fast_joint(self._v.Eval(context), self._params):
            return False  # (step decides whether the chain is running away: over_speed)
        if self._params.sensor_check:
            samples = self._velocity_alarm(context)
            armed = Progress(context.get_discrete_state(self._progress).value()).check_armed > 0.5
            if samples >= self._params.sensor_check or (samples == 0 and not armed):
                return False  # a check may start, or the closed alarm re-arms it
        return not np.isfinite(self._faults.Eval(context)).any() and self._alarm_joint(context) is None

    def _tick(self, context, discrete_state):
        if self._quiet(context):
            return
        state = self.state(context)
        new, _ = step(state, self._inputs(context), self.run_params(context))
        if new is not state:
            self.write_state(new, discrete_state)


def _vectors(s: SupervisorState) -> tuple:
    """The state's discrete state groups: ControllerMode, ActiveTest, the test's baseline joint angles,
    handled flags, PlanRecord, Progress, transitions, faults found by a hedge's tests, declarations
    cancelled by a test."""
    progress = Progress(np.zeros(PROGRESS_SIZE))
    progress.release_time, progress.transition_count = s.release_time, s.transition_count
    progress.hedge_after = s.hedge_after
    progress.check_armed = 1.0 if s.check_armed else 0.0
    progress[2:5] = s.goal
    return (
        encode_mode(s.phase, s.status, s.test_torque),
        np.array(s.test, dtype=float),
        np.array(s.test_q, dtype=float),
        np.array(s.handled, dtype=float),
        encode_plan(s.plan),
        np.asarray(progress),
        np.array(s.transitions, dtype=float),
        np.array(s.found, dtype=float),
        np.array(s.cancelled, dtype=float),
    )
