"""Joint-space hold: a PD law on measured joint angles, for bring-up and plant tests."""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


def joint_pd_torque(q_ref, q_meas, v_meas, kp, kd, bias) -> np.ndarray:
    """tau = Kp (q_ref - q) - Kd q̇ + bias (all stacked, elementwise gains)."""
    return kp * (q_ref - q_meas) - kd * v_meas + bias


def _per_joint(gains, n: int) -> np.ndarray:
    """Gains given per joint of one arm (3), or per stacked joint (n), as an (n,) vector."""
    g = np.asarray(gains, dtype=float).ravel()
    return np.tile(g, n // g.size) if g.size != n and n % g.size == 0 else g * np.ones(n)


class JointHoldController(LeafSystem):
    """Holds every joint at a reference with a PD law on the station's measured signals.

    .. pydrake_system::

        name: JointHoldController
        input_ports:
        - joint_position
        - joint_velocity
        output_ports:
        - joint_torque_commanded

    The reference q_ref and the bias torque are numeric parameters of the context (defaults from the
    constructor), so a test or a run can change them without rebuilding. Every ``period`` the law reads
    the current inputs and the torque output holds the result (zero before the first tick). On a closed
    chain the reference must itself close the loop (e.g. from cooperative_inverse_kinematics), or the PD
    terms fight each other.
    """

    def __init__(self, q_ref, kp, kd, period: float, bias=None):
        super().__init__()
        q_ref = np.asarray(q_ref, dtype=float)
        n = q_ref.size
        self._kp = _per_joint(kp, n)
        self._kd = _per_joint(kd, n)
        self._q_in = self.DeclareVectorInputPort("joint_position", n)
        self._v_in = self.DeclareVectorInputPort("joint_velocity", n)
        self._ref = self.DeclareNumericParameter(BasicVector(q_ref))
        self._bias = self.DeclareNumericParameter(BasicVector(np.zeros(n) if bias is None else np.asarray(bias, dtype=float)))
        self._tau = self.DeclareDiscreteState(n)
        self.DeclareStateOutputPort("joint_torque_commanded", self._tau)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._tick)

    def _tick(self, context, discrete_state):
        discrete_state.get_mutable_vector().SetFromVector(
            joint_pd_torque(
                context.get_numeric_parameter(self._ref).value(),
                self._q_in.Eval(context),
                self._v_in.Eval(context),
                self._kp,
                self._kd,
                context.get_numeric_parameter(self._bias).value(),
            )
        )

    def reference_parameter_index(self) -> int:
        return self._ref

    def bias_parameter_index(self) -> int:
        return self._bias
