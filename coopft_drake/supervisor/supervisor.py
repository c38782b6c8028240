"""Supervisor (paper §3, Fig 1): normal -> fault declared -> replanned -> reconfigured.

This first version handles free-swinging joints with the "current velocity" strategy: when the neural
FDI declares an FSJF, the supervisor replans the load motion as a cubic from the current (estimated) load
pose and velocity to the original goal (§3, control.trajectory.cubic_plan_from_state) and switches the
controller to the passive-joint law (§5.2). Sensor faults need no switch (§5.1: the kinematic FDI's
substitution keeps the fault-free law). Locked joints and the brake strategy are not handled yet: an LJF
is recorded and the fault-free law goes on.
"""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from coopft_drake.control.trajectory import LoadPlan, cubic_plan_from_state
from coopft_drake.kinematics.planar import CooperativeGeometry, chain_kinematics

MODE_NORMAL, MODE_PASSIVE, MODE_LOCKED = 0, 1, 2
REPLAN_MIN_DURATION = 1.5
"""[s] shortest replanned motion: the rest of the nominal plan, but at least this long."""


def encode_plan(plan: LoadPlan | None) -> np.ndarray:
    """[active, t0, duration, coeffs (18)] for the trajectory source's ``replan`` input."""
    if plan is None:
        return np.zeros(21)
    return np.concatenate([[1.0, plan.t0, plan.duration], plan.coeffs.ravel()])


def decode_plan(v: np.ndarray) -> LoadPlan | None:
    if v[0] < 0.5:
        return None
    return LoadPlan(t0=float(v[1]), duration=float(v[2]), coeffs=np.asarray(v[3:21]).reshape(3, 6))


class Supervisor(LeafSystem):
    """Switches the controller and replans when a joint fault is declared.

    .. pydrake_system::

        name: Supervisor
        input_ports:
        - joint_faults
        - joint_position
        - joint_velocity
        output_ports:
        - controller_mode
        - replan

    ``controller_mode`` = [mode (0 normal, 1 passive joint, 2 locked joint), stacked joint index, time of
    the switch]; ``replan`` = the replanned trajectory (see :func:`encode_plan`), inactive until a switch.
    Both are discrete state, changed at the tick that sees the declaration.
    """

    def __init__(self, geometry: CooperativeGeometry, goal: np.ndarray, nominal_end: float, period: float, strategy: str):
        super().__init__()
        n = 3 * geometry.num_arms
        self._g, self._goal, self._end, self._strategy = geometry, np.asarray(goal, dtype=float), float(nominal_end), strategy
        self._faults = self.DeclareVectorInputPort("joint_faults", 2 * n)
        self._q = self.DeclareVectorInputPort("joint_position", n)
        self._v = self.DeclareVectorInputPort("joint_velocity", n)
        self._mode = self.DeclareDiscreteState(BasicVector([MODE_NORMAL, -1.0, np.nan]))
        self._plan = self.DeclareDiscreteState(21)
        self.DeclareStateOutputPort("controller_mode", self._mode)
        self.DeclareStateOutputPort("replan", self._plan)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._tick)
        self._n = n

    def _tick(self, context, state):
        if context.get_discrete_state(self._mode).value()[0] != MODE_NORMAL or self._strategy == "none":
            return
        faults = self._faults.Eval(context)
        declared = np.flatnonzero(np.isfinite(faults))
        if len(declared) == 0:
            return
        k = int(declared[0])
        t = context.get_time()
        if k >= self._n:  # LJF: not reconfigured in this version
            state.get_mutable_vector(self._mode).SetFromVector([MODE_NORMAL, k - self._n, t])
            return
        ck = chain_kinematics(self._q.Eval(context), self._g)
        x_o, v_o = ck.load_pose(), ck.load_twist(self._v.Eval(context))
        plan = cubic_plan_from_state(x_o, v_o, self._goal, max(self._end - t, REPLAN_MIN_DURATION), t)
        state.get_mutable_vector(self._mode).SetFromVector([MODE_PASSIVE, k, t])
        state.get_mutable_vector(self._plan).SetFromVector(encode_plan(plan))
