"""The kinematic FDI as a Drake system: :func:`~coopft_drake.fdi.kinematic.kinematic_fdi_step` (paper
§4.1, eq 6-9, and the §5.1 substitution) at every control tick, its declarations latched in state."""

from dataclasses import replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from coopft_drake.fdi.kinematic import SENSOR_ALARM_SIZE, FdiStep, KinematicFdiConfig, SensorAlarm, kinematic_fdi_step
from coopft_drake.fdi.standstill import held_joints
from coopft_drake.kinematics.planar import CooperativeGeometry
from coopft_drake.sensors.link_status import LINK_STATUS_SIZE, readings_fresh


class KinematicFDI(LeafSystem):
    """Kinematic FDI of JPF and JVF (paper §4.1) with §5.1 reading substitution.

    .. pydrake_system::

        name: KinematicFDI
        input_ports:
        - joint_position_measured
        - joint_velocity_estimated
        - actuator_faults (optional)
        - joint_brake_commanded (optional)
        - link_status (only with ``link_input=True``)
        output_ports:
        - joint_position_corrected
        - joint_velocity_corrected
        - sensor_faults
        - sensor_faults_now
        - sensor_alarm

    Each tick (``period``) the tests run on the current readings; the corrected outputs already replace the
    joints declared in that very tick, so the controller reading them in the same tick uses the estimates at
    once. ``sensor_faults`` (2n) holds, per joint, the time its JPF (first n) or JVF (last n) was declared,
    NaN while none; ``sensor_faults_now`` is the same with this tick's new declarations in (from the tick's
    inputs, as the corrected outputs: what the neural FDI reads, so that it holds in the tick a reading it
    uses is declared faulty, §4's order). The declarations are latched in discrete state, and so are the
    corrected angles of the last two ticks: once a JPF is declared, the next tick's fit of two or more
    declared joints starts at the last ones (beyond the paper, :mod:`~coopft_drake.fdi.kinematic_fit`), and
    their second difference widens the velocity test while the chain accelerates
    (``KinematicFdiConfig.velocity_lag``); a carried tick stores its own readings' corrected angles there
    (``FdiStep.tested_theta``). With ``cfg.alarm_jump`` > 0 the last tick's corrected outputs are state
    too: in the first ticks of a position alarm whose disagreement is at least ``alarm_jump`` thresholds
    (a reading jumped, which one is not known yet) the corrected outputs carry them on
    (:func:`~coopft_drake.fdi.substitution.carried_readings`).

    ``actuator_faults`` (the neural FDI's FSJF/LJF declarations in force, its ``joint_faults`` layout): the
    closure tests declare no JVF on the arm of a declared FSJF (``kinematic_fdi_step``'s
    ``actuator_faulty``). The optional ``joint_brake_commanded`` (the supervisor's own command) gives the
    held joints of the standstill test (:mod:`~coopft_drake.fdi.standstill`), which tests every held joint,
    on such an arm too (a braked joint does not swing): per joint, the ticks in a row its brake has been
    commanded and the test's count are discrete state. With ``cfg.increment_threshold`` > 0 the velocity
    increment test (:mod:`~coopft_drake.fdi.increment`) compares each velocity reading with its joint's last
    angle increment: the last tick's readings and the test's counts are discrete state. The ``link_status``
    (``link_input=True``: hardware runs, the station's :mod:`~coopft_drake.sensors.link_status`) tells a new
    status from the last one held: the test then compares new statuses of consecutive ticks only.
    """

    def __init__(self, geometry: CooperativeGeometry, cfg: KinematicFdiConfig, period: float, link_input: bool = False):
        super().__init__()
        self._g, self._cfg = geometry, replace(cfg, period=float(period))
        n = 3 * geometry.num_arms
        self._n = n
        self._q = self.DeclareVectorInputPort("joint_position_measured", n)
        self._v = self.DeclareVectorInputPort("joint_velocity_estimated", n)
        self._act = self.DeclareVectorInputPort("actuator_faults", 2 * n)
        self._brake = self.DeclareVectorInputPort("joint_brake_commanded", n)
        self._link = self.DeclareVectorInputPort("link_status", LINK_STATUS_SIZE) if link_input else None
        self._decl = self.DeclareDiscreteState(BasicVector(np.full(2 * n, np.nan)))
        self._evidence = self.DeclareDiscreteState(2 * n + 2)  # [JPF evidence, JVF evidence, counts]
        self._still = self.DeclareDiscreteState(2 * n)  # [ticks braked in a row, standstill test counts]
        # corrected angles one and two ticks before: where a fit of declared JPFs starts, and the
        # acceleration that widens the velocity test
        self._recent = self.DeclareDiscreteState(BasicVector(np.full(2 * n, np.nan)))
        # the corrected outputs (angles, velocities) one tick before: what a wrong reading's first ticks
        # carry on (cfg.alarm_jump > 0)
        self._last_out = self.DeclareDiscreteState(BasicVector(np.full(2 * n, np.nan)))
        # the velocity increment test (cfg.increment_threshold > 0): the last tick's angle readings and the
        # test's counts
        self._increment = self.DeclareDiscreteState(BasicVector(np.concatenate([np.full(n, np.nan), np.zeros(n)])))
        self._step = self.DeclareCacheEntry(
            "kinematic FDI step",
            ValueProducer(allocate=AbstractValue.Make(_empty_step(n)).Clone, calc=self._calc_step),
            prerequisites_of_calc={self.all_input_ports_ticket(), self.xd_ticket()},
        )
        deps = {self._step.ticket()}
        self.DeclareVectorOutputPort("joint_position_corrected", n, self._out_q, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("joint_velocity_corrected", n, self._out_v, prerequisites_of_calc=deps)
        self.DeclareStateOutputPort("sensor_faults", self._decl)
        self.DeclareVectorOutputPort(
            "sensor_faults_now", 2 * n, self._out_declared, prerequisites_of_calc=deps | {self.xd_ticket()}
        )
        self.DeclareVectorOutputPort(
            "sensor_alarm", SENSOR_ALARM_SIZE, self._out_alarm, prerequisites_of_calc={self.xd_ticket()}
        )
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._latch)

    def _calc_step(self, context, value):
        decl = context.get_discrete_state(self._decl).value()
        ev = context.get_discrete_state(self._evidence).value()
        recent = context.get_discrete_state(self._recent).value().reshape(2, self._n)
        act = None
        if self._act.HasValue(context):
            a = self._act.Eval(context)
            act = np.isfinite(a[: self._n])  # FSJF only: a locked joint is still, its arm's velocities are not disturbed
        value.set_value(
            kinematic_fdi_step(
                self._q.Eval(context),
                self._v.Eval(context),
                np.isfinite(decl[: self._n]),
                np.isfinite(decl[self._n :]),
                self._g,
                self._cfg,
                ev[: 2 * self._n],
                (int(ev[-2]), int(ev[-1])),
                act,
                recent[0] if np.isfinite(decl[: self._n]).any() else None,  # the fit starts there once a JPF is in
                *self._standstill(context),
                recent,
                *self._increment_inputs(context),
                self._previous_corrected(context),
            )
        )

    def _previous_corrected(self, context):
        """The corrected outputs (angles, velocities) of the last tick for kinematic_fdi_step; None with
        cfg.alarm_jump 0."""
        if self._cfg.alarm_jump <= 0.0:
            return None
        last = context.get_discrete_state(self._last_out).value()
        return last[: self._n], last[self._n :]

    def _increment_inputs(self, context) -> tuple:
        """(previous readings, increment test counts) for kinematic_fdi_step; (None, None) with the test off."""
        if self._cfg.increment_threshold <= 0.0:
            return None, None
        x = context.get_discrete_state(self._increment).value()
        previous = x[: self._n] if self._fresh(context) else np.full(self._n, np.nan)
        return previous, x[self._n :]

    def _fresh(self, context) -> bool:
        """This tick's readings are new (always without a link_status input)."""
        return self._link is None or readings_fresh(self._link.Eval(context))

    def _brake_ticks(self, context) -> np.ndarray:
        """Per joint, ticks in a row the brake is commanded, this tick included (the brake input connected)."""
        prior = context.get_discrete_state(self._still).value()[: self._n]
        return np.where(self._brake.Eval(context) > 0.5, prior + 1.0, 0.0)

    def _standstill(self, context) -> tuple:
        """(held joints, standstill counts) for kinematic_fdi_step; (None, None) without a brake input."""
        if not self._brake.HasValue(context):
            return None, None
        return held_joints(self._brake_ticks(context)), context.get_discrete_state(self._still).value()[self._n :]

    def _out_q(self, context, output):
        output.SetFromVector(self._step.Eval(context).theta)

    def _out_v(self, context, output):
        output.SetFromVector(self._step.Eval(context).theta_dot)

    def _out_declared(self, context, output):
        output.SetFromVector(self._declared_now(context, self._step.Eval(context)))

    def _declared_now(self, context, step: FdiStep) -> np.ndarray:
        """The declaration record with ``step``'s new declarations at this tick's time."""
        decl = context.get_discrete_state(self._decl).value().copy()
        decl[step.new_jpf] = context.get_time()
        decl[self._n + np.asarray(step.new_jvf, dtype=int)] = context.get_time()
        return decl

    def _out_alarm(self, context, output):
        counts = context.get_discrete_state(self._evidence).value()[-2:]
        alarm = SensorAlarm(np.zeros(SENSOR_ALARM_SIZE))
        alarm.position_samples, alarm.velocity_samples = counts
        output.SetFromVector(np.asarray(alarm))

    def _latch(self, context, discrete_state):
        step = self._step.Eval(context)
        if step.counts.any() or context.get_discrete_state(self._evidence).value().any():
            # (an update that sets nothing keeps the state: the common fault-free tick stays all zeros)
            discrete_state.get_mutable_vector(self._evidence).SetFromVector(np.concatenate([step.evidence, step.counts]))
        if self._brake.HasValue(context):
            counts = np.zeros(self._n) if step.still_counts is None else step.still_counts  # None: not run
            still = np.concatenate([self._brake_ticks(context), counts])
            if still.any() or context.get_discrete_state(self._still).value().any():
                discrete_state.get_mutable_vector(self._still).SetFromVector(still)
        if self._cfg.increment_threshold > 0.0:
            counts = np.zeros(self._n) if step.increment_counts is None else step.increment_counts
            reading = self._q.Eval(context) if self._fresh(context) else np.full(self._n, np.nan)  # (a held one: none)
            discrete_state.get_mutable_vector(self._increment).SetFromVector(np.concatenate([reading, counts]))
        recent = context.get_discrete_state(self._recent).value()
        tested = step.theta if step.tested_theta is None else step.tested_theta
        discrete_state.get_mutable_vector(self._recent).SetFromVector(np.concatenate([tested, recent[: self._n]]))
        if self._cfg.alarm_jump > 0.0:
            discrete_state.get_mutable_vector(self._last_out).SetFromVector(np.concatenate([step.theta, step.theta_dot]))
        if step.new_jpf or step.new_jvf:
            discrete_state.get_mutable_vector(self._decl).SetFromVector(self._declared_now(context, step))


def _empty_step(n: int) -> FdiStep:
    return FdiStep(np.zeros(n), np.zeros(n), [], [], 0.0, 0.0, np.zeros(2 * n), np.zeros(2))
