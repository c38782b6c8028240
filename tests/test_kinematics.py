"""Closed-form kinematics (coopft_drake.kinematics.planar) against Drake's own kinematics."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, PlanarJoint, RotationalInertia, SpatialInertia
from pydrake.systems.framework import DiagramBuilder

from coopft_drake.kinematics import planar as K
from coopft_drake.plant.cooperative import add_cooperative_plant
from coopft_drake.scenario import PlantConfig

N_CONFIGS = 120


@pytest.fixture(scope="module", params=[2, 3])
def coop(request):
    builder = DiagramBuilder()
    cp = add_cooperative_plant(builder, PlantConfig(arms=request.param))
    return cp, cp.plant.CreateDefaultContext()


def _planar(X: RigidTransform) -> np.ndarray:
    return np.array([X.translation()[0], X.translation()[1], X.rotation().ToRollPitchYaw().yaw_angle()])


def _planar_rows(J6: np.ndarray) -> np.ndarray:
    """Drake spatial Jacobian rows [w; v] -> planar rows [vx, vy, wz]."""
    return J6[[3, 4, 2], :]


def test_forward_kinematics_and_phi_match_drake(coop):
    cp, ctx = coop
    plant, g = cp.plant, cp.geometry
    rng = np.random.default_rng(1)
    for _ in range(N_CONFIGS):
        q = rng.uniform(-np.pi, np.pi, size=3 * cp.num_arms)
        plant.SetPositions(ctx, _to_plant_q(cp, q))
        X_WL = cp.load_body.EvalPoseInWorld(ctx)  # placed by arm 1 (tree weld)
        for i in range(cp.num_arms):
            qi = q[3 * i : 3 * i + 3]
            ee = K.arm_forward_kinematics(qi, g.bases[i], g.link_lengths)
            np.testing.assert_allclose(K.pose_difference(ee, _planar(cp.sensor_bodies[i].EvalPoseInWorld(ctx))), 0, atol=1e-12)
            # phi_i: the load pose implied by arm i's sensor frame and its grasp.
            X_LG = RigidTransform(RotationMatrix.MakeZRotation(g.grasps[i, 2]), [g.grasps[i, 0], g.grasps[i, 1], 0])
            want = _planar(cp.sensor_bodies[i].EvalPoseInWorld(ctx) @ X_LG.inverse())
            np.testing.assert_allclose(
                K.pose_difference(K.load_pose_from_arm(qi, g.bases[i], g.grasps[i]), want), 0, atol=1e-12
            )
        np.testing.assert_allclose(
            K.pose_difference(K.load_pose_from_arm(q[:3], g.bases[0], g.grasps[0]), _planar(X_WL)), 0, atol=1e-12
        )


def _to_plant_q(cp, q_stacked):
    q = np.zeros(cp.plant.num_positions())
    q[cp.position_indices] = q_stacked
    return q


def test_jacobians_match_drake(coop):
    cp, ctx = coop
    plant, g = cp.plant, cp.geometry
    rng = np.random.default_rng(2)
    W = plant.world_frame()
    for _ in range(N_CONFIGS):
        q = rng.uniform(-np.pi, np.pi, size=3 * cp.num_arms)
        plant.SetPositions(ctx, _to_plant_q(cp, q))
        for i in range(cp.num_arms):
            qi = q[3 * i : 3 * i + 3]
            cols = cp.position_indices[3 * i : 3 * i + 3]
            J6 = plant.CalcJacobianSpatialVelocity(
                ctx, JacobianWrtVariable.kV, cp.sensor_bodies[i].body_frame(), [0, 0, 0], W, W
            )
            np.testing.assert_allclose(K.arm_jacobian(qi, g.bases[i]), _planar_rows(J6)[:, cols], atol=1e-9)
            # J_oi: the shift of a load twist to grasp point i (Drake's SpatialVelocity.Shift).
            x_o = K.load_pose_from_arm(qi, g.bases[i], g.grasps[i])
            v_o = rng.normal(size=3)
            V = SpatialVelocity([0, 0, v_o[2]], [v_o[0], v_o[1], 0])
            r = np.append(K.rot2(x_o[2]) @ g.grasps[i, :2], 0.0)
            Vs = V.Shift(r)
            np.testing.assert_allclose(
                K.grasp_jacobian(x_o, g.grasps[i]) @ v_o,
                [Vs.translational()[0], Vs.translational()[1], Vs.rotational()[2]],
                atol=1e-12,
            )
            np.testing.assert_allclose(
                K.grasp_jacobian_inverse(x_o, g.grasps[i]) @ K.grasp_jacobian(x_o, g.grasps[i]), np.eye(3), atol=1e-12
            )
        # D_1: the load rides on arm 1 in the tree, so Drake's load-origin Jacobian w.r.t. arm 1's joints is D_1 (eq 5).
        J6L = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, cp.load_body.body_frame(), [0, 0, 0], W, W)
        np.testing.assert_allclose(
            K.load_jacobian(q[:3], g.bases[0], g.grasps[0]), _planar_rows(J6L)[:, cp.position_indices[:3]], atol=1e-9
        )


def test_stacked_quantities_on_closed_chain(coop):
    cp, _ = coop
    g = cp.geometry
    rng = np.random.default_rng(3)
    m = cp.num_arms
    for _ in range(N_CONFIGS):
        x_o = np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.04, 0.04), rng.uniform(-0.3, 0.3)])
        q = K.cooperative_inverse_kinematics(x_o, g)
        assert K.loop_closure_errors(q, g).max() < 1e-12
        np.testing.assert_allclose(K.load_poses_from_arms(q, g) - x_o, 0, atol=1e-12)
        # eq 5 on the closed chain: joint velocities from D_i^{-1} v_o give one load twist for every arm.
        v_o = rng.normal(size=3)
        D = K.stacked_load_jacobian(q, g)
        assert D.shape == (3, 3 * m)
        qdot = np.concatenate([np.linalg.solve(D[:, 3 * i : 3 * i + 3], v_o) for i in range(m)])
        for i in range(m):
            np.testing.assert_allclose(D[:, 3 * i : 3 * i + 3] @ qdot[3 * i : 3 * i + 3], v_o, atol=1e-10)
        # Grasp matrix and squeeze projector: P_s is an orthogonal projector onto null(G).
        G = K.grasp_matrix(x_o, g)
        Ps = K.squeeze_projector(x_o, g)
        np.testing.assert_allclose(Ps @ Ps, Ps, atol=1e-12)
        np.testing.assert_allclose(Ps, Ps.T, atol=1e-12)
        np.testing.assert_allclose(G @ Ps, 0, atol=1e-12)
        assert np.linalg.matrix_rank(Ps, tol=1e-9) == 3 * m - 3
        # Torques D^T h_s with h_s squeeze produce no load wrench: sum_i J_oi^T h_i = 0 (statics of eq 3).
        h_s = Ps @ rng.normal(size=3 * m)
        np.testing.assert_allclose(G @ h_s, 0, atol=1e-12)


def test_load_inertia_and_bias_match_drake():
    """M_o and b_o (eq 3) against a free planar body in Drake, with the centre of mass off the frame."""
    plant = MultibodyPlant(0.0)
    mass, izz, com = 0.45, 0.00156, np.array([0.03, -0.02])
    body = plant.AddRigidBody(
        "load",
        SpatialInertia.MakeFromCentralInertia(mass, [com[0], com[1], 0.0], RotationalInertia(0.6 * izz, 0.6 * izz, izz)),
    )
    plant.AddJoint(PlanarJoint("planar", plant.world_frame(), body.body_frame(), [0, 0, 0]))
    plant.mutable_gravity_field().set_gravity_vector([0, 0, -9.81])
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(4)
    for _ in range(100):
        x = np.array([rng.normal() * 0.1, rng.normal() * 0.1, rng.uniform(-np.pi, np.pi)])
        v = rng.normal(size=3)
        plant.SetPositions(ctx, x)
        plant.SetVelocities(ctx, v)
        np.testing.assert_allclose(K.load_mass_matrix(x, mass, izz, com), plant.CalcMassMatrix(ctx), atol=1e-12)
        np.testing.assert_allclose(K.load_bias(x, v, mass, com), plant.CalcBiasTerm(ctx), atol=1e-12)


def test_inverse_kinematics_round_trip_and_unreachable():
    base = np.array([0.1, -0.2, 0.4])
    rng = np.random.default_rng(5)
    for _ in range(200):
        q = rng.uniform([-2.5, 0.2, -2.5], [2.5, 2.8, 2.5])
        ee = K.arm_forward_kinematics(q, base)
        np.testing.assert_allclose(K.arm_inverse_kinematics(ee, base, elbow=1.0), K.wrap_angle(q), atol=1e-9)
    with pytest.raises(K.UnreachablePoseError, match="annulus"):
        K.arm_inverse_kinematics(np.array([5.0, 0.0, 0.0]), base)


def test_wrench_rotation_and_statics_identity():
    """tau = J^T h: the virtual-work identity every controller relies on (h in world axes)."""
    rng = np.random.default_rng(6)
    for _ in range(50):
        q, base = rng.normal(size=3), rng.normal(size=3)
        qd, h = rng.normal(size=3), rng.normal(size=3)
        # power: h . v_ee = tau . qd
        J = K.arm_jacobian(q, base)
        assert abs(h @ (J @ qd) - (J.T @ h) @ qd) < 1e-12
        th = rng.uniform(-np.pi, np.pi)
        hw = K.rotate_wrenches(h, th)
        np.testing.assert_allclose(hw[:2], K.rot2(th) @ h[:2], atol=1e-14)
        assert hw[2] == h[2]
        np.testing.assert_allclose(K.rotate_wrenches(hw, [-th]), h, atol=1e-12)
    assert np.isnan(K.rotate_wrenches(np.ones(3), np.inf)[:2]).all()  # a non-finite angle: NaN, no error


def test_squeeze_projection_forms_and_the_closed_chain_mean(coop):
    cp, _ = coop
    g = cp.geometry
    rng = np.random.default_rng(8)
    for _ in range(N_CONFIGS):
        x_o = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(-np.pi, np.pi)])
        h = rng.normal(size=3 * cp.num_arms)
        want = K.squeeze_projector(x_o, g) @ h
        np.testing.assert_allclose(K.project_squeeze_fixed(h, x_o[2], K.squeeze_projector(np.zeros(3), g)), want, atol=1e-12)
        # On a closed chain the mean load pose equals the common value.
        qc = K.cooperative_inverse_kinematics(x_o * [1, 1, 0.1], g)
        np.testing.assert_allclose(K.chain_kinematics(qc, g).load_pose(), x_o * [1, 1, 0.1], atol=1e-12)
    # the angles are averaged about arm 1's: estimates straddling +-pi average to pi, not 0
    phi = [(0.0, 0.0, np.pi - 0.01), (0.0, 0.0, -np.pi + 0.01)]
    assert abs(K.wrap_float(K.mean_load_pose(phi)[2] - np.pi)) < 1e-12


def _vectorized_chain_kinematics(q, g):
    """A numpy reference of chain_kinematics over every arm at once (test-only)."""
    m = g.num_arms
    a = np.cumsum(np.asarray(q, dtype=float).reshape(m, 3), axis=1)
    a += g.bases[:, 2:3]
    Lc = np.cos(a) * g.link_lengths
    Ls = np.sin(a) * g.link_lengths
    J = np.empty((m, 3, 3))
    J[:, 0, ::-1] = -np.cumsum(Ls[:, ::-1], axis=1)
    J[:, 1, ::-1] = np.cumsum(Lc[:, ::-1], axis=1)
    J[:, 2, :] = 1.0
    ee = np.empty((m, 3))
    ee[:, 0] = g.bases[:, 0] + J[:, 1, 0]  # J[:, 1, 0] = sum of L_k cos(a_k)
    ee[:, 1] = g.bases[:, 1] - J[:, 0, 0]  # J[:, 0, 0] = -sum of L_k sin(a_k)
    ee[:, 2] = a[:, 2]
    tho = a[:, 2] - g.grasps[:, 2]
    c, s = np.cos(tho), np.sin(tho)
    r = np.empty((m, 2))
    r[:, 0] = c * g.grasps[:, 0] - s * g.grasps[:, 1]
    r[:, 1] = s * g.grasps[:, 0] + c * g.grasps[:, 1]
    phi = ee.copy()
    phi[:, :2] -= r
    phi[:, 2] = tho
    D = J.copy()
    D[:, 0, :] += r[:, 1:2]
    D[:, 1, :] -= r[:, 0:1]
    return K.ChainKinematics(ee=ee, phi=phi, J=J, D=D, r=r)


def test_chain_kinematics_matches_a_vectorized_reference(coop):
    cp, _ = coop
    rng = np.random.default_rng(10)
    for _ in range(N_CONFIGS):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, size=3 * cp.num_arms)
        a, b = K.chain_kinematics(q, cp.geometry), _vectorized_chain_kinematics(q, cp.geometry)
        for name in ("ee", "phi", "J", "D", "r"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-14, err_msg=name)
        np.testing.assert_array_equal(K.chain_kinematics(list(q), cp.geometry).D, a.D)
        qd = rng.normal(size=3 * cp.num_arms)
        want = np.einsum("mij,mj->i", a.D, qd.reshape(-1, 3)) / cp.num_arms
        np.testing.assert_allclose(a.load_twist(qd), want, rtol=0, atol=1e-14)
        i = int(rng.integers(cp.num_arms))
        qi, g = q[3 * i : 3 * i + 3], cp.geometry
        np.testing.assert_array_equal(K.arm_forward_kinematics(qi, g.bases[i]), a.ee[i])
        np.testing.assert_array_equal(K.load_jacobian(qi, g.bases[i], g.grasps[i]), a.D[i])


def test_non_finite_angles_give_nans_not_errors(coop):
    cp, _ = coop
    q = np.zeros(3 * cp.num_arms)
    q[1] = np.inf
    ck = K.chain_kinematics(q, cp.geometry)  # checked, not caught: the arm's terms are NaN
    assert np.isnan(ck.phi[0]).all() and np.isnan(ck.D[0][:2]).all() and np.isfinite(ck.phi[1]).all()
    with pytest.raises(ValueError, match="joint angles"):
        K.chain_kinematics(np.zeros(3 * cp.num_arms + 1), cp.geometry)
