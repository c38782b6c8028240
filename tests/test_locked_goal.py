"""The nearest goal reachable with a locked joint (§3 / §5.3, supervisor.checks) against a brute-force
reference: a grid over the arm's two free joints, then scipy's least squares from its best point."""

import numpy as np
import pytest

from coopft_drake.kinematics.planar import (
    UnreachablePoseError,
    arm_inverse_kinematics,
    cooperative_inverse_kinematics,
    end_effector_pose_from_load,
    load_pose_from_arm,
    wrap_angle,
)
from coopft_drake.plant.cooperative import default_geometry
from coopft_drake.scenario import PlantConfig
from coopft_drake.supervisor import checks

G = default_geometry(PlantConfig())
Q0 = cooperative_inverse_kinematics(np.zeros(3), G)
W = np.array([1.0, 1.0, 0.2])


def reachable_goal_reference(q, locked, goal, geometry, angle_weight=0.2):
    """min over arm f's two free joints of |[x, y, angle_weight * wrap(theta)] - goal's|^2: every point of
    a 121 x 121 grid over (-pi, pi]^2, then Levenberg-Marquardt from the best one to tight tolerances.
    The angle is returned in the goal's branch."""
    from scipy.optimize import least_squares

    f, j = divmod(int(locked), 3)
    qf = np.array(q[3 * f : 3 * f + 3], dtype=float)
    free = [k for k in range(3) if k != j]
    w = np.array([1.0, 1.0, angle_weight])

    def pose(x):
        qq = qf.copy()
        qq[free] = x
        return load_pose_from_arm(qq, geometry.bases[f], geometry.grasps[f], geometry.link_lengths)

    def resid(x):
        d = pose(x) - goal
        d[2] = wrap_angle(d[2])
        return w * d

    grid = np.linspace(-np.pi, np.pi, 121)
    start = min(((a, b) for a in grid for b in grid), key=lambda x: float(np.sum(resid(np.array(x)) ** 2)))
    sol = least_squares(resid, np.array(start), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    best = pose(sol.x)
    best[2] = goal[2] + wrap_angle(best[2] - goal[2])
    return best


def _cost(p, goal):
    d = p - goal
    d[2] = wrap_angle(d[2])
    return float(np.sum((W * d) ** 2))


@pytest.mark.parametrize("locked", range(6))
def test_reachable_goal_agrees_with_the_brute_force_reference(locked):
    rng = np.random.default_rng(locked)
    x0 = np.zeros(3)
    checked = 0
    for _ in range(6):
        q = Q0 + rng.uniform(-0.1, 0.1, 6)
        goal = x0 + np.array([0.06, 0.06, 0.4]) * rng.uniform(-1.0, 1.0, 3)
        ref = reachable_goal_reference(q, locked, goal, G)
        try:
            got = checks.reachable_goal_with_locked_joint(q, locked, goal, G)
        except UnreachablePoseError:
            with pytest.raises(UnreachablePoseError):
                cooperative_inverse_kinematics(ref, G)
            continue
        np.testing.assert_allclose(got, ref, atol=1e-7)
        assert _cost(got, goal) <= _cost(ref, goal) + 1e-12
        f, j = divmod(locked, 3)  # arm f reaches it with the locked joint at its angle (one of its two elbows)
        ee = end_effector_pose_from_load(got, G.grasps[f])
        qs = [arm_inverse_kinematics(ee, G.bases[f], e, G.link_lengths)[j] for e in (1.0, -1.0)]
        assert min(abs(wrap_angle(a - q[locked])) for a in qs) < 1e-7
        checked += 1
    assert checked >= 3


def test_reachable_goal_is_the_goal_when_reachable():
    """A goal the arm reaches with its joint where it is comes back unchanged (zero cost)."""
    for locked in range(6):
        goal = np.array([0.01, -0.02, 0.05])
        q = cooperative_inverse_kinematics(goal, G)
        np.testing.assert_allclose(checks.reachable_goal_with_locked_joint(q, locked, goal, G), goal, atol=1e-9)
