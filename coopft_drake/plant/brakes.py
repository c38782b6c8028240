"""The joints' pneumatic brakes as a device inside the diagram (paper §5-6).

How a brake acts on the plant: every joint has two PD-controlled actuators (``joint{k}_brake_a`` and
``_b``, gains Kp = 0, Kd = ``BRAKE_KD``), each with half the brake's holding torque as its effort limit.
Drake's SAP solver treats such an actuator implicitly, as a constraint whose impulse is clamped to the
effort limit. Engaged (desired velocity 0 for both), the pair holds its joint still against any torque
below the holding torque (creep ~ torque / Kd) and slips with the holding torque above it: Coulomb-like
and stable at the plant step, where an explicit stiff brake would chatter. Released, the two get desired
velocities of +-RELEASED_VELOCITY, far beyond any joint speed, so they sit at their opposite limits and
cancel exactly inside the same solve (a single actuator cancelled by an explicit applied force instead
left a torque error proportional to the holding torque, from the solver's relative tolerance).
``Joint.Lock`` (a context parameter no system can set from an event) and SAP constraints that cannot be
switched from inside a diagram were the alternatives; neither lets a plain Simulator around the station
see the brakes.

:class:`JointBrakes` decides which brakes grip: the supervisor's ``joint_brake_commanded`` (1.0 = on,
per joint) after ``delay`` (the pneumatic engagement time, both ways), and the LJF of the fault
schedule from its onset (the fault is the grip itself) to its clear.
"""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from coopft_drake.faults.schedule import changes_within

BRAKE_KD = 1.0e6
"""[N m s/rad] damping gain of the brake (and friction) actuators: SAP treats gains this high as
near-rigid, so a held joint creeps by about 1e-5 rad per second under a few N m."""
RELEASED_VELOCITY = 1.0e3
"""[rad/s] desired velocity of a released brake's actuator: far beyond any joint speed (the run counts
30 rad/s as divergence), so the actuator stays saturated at its limit."""


class JointBrakes(LeafSystem):
    """Which brakes grip, as discrete state changed only when it changes (not evaluated at every plant
    step).

    .. pydrake_system::

        name: JointBrakes
        input_ports:
        - joint_brake_commanded (optional)
        output_ports:
        - brake_engaged

    ``brake_engaged`` (n,) is 1.0 where the brake grips. The command is latched ``delay`` after each
    control tick (the supervisor changes it only at ticks); with ``delay`` 0 it passes straight through.
    The LJFs are an abstract parameter of the context (:meth:`set_locks`; default: the constructor's),
    so one built diagram serves runs with different faults. Their grip is discrete state: an LJF with
    its onset at 0 grips from the start; an update every ``step`` (the plant step in the station) sets
    what the next plant step sees, an LJF from the first step after its onset up to its clear
    (:meth:`ScheduledFault.acted_before`), changing the state only when the grip changes. ``step`` None:
    only LJFs present from the start (no update; :meth:`set_locks` refuses others). An unconnected
    command input means no brake is commanded.
    """

    def __init__(self, locks, num_joints: int, period: float, delay: float, step: float | None = 1.0e-3):
        """``locks``: the LJFs of the fault schedule (coopft_drake.faults.schedule.ScheduledFault: ``index``,
        ``onset``, ``clear`` and ``acted_before(t)``)."""
        super().__init__()
        self._n = int(num_joints)
        self._delay = float(delay)
        self._step = None if step is None else float(step)
        self._cmd = self.DeclareVectorInputPort("joint_brake_commanded", self._n)
        locks = self._checked(locks)
        self._locks = self.DeclareAbstractParameter(AbstractValue.Make(locks))
        self._latched = self.DeclareDiscreteState(np.zeros(self._n))
        self._locked = self.DeclareDiscreteState(self._grips(locks, 0.0))
        prereq = {self.xd_ticket()}
        if self._delay <= 0.0:
            prereq.add(self.input_port_ticket(self._cmd.get_index()))
        else:
            self.DeclarePeriodicDiscreteUpdateEvent(float(period), self._delay, self._latch)
        self.DeclareVectorOutputPort("brake_engaged", self._n, self._calc, prerequisites_of_calc=prereq)
        if self._step is not None:
            self.DeclarePeriodicDiscreteUpdateEvent(self._step, 0.0, self._update_ljf)

    def _checked(self, schedule) -> tuple:
        locks = tuple(f for f in schedule if f.kind == "LJF")
        if self._step is None and any(f.onset > 0.0 or f.clear is not None for f in locks):
            raise ValueError("an LJF with an onset or a clear in a JointBrakes built without LJF updates (step None)")
        return locks

    def set_locks(self, context, schedule) -> None:
        """Writes the run's LJFs (those of ``schedule``) into ``context``, a default context: the
        parameter and the initial grip."""
        locks = self._checked(schedule)
        context.get_mutable_abstract_parameter(int(self._locks)).set_value(locks)
        context.get_mutable_discrete_state(int(self._locked)).SetFromVector(self._grips(locks, 0.0))

    def _grips(self, locks, t: float) -> np.ndarray:
        """1.0 where an LJF of ``locks`` grips for a plant step at time t."""
        mask = np.zeros(self._n)
        for f in locks:
            if f.acted_before(t, from_start=True):
                mask[f.index] = 1.0
        return mask

    def _command(self, context) -> np.ndarray:
        return self._cmd.Eval(context) if self._cmd.HasValue(context) else np.zeros(self._n)

    def _latch(self, context, discrete_state):
        discrete_state.get_mutable_vector(self._latched).SetFromVector(self._command(context))

    def _update_ljf(self, context, discrete_state):
        locks = context.get_abstract_parameter(int(self._locks)).get_value()
        t = context.get_time()
        if not changes_within(locks, ("LJF",), t, self._step):
            return EventStatus.DidNothing()  # (most steps: one cheap test, the state untouched)
        discrete_state.get_mutable_vector(self._locked).SetFromVector(self._grips(locks, t + self._step))
        return EventStatus.Succeeded()

    def _calc(self, context, output):
        cmd = self._command(context) if self._delay <= 0.0 else context.get_discrete_state(self._latched).value()
        locked = context.get_discrete_state(self._locked).value()
        output.SetFromVector(np.maximum(np.asarray(cmd) > 0.5, locked > 0.5).astype(float))
