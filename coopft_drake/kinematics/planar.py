"""Closed-form kinematics of m planar 3R arms rigidly holding one load (paper §2, eq 3–5).

Pure numpy, no Drake: every function here is cheap enough to call at each control tick and is tested
against Drake's own kinematics (tests/test_kinematics.py).

Conventions (used everywhere in the package):

- A planar pose is ``[x, y, theta]`` in the world (table) frame; a planar twist is ``[vx, vy, omega]``
  of a stated point; a planar wrench is ``[fx, fy, mz]`` about a stated point.
- Arm ``i`` has its base at ``bases[i] = [x, y, yaw]`` and joint angles ``q_i`` (3,). Its end-effector
  frame E_i is the wrist force/torque sensor frame at the tip of link 3.
- Grasp ``i`` is ``grasps[i] = [rx, ry, beta]``: E_i sits at point ``r_i = (rx, ry)`` of the load
  frame with orientation ``theta_o + beta``. The load frame sits at the load's centre of mass.
- Stacked vectors follow arm order: ``q = [q_1; ...; q_m]`` (3m), ``h = [h_1; ...; h_m]`` (3m).
- ``h_i`` is the wrench arm ``i`` applies to the load at its grasp point, in world axes. With that sign
  the load obeys eq 3 (``M_o dv_o + b_o = J_o^T h``) and a static arm obeys ``tau_i = J_i^T h_i``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

UARM2_LINK_LENGTHS = (0.203, 0.203, 0.203)
"""Link lengths of the UARM II [m] (paper §6)."""


class UnreachablePoseError(ValueError):
    """A requested end-effector or load pose is outside an arm's workspace."""


@dataclass(frozen=True)
class CooperativeGeometry:
    """The fixed geometry of the cooperative system.

    Attributes:
        bases: (m, 3) base poses ``[x, y, yaw]`` in the world frame.
        grasps: (m, 3) grasp transforms ``[rx, ry, beta]`` (see module docstring).
        link_lengths: (3,) link lengths, the same for every arm.
    """

    bases: np.ndarray
    grasps: np.ndarray
    link_lengths: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "bases", np.asarray(self.bases, dtype=float).reshape(-1, 3))
        object.__setattr__(self, "grasps", np.asarray(self.grasps, dtype=float).reshape(-1, 3))
        object.__setattr__(self, "link_lengths", np.asarray(self.link_lengths, dtype=float).reshape(3))
        if self.bases.shape != self.grasps.shape:
            raise ValueError(f"bases {self.bases.shape} and grasps {self.grasps.shape} disagree")
        # the same values as Python floats, for the per-tick scalar kinematics (arm_kinematics_terms)
        object.__setattr__(self, "_float_rows", (self.bases.tolist(), self.grasps.tolist(), self.link_lengths.tolist()))

    @property
    def num_arms(self) -> int:
        return self.bases.shape[0]


def rot2(theta: float) -> np.ndarray:
    """2x2 rotation matrix."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def wrap_angle(a):
    """Wraps angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a), 2.0 * np.pi)


def wrap_float(a: float) -> float:
    """:func:`wrap_angle` of one Python float (the same convention: (-pi, pi])."""
    return math.pi - ((math.pi - a) % (2.0 * math.pi))


def pose_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a - b`` for planar poses, the angle wrapped to (-pi, pi]."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d[..., 2] = wrap_angle(d[..., 2])
    return d


def arm_forward_kinematics(q_i: np.ndarray, base: np.ndarray, link_lengths=UARM2_LINK_LENGTHS) -> np.ndarray:
    """End-effector pose ``[x, y, theta]`` of one planar 3R arm (direct kinematics used in eq 4), from
    :func:`arm_terms`."""
    return np.array(arm_terms(_floats(q_i), _floats(base), (0.0, 0.0, 0.0), _floats(link_lengths))[0])


def arm_jacobian(q_i: np.ndarray, base: np.ndarray, link_lengths=UARM2_LINK_LENGTHS) -> np.ndarray:
    """Geometric Jacobian J_i (eq 1): ``[vx, vy, omega]`` of the end-effector point = J_i q̇_i, from
    :func:`arm_terms`."""
    _, _, j0, j1, _ = arm_terms(_floats(q_i), _floats(base), (0.0, 0.0, 0.0), _floats(link_lengths))
    return np.array([j0, j1, (1.0, 1.0, 1.0)])


def load_pose_from_end_effector(ee_pose: np.ndarray, grasp: np.ndarray) -> np.ndarray:
    """Load pose implied by one end-effector pose and its grasp."""
    theta_o = ee_pose[2] - grasp[2]
    p_o = ee_pose[:2] - rot2(theta_o) @ grasp[:2]
    return np.array([p_o[0], p_o[1], theta_o])


def end_effector_pose_from_load(x_o: np.ndarray, grasp: np.ndarray) -> np.ndarray:
    """End-effector pose of the arm holding grasp ``grasp`` of a load at pose ``x_o``."""
    return np.array(grasp_pose(_floats(x_o), _floats(grasp)))


def grasp_pose(x_o, grasp) -> tuple:
    """:func:`end_effector_pose_from_load` on Python floats: (x, y, theta) of grasp (gx, gy, gtheta) on a
    load at (xo, yo, theta_o): the grasp offset rotated by theta_o, the angles added."""
    gx, gy = _rotate_point(x_o[2], grasp)
    return x_o[0] + gx, x_o[1] + gy, x_o[2] + grasp[2]


def load_pose_from_arm(q_i: np.ndarray, base: np.ndarray, grasp: np.ndarray, link_lengths=UARM2_LINK_LENGTHS) -> np.ndarray:
    """phi_i(q_i), eq 4: the load pose computed from the joint positions of arm i alone (:func:`arm_terms`)."""
    return np.array(arm_terms(_floats(q_i), _floats(base), _floats(grasp), _floats(link_lengths))[1])


def grasp_jacobian(x_o: np.ndarray, grasp: np.ndarray) -> np.ndarray:
    """J_oi(x_o), eq 3: end-effector twist of grasp i = J_oi v_o (rigid-body shift of the load twist)."""
    r = rot2(x_o[2]) @ grasp[:2]
    return np.array([[1.0, 0.0, -r[1]], [0.0, 1.0, r[0]], [0.0, 0.0, 1.0]])


def grasp_jacobian_inverse(x_o: np.ndarray, grasp: np.ndarray) -> np.ndarray:
    """J_oi^{-1}(x_o): the shift back from grasp point to load frame origin."""
    r = rot2(x_o[2]) @ grasp[:2]
    return np.array([[1.0, 0.0, r[1]], [0.0, 1.0, -r[0]], [0.0, 0.0, 1.0]])


def load_jacobian(q_i: np.ndarray, base: np.ndarray, grasp: np.ndarray, link_lengths=UARM2_LINK_LENGTHS) -> np.ndarray:
    """D_i(q_i) = J_oi^{-1}(x_o) J_i(q_i), eq 5: load twist v_o = D_i q̇_i, with x_o = phi_i(q_i)
    (:func:`arm_terms`, :func:`load_jacobian_rows`)."""
    terms = arm_terms(_floats(q_i), _floats(base), _floats(grasp), _floats(link_lengths))
    return np.array([*load_jacobian_rows(terms), (1.0, 1.0, 1.0)])


def split_arms(v: np.ndarray, num_arms: int) -> np.ndarray:
    """Reshapes a stacked 3m vector into (m, 3)."""
    return np.asarray(v, dtype=float).reshape(num_arms, 3)


def load_poses_from_arms(q: np.ndarray, geometry: CooperativeGeometry) -> np.ndarray:
    """(m, 3): phi_i(q_i) for every arm (eq 4). In a closed chain all rows agree."""
    qs = split_arms(q, geometry.num_arms)
    return np.array(
        [
            load_pose_from_arm(qs[i], geometry.bases[i], geometry.grasps[i], geometry.link_lengths)
            for i in range(geometry.num_arms)
        ]
    )


def stacked_load_jacobian(q: np.ndarray, geometry: CooperativeGeometry) -> np.ndarray:
    """D(q) = [D_1(q_1) ... D_m(q_m)] (3 x 3m), §2: joint torques D^T h_osc with h_osc squeeze do not move the load."""
    qs = split_arms(q, geometry.num_arms)
    return np.hstack(
        [load_jacobian(qs[i], geometry.bases[i], geometry.grasps[i], geometry.link_lengths) for i in range(geometry.num_arms)]
    )


def stacked_grasp_jacobian(x_o: np.ndarray, geometry: CooperativeGeometry) -> np.ndarray:
    """J_o(x_o) = [J_o1; ...; J_om] (3m x 3), eq 3. Its transpose is the grasp matrix."""
    return np.vstack([grasp_jacobian(x_o, g) for g in geometry.grasps])


def grasp_matrix(x_o: np.ndarray, geometry: CooperativeGeometry) -> np.ndarray:
    """G = J_o^T (3 x 3m), eq 3: the net wrench on the load at its frame origin is G h."""
    return stacked_grasp_jacobian(x_o, geometry).T


def squeeze_projector(x_o: np.ndarray, geometry: CooperativeGeometry) -> np.ndarray:
    """P_s(x_o) (3m x 3m), Fig 1 / Wen & Kreutz-Delgado 1992: the squeeze part of end-effector wrenches.

    The squeeze subspace is the null space of the grasp matrix G = J_o^T (wrenches that add to zero on the
    load); the motion subspace is its orthogonal complement, the range of J_o. P_s = I - J_o J_o^+ is the
    orthogonal projector onto the squeeze subspace, and I - P_s the one onto the motion subspace.
    """
    Jo = stacked_grasp_jacobian(x_o, geometry)
    return np.eye(Jo.shape[0]) - Jo @ np.linalg.solve(Jo.T @ Jo, Jo.T)


def load_mass_matrix(x_o: np.ndarray, mass: float, inertia_zz: float, com=(0.0, 0.0)) -> np.ndarray:
    """M_o(x_o), eq 3: planar inertia of the load about its frame origin, in world axes.

    Args:
        inertia_zz: rotational inertia about the centre of mass.
        com: centre of mass in the load frame (zero for the shipped load, whose frame is at its COM).
    """
    cx, cy = _rotate_point(x_o[2], com)
    return np.array(
        [
            [mass, 0.0, -mass * cy],
            [0.0, mass, mass * cx],
            [-mass * cy, mass * cx, inertia_zz + mass * (cx * cx + cy * cy)],
        ]
    )


def load_bias(x_o: np.ndarray, v_o: np.ndarray, mass: float, com=(0.0, 0.0)) -> np.ndarray:
    """b_o(x_o, v_o), eq 3: centrifugal terms of the planar load (gravity is normal to the table).

    With the centre of mass at c (world axes) from the frame origin, the COM acceleration carries
    -omega^2 c, so b_o = [-m omega^2 c_x, -m omega^2 c_y, 0]; it vanishes for a frame at the COM.
    """
    cx, cy = _rotate_point(x_o[2], com)
    w2 = float(v_o[2]) ** 2
    return np.array([-mass * w2 * cx, -mass * w2 * cy, 0.0])


def _rotate_point(theta: float, p) -> tuple:
    c, s = math.cos(theta), math.sin(theta)
    return c * p[0] - s * p[1], s * p[0] + c * p[1]


def arm_inverse_kinematics(
    ee_pose: np.ndarray, base: np.ndarray, elbow: float = 1.0, link_lengths=UARM2_LINK_LENGTHS
) -> np.ndarray:
    """Joint angles of a planar 3R arm that put its end-effector at ``ee_pose``.

    Args:
        elbow: +1 or -1, the sign of q_2 (the two solutions of the 2R sub-problem).

    Raises:
        UnreachablePoseError: the wrist point is out of the 2R annulus.
    """
    L1, L2, L3 = link_lengths
    phi = ee_pose[2] - base[2]
    d_world = ee_pose[:2] - L3 * np.array([np.cos(ee_pose[2]), np.sin(ee_pose[2])]) - base[:2]
    w = rot2(-base[2]) @ d_world
    r2 = float(w @ w)
    c2 = (r2 - L1 * L1 - L2 * L2) / (2.0 * L1 * L2)
    if not -1.0 <= c2 <= 1.0:
        raise UnreachablePoseError(
            f"wrist point at distance {np.sqrt(r2):.4f} m from the base is outside the reachable annulus "
            f"[{abs(L1 - L2):.4f}, {L1 + L2:.4f}] m"
        )
    q2 = float(np.sign(elbow) or 1.0) * np.arccos(c2)
    q1 = np.arctan2(w[1], w[0]) - np.arctan2(L2 * np.sin(q2), L1 + L2 * np.cos(q2))
    q3 = phi - q1 - q2
    return wrap_angle(np.array([q1, q2, q3]))


def cooperative_inverse_kinematics(x_o: np.ndarray, geometry: CooperativeGeometry, elbows=None) -> np.ndarray:
    """Stacked joint angles q (3m) that close the chain with the load at pose ``x_o``.

    Raises:
        UnreachablePoseError: naming the arm that cannot reach its grasp.
    """
    m = geometry.num_arms
    elbows = np.ones(m) if elbows is None else np.asarray(elbows, dtype=float)
    q = []
    for i in range(m):
        ee = end_effector_pose_from_load(np.asarray(x_o, dtype=float), geometry.grasps[i])
        try:
            q.append(arm_inverse_kinematics(ee, geometry.bases[i], elbows[i], geometry.link_lengths))
        except UnreachablePoseError as e:
            raise UnreachablePoseError(f"arm {i + 1} cannot reach load pose {np.round(x_o, 4).tolist()}: {e}") from None
    return np.concatenate(q)


def loop_closure_errors(q: np.ndarray, geometry: CooperativeGeometry) -> np.ndarray:
    """(m-1,) distance [m] between each arm i >= 2's end-effector and its grasp point on the load as
    placed by arm 1 (arm 1 carries the load in the kinematic tree, the others close the loop). From
    :func:`arm_kinematics_terms` on Python floats (the run loop checks it at every control tick)."""
    terms = arm_kinematics_terms(q, geometry)
    x_o = terms[0][1]  # phi_1 (eq 4)
    grasps = geometry._float_rows[1]
    errs = []
    for i in range(1, geometry.num_arms):
        ee, want = terms[i][0], grasp_pose(x_o, grasps[i])  # arm i's end-effector, its grasp on that load
        errs.append(math.hypot(ee[0] - want[0], ee[1] - want[1]))
    return np.array(errs)


@dataclass(slots=True)
class ChainKinematics:
    """Every arm's kinematic quantities at one set of joint angles (:func:`chain_kinematics`).

    Attributes:
        ee: (m, 3) end-effector poses.
        phi: (m, 3) phi_i(q_i), eq 4.
        J: (m, 3, 3) arm Jacobians J_i.
        D: (m, 3, 3) load Jacobians D_i, eq 5.
        r: (m, 2) grasp points relative to the load origin, world axes (R(theta_o) r_i, per arm's phi_i).
    """

    ee: np.ndarray
    phi: np.ndarray
    J: np.ndarray
    D: np.ndarray
    r: np.ndarray

    def load_pose(self) -> np.ndarray:
        """The mean of the arms' load-pose estimates (:func:`mean_load_pose`)."""
        return np.array(mean_load_pose(self.phi.tolist()))

    def load_twist(self, qdot: np.ndarray) -> np.ndarray:
        """Mean over arms of D_i q̇_i (eq 5, :func:`mean_load_twist`)."""
        qd = qdot.tolist() if isinstance(qdot, np.ndarray) else list(qdot)
        return np.array(mean_load_twist(self.D.tolist(), qd))


def mean_load_pose(phi) -> tuple:
    """The load pose as the mean of the arms' estimates phi_i (eq 4), each angle taken relative to arm 1's
    and wrapped before averaging (so estimates straddling +-pi do not average to 0)."""
    m = len(phi)
    ref = phi[0][2]
    return (
        sum(p[0] for p in phi) / m,
        sum(p[1] for p in phi) / m,
        ref + sum(wrap_float(p[2] - ref) for p in phi) / m,
    )


def arm_load_twist(D_i, q0: float, q1: float, q2: float) -> tuple:
    """D_i q̇_i (eq 5) on Python floats, ``D_i`` the three rows of D_i."""
    return tuple(r[0] * q0 + r[1] * q1 + r[2] * q2 for r in D_i)


def mean_load_twist(D, qdot) -> list:
    """(1/m) sum_i D_i q̇_i (eq 5) on Python floats; ``D`` is per arm the three rows of D_i."""
    m = len(D)
    twists = [arm_load_twist(D[a], qdot[3 * a], qdot[3 * a + 1], qdot[3 * a + 2]) for a in range(m)]
    return [sum(t[i] for t in twists) / m for i in range(3)]


def arm_terms(q_i, base, grasp, link_lengths=UARM2_LINK_LENGTHS) -> tuple:
    """The direct kinematics of one planar 3R arm and what eq 1, 4 and 5 need of it, on Python floats:
    (ee pose (3,), phi_i (3,) the load pose it implies (eq 4), J_i rows 0 and 1 (eq 1; row 2 is
    [1, 1, 1]), r (2,) the grasp point from the load origin in world axes).

    The one implementation of the arm's kinematics: :func:`arm_forward_kinematics`, :func:`arm_jacobian`,
    :func:`load_pose_from_arm`, :func:`load_jacobian` and :func:`chain_kinematics` read their quantities
    from it. Takes sequences of three floats (this runs for every arm at every tick). A non-finite angle
    gives NaN everywhere (checked, not caught).
    """
    q0, q1, q2 = q_i
    bx, by, yaw = base
    gx, gy, beta = grasp
    L0, L1, L2 = link_lengths
    if not math.isfinite(q0 + q1 + q2):  # NaN and inf propagate into the sum
        nan = math.nan
        return (nan, nan, nan), (nan, nan, nan), (nan, nan, nan), (nan, nan, nan), (nan, nan)
    a1 = yaw + q0  # cumulative joint angles + base yaw
    a2 = a1 + q1
    a3 = a2 + q2
    lc0, lc1, lc2 = L0 * math.cos(a1), L1 * math.cos(a2), L2 * math.cos(a3)
    ls0, ls1, ls2 = L0 * math.sin(a1), L1 * math.sin(a2), L2 * math.sin(a3)
    j0 = (-(ls0 + ls1 + ls2), -(ls1 + ls2), -ls2)
    j1 = (lc0 + lc1 + lc2, lc1 + lc2, lc2)
    ex, ey = bx + j1[0], by - j0[0]
    tho = a3 - beta
    c, s = math.cos(tho), math.sin(tho)
    rx, ry = c * gx - s * gy, s * gx + c * gy
    return (ex, ey, a3), (ex - rx, ey - ry, tho), j0, j1, (rx, ry)


def _floats(v) -> list:
    return np.asarray(v, dtype=float).ravel().tolist()


def arm_kinematics_terms(q, geometry: CooperativeGeometry) -> list:
    """:func:`arm_terms` of every arm from the stacked joint angles (3m)."""
    ql = q.tolist() if isinstance(q, np.ndarray) else [float(v) for v in q]
    if len(ql) != 3 * geometry.num_arms:
        raise ValueError(f"{len(ql)} joint angles for {geometry.num_arms} arms (expected {3 * geometry.num_arms})")
    bases, grasps, L = geometry._float_rows
    return [arm_terms(ql[3 * i : 3 * i + 3], bases[i], grasps[i], L) for i in range(len(bases))]


def load_jacobian_rows(term) -> tuple:
    """Rows 0 and 1 of D_i (eq 5) from one :func:`arm_kinematics_terms` entry (row 2 is [1, 1, 1])."""
    _, _, j0, j1, r = term
    return (j0[0] + r[1], j0[1] + r[1], j0[2] + r[1]), (j1[0] - r[0], j1[1] - r[0], j1[2] - r[0])


def chain_kinematics(q: np.ndarray, geometry: CooperativeGeometry) -> ChainKinematics:
    """Every arm's :func:`arm_terms` at once, as arrays (the per-tick path of the controllers and FDIs)."""
    terms = arm_kinematics_terms(q, geometry)
    one = (1.0, 1.0, 1.0)
    J = [(j0, j1, one) for _, _, j0, j1, _ in terms]
    D = [(*load_jacobian_rows(t), one) for t in terms]
    return ChainKinematics(
        ee=np.array([t[0] for t in terms]),
        phi=np.array([t[1] for t in terms]),
        J=np.array(J),
        D=np.array(D),
        r=np.array([t[4] for t in terms]),
    )


def rotate_wrench_list(h: list, angles: list) -> list:
    """:func:`rotate_wrenches` on Python floats: [fx, fy, mz] of arm a rotated by angles[a]."""
    out = list(h)
    for a, ang in enumerate(angles):
        c, s = (math.cos(ang), math.sin(ang)) if math.isfinite(ang) else (math.nan, math.nan)
        f0, f1 = h[3 * a], h[3 * a + 1]
        out[3 * a], out[3 * a + 1] = c * f0 - s * f1, s * f0 + c * f1
    return out


def rotate_wrenches(h, angles) -> np.ndarray:
    """Stacked planar wrenches [fx, fy, mz] (3m) rotated by per-arm angles (or one angle for all), e.g.
    sensor -> world axes (the moment is unchanged)."""
    hl = _floats(h)
    m = len(hl) // 3
    return np.array(rotate_wrench_list(hl, [float(angles)] * m if np.ndim(angles) == 0 else _floats(angles)))


def project_squeeze_fixed(h, theta_o: float, projector_at_zero: np.ndarray) -> list:
    """P_s(x_o) h from P_s at zero load orientation: P_s depends on the load pose only through its
    rotation, and P_s(theta) = R P_s(0) R^T with R = blockdiag(rot(theta), 1) per arm (a list of floats)."""
    hl = _floats(h)
    m = len(hl) // 3
    back = (projector_at_zero @ np.array(rotate_wrench_list(hl, [-theta_o] * m))).tolist()
    return rotate_wrench_list(back, [theta_o] * m)
