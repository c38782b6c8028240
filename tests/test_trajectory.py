"""Trajectories: the nominal quintic, the §3 cubic replanner, random plans, and the sampling system."""

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from coopft_drake.control.trajectory import (
    LoadTrajectorySource,
    check_plan_feasible,
    cubic_plan_from_state,
    evaluate_plan,
    quintic_plan,
    random_plan,
)
from coopft_drake.plant.cooperative import add_cooperative_plant
from coopft_drake.scenario import PlantConfig


def test_quintic_is_rest_to_rest():
    x0, x1 = np.array([0.1, -0.2, 0.3]), np.array([0.13, -0.18, 0.4])
    plan = quintic_plan(x0, x1, 3.0, t0=1.0)
    x, v, a = evaluate_plan(plan, 1.0)
    np.testing.assert_allclose(x, x0)
    np.testing.assert_allclose(v, 0, atol=1e-15)
    np.testing.assert_allclose(a, 0, atol=1e-15)
    x, v, a = evaluate_plan(plan, 4.0)
    np.testing.assert_allclose(x, x1, atol=1e-12)
    np.testing.assert_allclose(v, 0, atol=1e-12)
    np.testing.assert_allclose(a, 0, atol=1e-12)
    np.testing.assert_allclose(evaluate_plan(plan, 2.5)[0], (x0 + x1) / 2, atol=1e-12)  # symmetric
    np.testing.assert_allclose(evaluate_plan(plan, 9.0)[0], x1, atol=1e-12)  # held after the end
    np.testing.assert_allclose(evaluate_plan(plan, 0.0)[0], x0)  # and before the start
    # velocity and acceleration are the derivatives of the position
    t, h = 2.1, 1e-6
    xm, xp = evaluate_plan(plan, t - h)[0], evaluate_plan(plan, t + h)[0]
    np.testing.assert_allclose(evaluate_plan(plan, t)[1], (xp - xm) / (2 * h), atol=1e-7)
    vm, vp = evaluate_plan(plan, t - h)[1], evaluate_plan(plan, t + h)[1]
    np.testing.assert_allclose(evaluate_plan(plan, t)[2], (vp - vm) / (2 * h), atol=1e-6)


def test_cubic_replan_starts_from_the_current_velocity():
    x_now, v_now, goal = np.array([0.01, 0.02, 0.05]), np.array([0.02, -0.01, 0.1]), np.array([0.03, 0.02, 0.1])
    plan = cubic_plan_from_state(x_now, v_now, goal, 2.0, t0=1.5)
    x, v, _ = evaluate_plan(plan, 1.5)
    np.testing.assert_allclose(x, x_now)
    np.testing.assert_allclose(v, v_now)
    x, v, _ = evaluate_plan(plan, 3.5)
    np.testing.assert_allclose(x, goal, atol=1e-12)
    np.testing.assert_allclose(v, 0, atol=1e-12)
    np.testing.assert_allclose(plan.goal, goal, atol=1e-12)


def test_random_plans_are_seeded_and_feasible():
    cp = add_cooperative_plant(DiagramBuilder(), PlantConfig())
    a = [random_plan(np.random.default_rng(3), np.zeros(3), cp.geometry, cp.joint_lower, cp.joint_upper) for _ in range(2)]
    np.testing.assert_array_equal(a[0].coeffs, a[1].coeffs)
    plans = [
        random_plan(np.random.default_rng(k), np.zeros(3), cp.geometry, cp.joint_lower, cp.joint_upper) for k in range(20)
    ]
    assert len({round(p.duration, 9) for p in plans}) == 20
    for p in plans:
        assert check_plan_feasible(p, cp.geometry, cp.joint_lower, cp.joint_upper) is None
        assert 2.0 <= p.duration <= 4.0


def test_infeasible_plan_is_reported():
    cp = add_cooperative_plant(DiagramBuilder(), PlantConfig())
    far = quintic_plan(np.zeros(3), np.array([0.0, 0.5, 0.0]), 2.0)
    assert "cannot reach" in check_plan_feasible(far, cp.geometry, cp.joint_lower, cp.joint_upper)
    folded = quintic_plan(np.zeros(3), np.array([0.3, 0.0, 0.0]), 2.0)  # arm 2 folds its elbow
    assert "limit" in check_plan_feasible(folded, cp.geometry, cp.joint_lower, cp.joint_upper)


def test_source_follows_the_plan_in_its_context():
    plan = quintic_plan(np.zeros(3), np.array([0.03, 0.02, 0.1]), 3.0)
    src = LoadTrajectorySource(plan)
    ctx = src.CreateDefaultContext()
    port = src.GetOutputPort("load_desired")
    np.testing.assert_allclose(port.Eval(ctx), 0, atol=1e-15)
    ctx.SetTime(1.5)
    x, v, a = evaluate_plan(plan, 1.5)
    np.testing.assert_allclose(port.Eval(ctx), np.concatenate([x, v, a]))
    # A replacement plan in the context's abstract state takes over.
    other = quintic_plan(np.ones(3), np.ones(3), 1.0)
    ctx.get_mutable_abstract_state(src.plan_state_index()).set_value(other)
    np.testing.assert_allclose(port.Eval(ctx)[:3], 1.0)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_plan_duration_must_be_positive(bad):
    with pytest.raises(ValueError, match="duration"):
        quintic_plan(np.zeros(3), np.ones(3), bad)
    with pytest.raises(ValueError, match="duration"):
        cubic_plan_from_state(np.zeros(3), np.zeros(3), np.ones(3), bad, 0.0)


def test_plan_record_round_trip_names_the_fields():
    from coopft_drake.control.trajectory import PLAN_SIZE, PlanRecord, cubic_plan_from_state, decode_plan, encode_plan

    plan = cubic_plan_from_state([0.0, 0.01, 0.1], [0.02, 0.0, -0.05], [0.03, 0.02, 0.1], 1.5, 1.2)
    v = encode_plan(plan)
    r = PlanRecord(v)
    assert len(v) == PLAN_SIZE and r.active == 1.0 and (r.t0, r.duration) == (1.2, 1.5)
    assert (r.x_c1, r.theta_c1, r.y_c0) == (0.02, -0.05, 0.01)
    back = decode_plan(v)
    assert (back.t0, back.duration) == (plan.t0, plan.duration)
    np.testing.assert_array_equal(back.coeffs, plan.coeffs)
    assert decode_plan(encode_plan(None)) is None
