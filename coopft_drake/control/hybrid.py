"""Fault-free hybrid motion/squeeze control (paper §2, after Wen & Kreutz-Delgado 1992).

tau = tau_m + tau_s, computed from measured signals only:

- motion (§2; the fault-free form of eq 23-24 with Q = D/m): the load pose and twist are estimated from
  every arm's encoders and velocity estimates (eq 4-5, averaged over the arms); the desired load wrench
  F = M_o a_d + b_o + K_p dx + K_v dv is shared equally by the arms, tau_m = D^T F / m, so the arms
  together apply F to the load (the load-dynamics compensation is the M_o a_d + b_o part);
- squeeze (§2, eq 27; the fault-free form of eq 28): the measured wrist wrenches, rotated to world axes
  with the measured joint angles, are projected on the squeeze subspace (P_s). The commanded squeeze
  wrench is the desired one plus K_f times the integral of the squeeze error (the integrator Wen &
  Kreutz-Delgado prescribe), projected back on the squeeze subspace, and applied as tau_s = J^T h_c, with
  J evaluated half a tick ahead (q + q̇ T/2): over a held tick that keeps the squeeze torques from leaking
  into the motion (SPEC §3b).

The law is :func:`hybrid_control`; :class:`HybridController` (the LeafSystem at the end) applies it, or the
§5.2/§5.3 laws of control/reconfigured.py once the supervisor reconfigures.

Gains are designed on the controller's model: K_p = w^2 diag(M_eff), K_v = 2 zeta w diag(M_eff), with
M_eff the load-space inertia of the whole chain at the start configuration.
"""

import math
from dataclasses import dataclass

import numpy as np

from coopft_drake.kinematics.planar import (
    CooperativeGeometry,
    arm_kinematics_terms,
    load_bias,
    load_jacobian_rows,
    load_mass_matrix,
    mean_load_twist,
    project_squeeze,
    rot2,
    squeeze_projector,
    wrap_float,
)


@dataclass(frozen=True)
class LoadModel:
    """What the controller assumes about the load (possibly wrong: model error)."""

    mass: float
    inertia_zz: float


@dataclass(frozen=True)
class HybridGains:
    """Gains of the hybrid controller.

    Attributes:
        kp: (3,) load-space stiffness [N/m, N/m, N m/rad].
        kv: (3,) load-space damping [N s/m, N s/m, N m s/rad].
        kf: squeeze integral gain [1/s]; the loop is a one-tick delay, stable for kf T < 2.
        squeeze_force: desired compression at each grasp [N].
        integral_limit: anti-windup bound on each component of the squeeze integral [N or N m].
    """

    kp: np.ndarray
    kv: np.ndarray
    kf: float
    squeeze_force: float
    integral_limit: float


def design_gains(
    m_eff: np.ndarray, omega: float, zeta: float, kf: float, squeeze_force: float, anti_windup: bool = True
) -> HybridGains:
    """Load-space PD gains that place the (model) closed loop at natural frequency omega, damping zeta;
    the squeeze integral clamped to 2 squeeze_force + 5 (infinite without ``anti_windup``)."""
    d = np.diag(np.asarray(m_eff, dtype=float))
    return HybridGains(
        kp=omega**2 * d,
        kv=2.0 * zeta * omega * d,
        kf=float(kf),
        squeeze_force=float(squeeze_force),
        integral_limit=2.0 * float(squeeze_force) + 5.0 if anti_windup else np.inf,
    )


def motion_wrench(x_o, v_o, x_d, v_d, a_d, gains: HybridGains, load: LoadModel) -> np.ndarray:
    """Desired load wrench F = M_o a_d + b_o + K_p (x_d - x_o) + K_v (v_d - v_o) (§2; T = I in the plane)."""
    Mo = load_mass_matrix(x_o, load.mass, load.inertia_zz)
    dx = x_d - x_o
    dx[2] = wrap_float(float(dx[2]))  # the orientation error wrapped to (-pi, pi]
    return Mo @ a_d + load_bias(x_o, v_o, load.mass) + gains.kp * dx + gains.kv * (v_d - v_o)


def motion_torques(D: np.ndarray, F: np.ndarray) -> np.ndarray:
    """tau_m = D^T F / m (eq 24 with Q = D/m, the fault-free case): each arm applies F/m at the load.

    Args:
        D: (m, 3, 3) the arms' load Jacobians D_i.
    """
    return np.einsum("mji,j->mi", D, F).ravel() / D.shape[0]


def desired_squeeze_wrench(x_o: np.ndarray, geometry: CooperativeGeometry, force: float) -> np.ndarray:
    """h_sd: every arm pushes ``force`` [N] toward the load centre, projected on the squeeze subspace
    (for symmetric grasps the projection changes nothing)."""
    r = np.asarray([rot2(x_o[2]) @ gr[:2] for gr in geometry.grasps])
    u = -r / np.linalg.norm(r, axis=1, keepdims=True)
    h = np.column_stack([force * u, np.zeros(geometry.num_arms)]).ravel()
    return project_squeeze(h, x_o, geometry)


def squeeze_torques(J: np.ndarray, h_c: np.ndarray) -> np.ndarray:
    """tau_s = J^T h_c, h_c already on the squeeze subspace (fault-free form of eq 28).

    Args:
        J: (m, 3, 3) arm Jacobians at the configuration the torques are meant for.
    """
    return np.einsum("mji,mj->mi", J, np.asarray(h_c).reshape(-1, 3)).ravel()


@dataclass(frozen=True)
class SqueezeReference:
    """Per-geometry constants of the squeeze loop, computed once: P_s and h_sd at zero load orientation
    (both rotate with the load, see :func:`project_squeeze_fixed`)."""

    projector: np.ndarray
    desired_load_frame: np.ndarray

    @staticmethod
    def make(geometry: CooperativeGeometry, force: float) -> "SqueezeReference":
        return SqueezeReference(squeeze_projector(np.zeros(3), geometry), desired_squeeze_wrench(np.zeros(3), geometry, force))


def squeeze_integral(z, e, gains: HybridGains, period: float) -> list:
    """The squeeze integral after one tick: z + K_f T e, each component clamped to
    +-``gains.integral_limit`` (anti-windup), on Python floats (lists in, a list out).

    Every law (fault-free, §5.2, §5.3) accumulates its squeeze error through this one function."""
    kT, lim = gains.kf * period, gains.integral_limit
    return [min(max(zk + kT * ek, -lim), lim) for zk, ek in zip(z, e, strict=True)]


def hybrid_control(
    theta,
    theta_dot,
    h_sensor,
    desired,
    z,
    gains: HybridGains,
    load: LoadModel,
    geometry: CooperativeGeometry,
    period: float,
    squeeze: SqueezeReference,
):
    """One tick of the fault-free hybrid law (§2; eq 23-24 and eq 28 with Q = D/m).

    tau = :func:`motion_torques` (D, :func:`motion_wrench`) + :func:`squeeze_torques` (J at q + q̇ T/2,
    h_c), with h_c = P_s (h_sd + z + K_f T e) (:func:`project_squeeze_fixed`) and e the squeeze error of the
    measured wrenches in load axes, rotated to world axes. The arithmetic is written out on Python floats
    (this runs every tick; numpy's per-call overhead on 3-vectors dominated it), in the same order as the
    composition of those functions, so both give the same torques (the numpy composition is the reference
    in tests/test_control.py); the two 6x6 products with P_s stay numpy calls (BLAS) for that reason.

    Args:
        desired: [x_d, v_d, a_d] (9,).
        z: (3m,) squeeze integral up to the previous sample.
        squeeze: SqueezeReference.make(geometry, gains.squeeze_force).

    Returns:
        (tau (3m,), squeeze error e (3m,), load pose estimate (3,), next squeeze integral (3m,)). The
        integral used in tau includes the current error: h_c = P_s (h_sd + z'), z' = :func:`squeeze_integral`
        (z, e), which is also the next integral. A non-finite input (checked first) gives NaN everywhere:
        the caller must not apply it.
    """
    inputs = (theta, theta_dot, h_sensor, z, desired)
    if not all(math.isfinite(v) for x in inputs for v in (x.tolist() if isinstance(x, np.ndarray) else x)):
        n = 3 * geometry.num_arms  # a non-finite reading: NaN everywhere, the caller must not apply it
        return np.full(n, np.nan), np.full(n, np.nan), np.full(3, np.nan), np.full(n, np.nan)
    terms = arm_kinematics_terms(theta, geometry)
    m = len(terms)
    n = 3 * m
    th = theta.tolist() if isinstance(theta, np.ndarray) else [float(v) for v in theta]
    thd = theta_dot.tolist() if isinstance(theta_dot, np.ndarray) else [float(v) for v in theta_dot]
    hs = h_sensor.tolist() if isinstance(h_sensor, np.ndarray) else [float(v) for v in h_sensor]
    zl = z.tolist() if isinstance(z, np.ndarray) else [float(v) for v in z]
    xd = desired.tolist() if isinstance(desired, np.ndarray) else [float(v) for v in desired]
    one = (1.0, 1.0, 1.0)
    D = [(*load_jacobian_rows(t), one) for t in terms]
    # Load pose: mean of the arms' estimates (eq 4), the angle averaged about arm 1's (ChainKinematics.load_pose).
    phi = [t[1] for t in terms]
    sx, sy, sa = phi[0][0], phi[0][1], 0.0
    for p in phi[1:]:
        sx, sy = sx + p[0], sy + p[1]
    for p in phi:
        sa = sa + wrap_float(p[2] - phi[0][2])
    x_o = (sx / m, sy / m, phi[0][2] + sa / m)
    v_o = mean_load_twist(D, thd)  # eq 5, mean over arms
    # motion_wrench: F = M_o a_d + b_o + K_p dx + K_v dv. The load frame sits at its centre of mass, so
    # M_o = diag(m, m, izz) and the centripetal bias b_o is zero.
    mass, izz = load.mass, load.inertia_zz
    Ma = (mass * xd[6], mass * xd[7], izz * xd[8])
    b_o = (0.0, 0.0, 0.0)
    dx = (xd[0] - x_o[0], xd[1] - x_o[1], wrap_float(xd[2] - x_o[2]))
    kp, kv = np.asarray(gains.kp, dtype=float).tolist(), np.asarray(gains.kv, dtype=float).tolist()
    F = [Ma[i] + b_o[i] + kp[i] * dx[i] + kv[i] * (xd[3 + i] - v_o[i]) for i in range(3)]
    # motion_torques: tau_m = D^T F / m.
    tau_m = [(D[a][0][i] * F[0] + D[a][1][i] * F[1] + D[a][2][i] * F[2]) / m for a in range(m) for i in range(3)]
    # Squeeze error in load axes (P_s and h_sd are constant there), then in world axes for the integral.
    h_load = _rotate_each(hs, [terms[a][0][2] - x_o[2] for a in range(m)])
    Ph = (squeeze.projector @ np.array(h_load)).tolist()
    hd = squeeze.desired_load_frame.tolist()
    e = _rotate_each([hd[k] - Ph[k] for k in range(n)], [x_o[2]] * m)
    integral = squeeze_integral(zl, e, gains, period)
    hT = 0.5 * period
    J_pred = arm_kinematics_terms([th[k] + hT * thd[k] for k in range(n)], geometry)
    theta_pred = x_o[2] + hT * v_o[2]
    h_world = _rotate_each(hd, [x_o[2]] * m)
    h_load_c = _rotate_each([h_world[k] + integral[k] for k in range(n)], [-theta_pred] * m)
    h_c = _rotate_each((squeeze.projector @ np.array(h_load_c)).tolist(), [theta_pred] * m)
    # squeeze_torques: tau_s = J^T h_c (row 2 of J is [1, 1, 1]).
    tau = []
    for a in range(m):
        j0, j1 = J_pred[a][2], J_pred[a][3]
        h0, h1, h2 = h_c[3 * a], h_c[3 * a + 1], h_c[3 * a + 2]
        for i in range(3):
            tau.append(tau_m[3 * a + i] + (j0[i] * h0 + j1[i] * h1 + 1.0 * h2))
    return np.array(tau), np.array(e), np.array(x_o), np.array(integral)


def _rotate_each(h: list, angles: list) -> list:
    """rotate_wrenches on Python floats: [fx, fy, mz] of arm a rotated by angles[a]."""
    out = list(h)
    for a, ang in enumerate(angles):
        c, s = math.cos(ang), math.sin(ang)
        f0, f1 = h[3 * a], h[3 * a + 1]
        out[3 * a], out[3 * a + 1] = c * f0 - s * f1, s * f0 + c * f1
    return out
