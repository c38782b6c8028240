"""Actuator fault injection between the commanded and the applied joint torques (paper §3)."""

import numpy as np
from pydrake.systems.framework import LeafSystem

from coopft_drake.faults.schedule import active_mask, event_times

ONE_SHOT_PERIOD = 1.0e9
"""Period [s] of the onset/clear events: each fires once at its offset within any realistic run."""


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

    The FSJF mask is discrete state, changed only by events at the onset and clear times, so the
    applied torque is recomputed only when the command or the mask changes (not every plant step).
    """

    def __init__(self, schedule, num_joints: int):
        super().__init__()
        self._schedule = tuple(schedule)
        self._n = int(num_joints)
        self._tau_in = self.DeclareVectorInputPort("joint_torque_commanded", self._n)
        self._mask = self.DeclareDiscreteState(np.ones(self._n))
        self.DeclareVectorOutputPort(
            "joint_torque_applied",
            self._n,
            self._calc_torque,
            prerequisites_of_calc={self.input_port_ticket(self._tau_in.get_index()), self.xd_ticket()},
        )
        for t in event_times([f for f in self._schedule if f.kind == "FSJF"]):
            self.DeclarePeriodicDiscreteUpdateEvent(ONE_SHOT_PERIOD, t, self._update_mask)

    def torque_mask(self, t: float) -> np.ndarray:
        """1 where the actuator works at time t, 0 where an FSJF removed it."""
        return np.where(active_mask(self._schedule, ("FSJF",), t, self._n), 0.0, 1.0)

    def _update_mask(self, context, discrete_state):
        discrete_state.get_mutable_vector().SetFromVector(self.torque_mask(context.get_time()))

    def _calc_torque(self, context, output):
        output.SetFromVector(self._tau_in.Eval(context) * context.get_discrete_state(self._mask).value())
