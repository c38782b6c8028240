"""The vectorized post-run series equal the per-sample kinematics they replace."""

import numpy as np
import pytest

from coopft_drake.kinematics.planar import (
    arm_forward_kinematics,
    cooperative_inverse_kinematics,
    load_pose_from_arm,
    loop_closure_errors,
    rotate_wrenches,
)
from coopft_drake.plant.cooperative import default_geometry
from coopft_drake.scenario import PlantConfig
from coopft_drake.simulation import metrics


@pytest.mark.parametrize("arms", [2, 3])
def test_series_match_per_sample_functions(arms):
    g = default_geometry(PlantConfig(arms=arms))
    rng = np.random.default_rng(3)
    q0 = cooperative_inverse_kinematics(np.zeros(3), g)
    q = q0 + rng.normal(0.0, 0.05, (40, 3 * arms))  # loops slightly open: nonzero closure errors
    h = rng.normal(0.0, 2.0, (40, 3 * arms))
    for arm in range(arms):
        want = np.array([load_pose_from_arm(x[3 * arm : 3 * arm + 3], g.bases[arm], g.grasps[arm], g.link_lengths) for x in q])
        np.testing.assert_allclose(metrics.load_pose_series(q, g, arm), want, atol=1e-12)
    want = np.array([loop_closure_errors(x, g).max() for x in q])
    assert want.min() > 1e-4
    np.testing.assert_allclose(metrics.loop_closure_series(q, g), want, atol=1e-12)
    want = np.array(
        [
            np.concatenate(
                [
                    rotate_wrenches(hk[3 * i : 3 * i + 3], arm_forward_kinematics(x[3 * i : 3 * i + 3], g.bases[i])[2])
                    for i in range(arms)
                ]
            )
            for x, hk in zip(q, h, strict=True)
        ]
    )
    np.testing.assert_allclose(metrics.world_wrenches(q, h, g), want, atol=1e-12)
