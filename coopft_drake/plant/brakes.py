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
from pydrake.systems.framework import LeafSystem

BRAKE_KD = 1.0e6
"""[N m s/rad] damping gain of the brake (and friction) actuators: SAP treats gains this high as
near-rigid, so a held joint creeps by about 1e-5 rad per second under a few N m."""
ONE_SHOT_PERIOD = 1.0e9
"""Period [s] of the lock onset/clear events: each fires once at its offset within any realistic run."""
RELEASED_VELOCITY = 1.0e3
"""[rad/s] desired velocity of a released brake's actuator: far beyond any joint speed (the run counts
30 rad/s as divergence), so the actuator stays saturated at its limit."""


class JointBrakes(LeafSystem):
    """Which brakes grip, as discrete state changed only by events (not evaluated at every plant step).

    .. pydrake_system::

        name: JointBrakes
        input_ports:
        - joint_brake_commanded (optional)
        output_ports:
        - brake_engaged

    ``brake_engaged`` (n,) is 1.0 where the brake grips. The command is latched ``delay`` after each
    control tick (the supervisor changes it only at ticks); with ``delay`` 0 it passes straight through.
    LJF grips are one-shot events at the onsets and clears. An unconnected command input means no
    brake is commanded.
    """

    def __init__(self, locks, num_joints: int, period: float, delay: float):
        """``locks``: the LJFs of the fault schedule (coopft_drake.faults.schedule.ScheduledFault: ``index``,
        ``onset``, ``clear`` and ``active(t)``)."""
        super().__init__()
        self._n = int(num_joints)
        self._ljf = tuple(locks)
        self._delay = float(delay)
        self._cmd = self.DeclareVectorInputPort("joint_brake_commanded", self._n)
        self._latched = self.DeclareDiscreteState(np.zeros(self._n))
        self._locked = self.DeclareDiscreteState(self.ljf_mask(0.0))
        prereq = {self.xd_ticket()}
        if self._delay <= 0.0:
            prereq.add(self.input_port_ticket(self._cmd.get_index()))
        else:
            self.DeclarePeriodicDiscreteUpdateEvent(float(period), self._delay, self._latch)
        self.DeclareVectorOutputPort("brake_engaged", self._n, self._calc, prerequisites_of_calc=prereq)
        for t in sorted({f.onset for f in self._ljf} | {f.clear for f in self._ljf if f.clear is not None}):
            if t > 0.0:
                self.DeclarePeriodicDiscreteUpdateEvent(ONE_SHOT_PERIOD, t, self._update_ljf)

    def ljf_mask(self, t: float) -> np.ndarray:
        """1.0 where an LJF grips at time t."""
        mask = np.zeros(self._n)
        for f in self._ljf:
            if f.active(t):
                mask[f.index] = 1.0
        return mask

    def _command(self, context) -> np.ndarray:
        return self._cmd.Eval(context) if self._cmd.HasValue(context) else np.zeros(self._n)

    def _latch(self, context, discrete_state):
        discrete_state.get_mutable_vector(self._latched).SetFromVector(self._command(context))

    def _update_ljf(self, context, discrete_state):
        discrete_state.get_mutable_vector(self._locked).SetFromVector(self.ljf_mask(context.get_time()))

    def _calc(self, context, output):
        cmd = self._command(context) if self._delay <= 0.0 else context.get_discrete_state(self._latched).value()
        locked = context.get_discrete_state(self._locked).value()
        output.SetFromVector(np.maximum(np.asarray(cmd) > 0.5, locked > 0.5).astype(float))
