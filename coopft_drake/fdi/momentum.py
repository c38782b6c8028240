"""Model-based baseline: generalised-momentum residuals (De Luca & Mattone, ICRA 2003/2005).

For arm i with the nominal model (possibly wrong by the scenario's model error), p = M(q) q̇ obeys
ṗ = tau + tau_ext + C^T(q, q̇) q̇ with tau_ext = -J^T h (the load pushes back with the wrench the arm
applies to it; gravity is normal to the table). The observer

    r_k = K (p_k - p_0 - sum_{j<k} T (tau_j + tau_ext,j + C_j^T q̇_j + r_j))

converges to the joint torque the model does not explain (first order, bandwidth K): the missing torque
of a free-swinging joint, the holding torque of a locked one. C^T q̇ = Ṁ q̇ - C q̇, with Ṁ the directional
derivative of M along q̇. The residuals feed the same RBFN classifier and d-sample criterion as the
MLP residuals (``fdi.detector: momentum``).
"""

import numpy as np

from coopft_drake.fdi.neural import ActuatorFdiSystem
from coopft_drake.kinematics.arm_dynamics import ArmInertia, arm_bias, arm_mass_matrix
from coopft_drake.kinematics.planar import CooperativeGeometry, chain_kinematics, rotate_wrenches

OBSERVER_GAIN = 8.0
"""K [1/s]: with the 0.05 s sample, K T = 0.4 (a discrete first-order filter, stable for K T < 2)."""


def momentum_rate_terms(q_i, qd_i, h_world_i, tau_i, J_i, arm: ArmInertia, eps: float = 1e-6):
    """(p, tau + tau_ext + C^T q̇) of one arm at one sample."""
    M = arm_mass_matrix(q_i, arm)
    Mdot = (arm_mass_matrix(q_i + eps * qd_i, arm) - M) / eps
    ct_qd = Mdot @ qd_i - arm_bias(q_i, qd_i, arm)
    return M @ qd_i, tau_i - J_i.T @ h_world_i + ct_qd


def observer_step(p, rate, integral, r, gain: float, period: float):
    """One sample of the observer: returns (new integral, new residual)."""
    integral = integral + period * (rate + r)
    return integral, gain * (p - integral)


def momentum_residual_sequence(
    q, qd, h_sensor, tau, geometry: CooperativeGeometry, arms: list, gain: float = OBSERVER_GAIN, period: float = 0.05
) -> np.ndarray:
    """(N, 3m) residuals over a run's samples (row k uses samples 0..k; row 0 is zero)."""
    n = q.shape[1]
    m = n // 3
    R = np.zeros_like(q)
    integral = np.zeros(n)
    p0 = None
    r = np.zeros(n)
    prev_rate = np.zeros(n)
    for k in range(len(q)):
        ck = chain_kinematics(q[k], geometry)
        hw = rotate_wrenches(h_sensor[k], ck.ee[:, 2])
        p, rate = np.zeros(n), np.zeros(n)
        for i in range(m):
            sl = slice(3 * i, 3 * i + 3)
            p[sl], rate[sl] = momentum_rate_terms(q[k, sl], qd[k, sl], hw[sl], tau[k, sl], ck.J[i], arms[i])
        if p0 is None:
            p0 = p.copy()
            integral = p0.copy()
        else:
            integral, r = observer_step(p, prev_rate, integral, r, gain, period)
        R[k] = r
        prev_rate = rate
    return R


class MomentumFDI(ActuatorFdiSystem):
    """The momentum-observer baseline with the RBFN classifier and the same fault criterion as the neural FDI.

    .. pydrake_system::

        name: MomentumFDI
        input_ports:
        - joint_position
        - joint_velocity
        - wrist_wrench
        - joint_torque_commanded
        - link_status (only with ``link_input=True``)
        output_ports:
        - joint_faults
        - residual

    Same ports and outputs as NeuralFDI. Each tick: the observer integrates the previous sample's
    momentum rate (with the torque commanded over the last period) and updates the residual; the RBFN
    (trained on momentum residuals) classifies [r, zeta]. The joint criterion names the kind as the neural
    FDI's does (``lock_span``, ``lock_arm``); the confident margins, thresholds on the neural model's RBFN
    outputs, are not used. On hardware a held status holds the decision until the error it put in the
    observer's integral has faded to a tenth (5 ticks at K = 8 /s, T = 0.05 s).
    """

    def __init__(
        self,
        geometry: CooperativeGeometry,
        arms: list,
        rbfn,
        period: float,
        consecutive: int = 4,
        zeta_threshold: float = 4e-3,
        gain: float = OBSERVER_GAIN,
        max_faults: int = 1,
        criterion: str = "joint",
        residual_leak: float = 0.0,
        declared=None,
        consecutive_after_fault: int | None = None,
        lock_span: float | None = None,
        lock_arm: bool = False,
        link_input: bool = False,
    ):
        n = 3 * geometry.num_arms
        super().__init__(
            n,
            rbfn,
            period,
            consecutive,
            zeta_threshold,
            max_faults,
            criterion,
            residual_leak,
            declared,
            consecutive_after_fault,
            lock_span=lock_span,
            lock_arm=lock_arm,
            link_input=link_input,
        )
        self._g, self._arms, self._K = geometry, arms, float(gain)
        # a held sample enters the observer's integral: its error fades by (1 - K T) per tick, held until a tenth
        decay = 1.0 - self._K * float(period)
        self._stale_after = int(np.ceil(np.log(0.1) / np.log(decay))) if 0.0 < decay < 1.0 else 1
        self._obs = self.DeclareDiscreteState(n + 1)  # [observer integral, valid]
        self._prev_qd_state = self.DeclareDiscreteState(3 * n)  # previous q, q̇, h (their rate needs tau read now)

    def _momentum_and_rate(self, q, qd, h, tau):
        ck = chain_kinematics(q, self._g)
        hw = rotate_wrenches(h, ck.ee[:, 2])
        p, rate = np.zeros(self._n), np.zeros(self._n)
        for i, arm in enumerate(self._arms):
            sl = slice(3 * i, 3 * i + 3)
            p[sl], rate[sl] = momentum_rate_terms(q[sl], qd[sl], hw[sl], tau[sl], ck.J[i], arm)
        return p, rate

    def _tick(self, context, state):
        n = self._n
        q, qd, h = self._q.Eval(context), self._v.Eval(context), self._h.Eval(context)
        tau = self._tau.Eval(context)  # commanded over the last period: the previous sample's torque
        obs = context.get_discrete_state(self._obs).value()
        prev = context.get_discrete_state(self._prev_qd_state).value()
        state.get_mutable_vector(self._prev_qd_state).SetFromVector(np.concatenate([q, qd, h]))
        p, _ = self._momentum_and_rate(q, qd, h, np.zeros(n))
        if obs[-1] < 0.5:
            state.get_mutable_vector(self._obs).SetFromVector(np.append(p, 1.0))
            return
        _, prev_rate = self._momentum_and_rate(prev[:n], prev[n : 2 * n], prev[2 * n :], tau)
        r_prev = context.get_discrete_state(self._resid).value()
        integral, r = observer_step(p, prev_rate, obs[:n], r_prev, self._K, self._T)
        state.get_mutable_vector(self._obs).SetFromVector(np.append(integral, 1.0))
        self._decide(context, state, r, qd)
