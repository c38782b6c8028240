"""Closed-form rigid-body dynamics of one planar 3R arm (eq 1), for model-based parts of the package.

The paper's controllers avoid the arms' inertia matrix; the project uses it only where a model is the
point: gain design (the load-space inertia the motion loop sees) and the model-based residual baseline.
Tested against Drake's ``CalcMassMatrix``/``CalcBiasTerm`` (tests/test_arm_dynamics.py).
"""

from dataclasses import dataclass, field

import numpy as np

from coopft_drake.kinematics.planar import UARM2_LINK_LENGTHS


@dataclass(frozen=True)
class ArmInertia:
    """Inertial parameters of the three links of a planar arm.

    Attributes:
        masses: (3,) link masses [kg].
        com: (3,) centre-of-mass distance along each link from its proximal joint [m].
        izz: (3,) rotational inertia about each link's centre of mass, about z [kg m^2].
        link_lengths: (3,) [m].
    """

    masses: np.ndarray
    com: np.ndarray
    izz: np.ndarray
    link_lengths: np.ndarray = field(default_factory=lambda: np.asarray(UARM2_LINK_LENGTHS))

    def scaled(self, factor: float) -> "ArmInertia":
        """The same arm with every mass and inertia times ``factor`` (a uniform model error)."""
        return ArmInertia(self.masses * factor, self.com, self.izz * factor, self.link_lengths)


def _com_jacobians(q: np.ndarray, p: ArmInertia):
    """Per link k: (2, 3) translational Jacobian of its COM and the cumulative angles a_k (base yaw 0)."""
    a = np.cumsum(q)
    L = p.link_lengths
    e = np.stack([np.cos(a), np.sin(a)])  # (2, 3): unit vectors along the links
    eperp = np.stack([-np.sin(a), np.cos(a)])
    Jv = []
    for k in range(3):
        J = np.zeros((2, 3))
        for col in range(k + 1):
            v = p.com[k] * eperp[:, k]
            for j in range(col, k):
                v = v + L[j] * eperp[:, j]
            J[:, col] = v
        Jv.append(J)
    return Jv, a, e


def arm_mass_matrix(q: np.ndarray, p: ArmInertia) -> np.ndarray:
    """M_i(q_i) of eq 1 (3 x 3); independent of the base pose."""
    Jv, _, _ = _com_jacobians(q, p)
    M = np.zeros((3, 3))
    for k in range(3):
        Jw = np.zeros(3)
        Jw[: k + 1] = 1.0
        M += p.masses[k] * Jv[k].T @ Jv[k] + p.izz[k] * np.outer(Jw, Jw)
    return M


def arm_bias(q: np.ndarray, qdot: np.ndarray, p: ArmInertia) -> np.ndarray:
    """C_i(q_i, q̇_i) q̇_i of eq 1 (gravity is normal to the table, so g_i = 0 in the plane)."""
    Jv, a, e = _com_jacobians(q, p)
    adot = np.cumsum(qdot)
    L = p.link_lengths
    c = np.zeros(3)
    for k in range(3):
        # d/dt (J_k) q̇: each unit vector e_perp(a_j) turns at adot_j, giving -e(a_j) adot_j^2.
        acc = -p.com[k] * e[:, k] * adot[k] ** 2
        for j in range(k):
            acc = acc - L[j] * e[:, j] * adot[j] ** 2
        c += p.masses[k] * Jv[k].T @ acc
    return c


def load_space_inertia(q: np.ndarray, geometry, arms: list, load_mass_matrix: np.ndarray) -> np.ndarray:
    """M_eff = M_o + sum_i D_i^-T M_i D_i^-1: the inertia the load-space motion loop drives (3 x 3)."""
    from coopft_drake.kinematics.planar import load_jacobian

    M = np.array(load_mass_matrix, dtype=float)
    for i in range(geometry.num_arms):
        qi = q[3 * i : 3 * i + 3]
        Dinv = np.linalg.inv(load_jacobian(qi, geometry.bases[i], geometry.grasps[i], geometry.link_lengths))
        M += Dinv.T @ arm_mass_matrix(qi, arms[i]) @ Dinv
    return M
