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
  J evaluated half a tick ahead (q + q̇ T/2): the torques are held over the tick, and J at its midpoint
  keeps them from leaking into the motion.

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
    load_jacobian_rows,
    mean_load_pose,
    mean_load_twist,
    project_squeeze_fixed,
    rot2,
    rotate_wrench_list,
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
        motion_ki: rate [1/s] of the load-pose error integral (beyond the paper; 0 = the paper's PD law):
            each tick adds T motion_ki K_p (x_d - x_o) to the integral wrench (:func:`motion_integral`).
        motion_integral_limit: (3,) bound on each component of that wrench [N, N, N m].
    """

    kp: np.ndarray
    kv: np.ndarray
    kf: float
    squeeze_force: float
    integral_limit: float
    motion_ki: float = 0.0
    motion_integral_limit: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):  # the gains as Python floats, for the per-tick law
        object.__setattr__(self, "kp_list", np.asarray(self.kp, dtype=float).tolist())
        object.__setattr__(self, "kv_list", np.asarray(self.kv, dtype=float).tolist())


def design_gains(
    m_eff: np.ndarray,
    omega: float,
    zeta: float,
    kf: float,
    squeeze_force: float,
    anti_windup: bool = True,
    motion_ki: float = 0.0,
    motion_integral_limit=(0.0, 0.0, 0.0),
) -> HybridGains:
    """Load-space PD gains that place the (model) closed loop at natural frequency omega, damping zeta;
    the squeeze integral clamped to 2 squeeze_force + 5 (infinite without ``anti_windup``); the
    load-pose error integral at rate ``motion_ki`` within ``motion_integral_limit`` (:func:`motion_integral`)."""
    d = np.diag(np.asarray(m_eff, dtype=float))
    return HybridGains(
        kp=omega**2 * d,
        kv=2.0 * zeta * omega * d,
        kf=float(kf),
        squeeze_force=float(squeeze_force),
        integral_limit=2.0 * float(squeeze_force) + 5.0 if anti_windup else np.inf,
        motion_ki=float(motion_ki),
        motion_integral_limit=tuple(float(v) for v in motion_integral_limit),
    )


def motion_integral(w, x_o, x_d, gains: HybridGains, period: float) -> list:
    """The next load-pose error integral (beyond the paper, whose §2 law is PD): the wrench ``w`` (3,)
    plus T motion_ki K_p (x_d - x_o), each component clamped to motion_integral_limit; the orientation
    error wrapped to (-pi, pi]. Added to the desired load wrench (:func:`motion_wrench`), it removes the
    steady load error a PD law leaves against static friction. Zero with motion_ki 0."""
    ki, kp, lim = gains.motion_ki, gains.kp_list, gains.motion_integral_limit
    if ki <= 0.0:
        return [0.0, 0.0, 0.0]
    dx = _pose_error(x_d, x_o)
    return [min(max(w[i] + period * ki * kp[i] * dx[i], -lim[i]), lim[i]) for i in range(3)]


def _pose_error(x_d, x_o) -> tuple:
    """x_d - x_o for planar poses (three floats each), the orientation error wrapped to (-pi, pi]."""
    return (x_d[0] - x_o[0], x_d[1] - x_o[1], wrap_float(x_d[2] - x_o[2]))


def motion_wrench(x_o, v_o, x_d, v_d, a_d, gains: HybridGains, load: LoadModel, integral=None) -> list:
    """Desired load wrench F = M_o a_d + b_o + K_p (x_d - x_o) + K_v (v_d - v_o) (§2, eq 3; T = I in the
    plane), the orientation error wrapped to (-pi, pi]. The load frame sits at the load's centre of mass
    (:class:`LoadModel`), so M_o = diag(m, m, I_zz) and b_o = 0 (:func:`load_mass_matrix`,
    :func:`load_bias` with com = 0). ``integral`` (beyond the paper): the load-pose error integral
    (:func:`motion_integral`) added to F; None = none. Sequences of three floats in, a list out."""
    kp, kv = gains.kp_list, gains.kv_list
    Ma = (load.mass * a_d[0], load.mass * a_d[1], load.inertia_zz * a_d[2])
    dx = _pose_error(x_d, x_o)
    w = (0.0, 0.0, 0.0) if integral is None else integral
    return [Ma[i] + kp[i] * dx[i] + kv[i] * (v_d[i] - v_o[i]) + w[i] for i in range(3)]


def motion_torques(D, F) -> list:
    """tau_m = D^T F / m (eq 24 with Q = D/m, the fault-free case): each arm applies F/m at the load.

    Args:
        D: per arm the three rows of D_i (nested sequences; an (m, 3, 3) array works too).
    """
    f0, f1, f2 = F
    m = len(D)
    return [(Di[0][i] * f0 + Di[1][i] * f1 + Di[2][i] * f2) / m for Di in D for i in range(3)]


def desired_squeeze_wrench(x_o: np.ndarray, geometry: CooperativeGeometry, force: float) -> np.ndarray:
    """h_sd: every arm pushes ``force`` [N] toward the load centre, projected on the squeeze subspace
    (for symmetric grasps the projection changes nothing)."""
    r = np.asarray([rot2(x_o[2]) @ gr[:2] for gr in geometry.grasps])
    u = -r / np.linalg.norm(r, axis=1, keepdims=True)
    h = np.column_stack([force * u, np.zeros(geometry.num_arms)]).ravel()
    return squeeze_projector(x_o, geometry) @ h


def squeeze_torques(J, h_c) -> list:
    """tau_s = J^T h_c, h_c (3m) already on the squeeze subspace (fault-free form of eq 28).

    Args:
        J: per arm the three rows of J_i at the configuration the torques are meant for (nested
            sequences; an (m, 3, 3) array works too).
    """
    out = []
    for a, Ja in enumerate(J):
        h0, h1, h2 = h_c[3 * a], h_c[3 * a + 1], h_c[3 * a + 2]
        out += [Ja[0][i] * h0 + Ja[1][i] * h1 + Ja[2][i] * h2 for i in range(3)]
    return out


@dataclass(frozen=True)
class SqueezeReference:
    """Per-geometry constants of the squeeze loop, computed once: P_s and h_sd at zero load orientation
    (both rotate with the load, see :func:`project_squeeze_fixed`)."""

    projector: np.ndarray
    desired_load_frame: np.ndarray

    def __post_init__(self):  # h_sd as Python floats, for the per-tick law
        object.__setattr__(self, "desired_load_list", np.asarray(self.desired_load_frame, dtype=float).tolist())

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
    motion_integral=None,
):
    """One tick of the fault-free hybrid law (§2; eq 23-24 and eq 28 with Q = D/m).

    tau = :func:`motion_torques` (D, :func:`motion_wrench`) + :func:`squeeze_torques` (J at q + q̇ T/2,
    h_c), with h_c = P_s (h_sd + z') (:func:`project_squeeze_fixed`), z' = :func:`squeeze_integral` (z, e)
    and e the squeeze error of the measured wrenches (in load axes, where P_s and h_sd are constant),
    rotated to world axes.

    Args:
        desired: [x_d, v_d, a_d] (9,).
        z: (3m,) squeeze integral up to the previous sample.
        squeeze: SqueezeReference.make(geometry, gains.squeeze_force).
        motion_integral: the load-pose error integral added to F (:func:`motion_integral`); None = none.

    Returns:
        (tau (3m,), squeeze error e (3m,), load pose estimate (3,), next squeeze integral (3m,)). The
        integral used in tau includes the current error, and is also the next integral. A non-finite
        input (checked first) gives NaN everywhere: the caller must not apply it.
    """
    th, thd, hs, zl, xd = (
        x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x] for x in (theta, theta_dot, h_sensor, z, desired)
    )
    if not math.isfinite(sum(th) + sum(thd) + sum(hs) + sum(zl) + sum(xd)):  # NaN and inf propagate into the sum
        n = 3 * geometry.num_arms
        return np.full(n, np.nan), np.full(n, np.nan), np.full(3, np.nan), np.full(n, np.nan)
    terms = arm_kinematics_terms(th, geometry)
    m = len(terms)
    one = (1.0, 1.0, 1.0)
    D = [(*load_jacobian_rows(t), one) for t in terms]
    x_o = mean_load_pose([t[1] for t in terms])  # eq 4, mean over arms
    v_o = mean_load_twist(D, thd)  # eq 5, mean over arms
    F = motion_wrench(x_o, v_o, xd[0:3], xd[3:6], xd[6:9], gains, load, motion_integral)
    tau_m = motion_torques(D, F)
    h_load = rotate_wrench_list(hs, [t[0][2] - x_o[2] for t in terms])  # sensor -> load axes
    hd = squeeze.desired_load_list
    Ph = (squeeze.projector @ np.array(h_load)).tolist()
    e = rotate_wrench_list([hd[k] - Ph[k] for k in range(3 * m)], [x_o[2]] * m)
    integral = squeeze_integral(zl, e, gains, period)
    hT = 0.5 * period
    J_pred = [(t[2], t[3], one) for t in arm_kinematics_terms([th[k] + hT * thd[k] for k in range(3 * m)], geometry)]
    theta_pred = x_o[2] + hT * v_o[2]
    h_sd = rotate_wrench_list(hd, [x_o[2]] * m)
    h_c = project_squeeze_fixed([h_sd[k] + integral[k] for k in range(3 * m)], theta_pred, squeeze.projector)
    tau_s = squeeze_torques(J_pred, h_c)
    return np.array([tau_m[k] + tau_s[k] for k in range(3 * m)]), np.array(e), np.array(x_o), np.array(integral)
