"""Closed-form planar arm dynamics against Drake."""

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from coopft_drake.kinematics.arm_dynamics import arm_bias, arm_mass_matrix, load_space_inertia
from coopft_drake.kinematics.planar import cooperative_inverse_kinematics
from coopft_drake.plant.cooperative import add_cooperative_plant, arm_inertias
from coopft_drake.scenario import PlantConfig


def test_mass_matrix_and_bias_match_drake():
    """Each arm's M_i(q_i) and C_i q̇_i equal Drake's for that arm's joints. The load rides on arm 1 in
    Drake's tree, so arm 2 (no load in its subtree) is compared: Drake's rows/columns of its joints."""
    cp = add_cooperative_plant(DiagramBuilder(), PlantConfig())
    plant = cp.plant
    ctx = plant.CreateDefaultContext()
    params = arm_inertias(cp)
    rng = np.random.default_rng(0)
    idx = cp.position_indices[3:6]
    for _ in range(100):
        q = rng.uniform(-np.pi, np.pi, size=6)
        v = rng.normal(size=6)
        qp, vp = np.zeros(6), np.zeros(6)
        qp[cp.position_indices], vp[cp.position_indices] = q, v
        vp[cp.position_indices[:3]] = 0.0  # arm 1 still: no coupling terms through the base
        plant.SetPositions(ctx, qp)
        plant.SetVelocities(ctx, vp)
        M = plant.CalcMassMatrix(ctx)
        np.testing.assert_allclose(arm_mass_matrix(q[3:], params[1]), M[np.ix_(idx, idx)], atol=1e-12)
        np.testing.assert_allclose(arm_bias(q[3:], v[3:], params[1]), plant.CalcBiasTerm(ctx)[idx], atol=1e-12)


def test_load_space_inertia_is_symmetric_positive_definite():
    cp = add_cooperative_plant(DiagramBuilder(), PlantConfig())
    q = cooperative_inverse_kinematics(np.zeros(3), cp.geometry)
    M = load_space_inertia(q, cp.geometry, arm_inertias(cp), np.diag([0.45, 0.45, 0.00156]))
    np.testing.assert_allclose(M, M.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    assert M[0, 0] > 0.45  # the arms add to the load's own mass
