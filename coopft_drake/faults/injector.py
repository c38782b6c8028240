"""Actuator fault injection between the commanded and the applied joint torques (paper §3)."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from coopft_drake.faults.schedule import acting_mask, changes_within


class FaultInjector(LeafSystem):
    """Free-swinging (FSJF) and locked (LJF) joint faults.

    .. pydrake_system::

        name: FaultInjector
        input_ports:
        - joint_torque_commanded
        output_ports:
        - joint_torque_applied

    FSJF: the faulty joint's actuator produces no torque from the onset (until ``clear``), so the joint
    swings freely with the chain. LJF: the joint's brake grips from the onset (the station's
    ``brakes``, coopft_drake/plant/brakes.py); the locked joint's motor torque passes through here and
    is absorbed by the brake up to its holding torque.

    The schedule is an abstract parameter of the context (:meth:`set_schedule`; default: the
    constructor's), so one built diagram serves runs with different faults. The FSJF mask is discrete
    state, updated every ``step`` (the plant step in the station) to what the next step sees: a plant
    step at t counts a fault from an onset before t (:meth:`ScheduledFault.acted_before`), as if the onset
    were an event of its own; the update changes the state only when the mask changes, so the applied
    torque is recomputed only then and when the command changes. ``step`` None: no FSJF can act (no
    update at all; :meth:`set_schedule` refuses a schedule with one).
    """

    def __init__(self, schedule, num_joints: int, step: float | None = 1.0e-3):
        super().__init__()
        self._n = int(num_joints)
        self._step = None if step is None else float(step)
        self._tau_in = self.DeclareVectorInputPort("joint_torque_commanded", self._n)
        self._schedule = self.DeclareAbstractParameter(AbstractValue.Make(self._checked(schedule)))
        self._mask = self.DeclareDiscreteState(np.ones(self._n))
        self.DeclareVectorOutputPort(
            "joint_torque_applied",
            self._n,
            self._calc_torque,
            prerequisites_of_calc={self.input_port_ticket(self._tau_in.get_index()), self.xd_ticket()},
        )
        if self._step is not None:
            self.DeclarePeriodicDiscreteUpdateEvent(self._step, 0.0, self._update_mask)

    def _checked(self, schedule) -> tuple:
        schedule = tuple(schedule)
        if self._step is None and any(f.kind == "FSJF" for f in schedule):
            raise ValueError("an FSJF in the schedule of a FaultInjector built without FSJF updates (step None)")
        return schedule

    def set_schedule(self, context, schedule) -> None:
        """Writes the run's fault schedule (ScheduledFaults; only the FSJFs act here) into ``context``."""
        context.get_mutable_abstract_parameter(int(self._schedule)).set_value(self._checked(schedule))

    def torque_mask(self, context, t: float) -> np.ndarray:
        """1 where the actuator works for a plant step at time t, 0 where an FSJF removed it."""
        schedule = context.get_abstract_parameter(int(self._schedule)).get_value()
        return 1.0 - acting_mask(schedule, ("FSJF",), t, self._n)

    def _update_mask(self, context, discrete_state):
        t = context.get_time()
        if not changes_within(context.get_abstract_parameter(int(self._schedule)).get_value(), ("FSJF",), t, self._step):
            return EventStatus.DidNothing()  # (most steps: one cheap test, the state untouched)
        discrete_state.get_mutable_vector(self._mask).SetFromVector(self.torque_mask(context, t + self._step))
        return EventStatus.Succeeded()

    def _calc_torque(self, context, output):
        output.SetFromVector(self._tau_in.Eval(context) * context.get_discrete_state(self._mask).value())
