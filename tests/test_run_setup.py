"""The per-run work around a campaign simulation: the run's scenario without the YAML round trip, and
the run loop's divergence check."""

from types import SimpleNamespace

import numpy as np
import pytest

import coopft_drake.fdi.dataset as DS
from coopft_drake.kinematics.planar import (
    arm_forward_kinematics,
    cooperative_inverse_kinematics,
    end_effector_pose_from_load,
    load_pose_from_arm,
    loop_closure_errors,
)
from coopft_drake.plant.cooperative import joint_limits
from coopft_drake.scenario import PlantConfig, ScenarioError, dump_scenario, override_paths
from coopft_drake.simulation.stepping import DIVERGENCE_JOINT_SPEED, DIVERGENCE_LOOP_ERROR, plant_divergence


def _full_load(spec: DS.RunSpec, detector: str = "none"):
    """The run's scenario the long way: the probe's flag forced off, so it is loaded from YAML text."""
    spec.scenario(detector)  # the probe
    saved = dict(DS._PROBES)
    try:
        for k, v in saved.items():
            DS._PROBES[k] = (*v[:2], False)
        return spec.scenario(detector)
    finally:
        DS._PROBES.update(saved)


@pytest.mark.parametrize(
    "spec",
    [
        DS.RunSpec(seed=3, duration=3.0),
        DS.RunSpec(seed=4, duration=3.0, fault=("FSJF", 2, 1.234), model_error=0.1),
        DS.RunSpec(seed=5, duration=3.0, fault=("LJF", 4, 0.5), overrides=("plant: {profile: realistic}",)),
        DS.RunSpec(seed=6, fault=("JPF", 1, 0.5), fault_mode="drift", more_faults=(("FSJF", 4, 1.0, "bias", 0.2),)),
        DS.RunSpec(seed=7, spread=1.5, known_faults=(("LJF", 2),), overrides=("plant: {profile: realistic}",)),
        DS.RunSpec(seed=8, arms=3, fault=("FSJF", 7, 1.0)),
    ],
)
def test_run_scenario_without_yaml_is_the_loaded_one(spec, monkeypatch):
    spec.scenario("auto")  # the probe, loaded once
    with monkeypatch.context() as m:  # from here on the fast path must serve it: no YAML load at all
        m.setattr(DS, "load_scenario", lambda *a, **k: pytest.fail("the run's scenario was loaded from YAML"))
        fast = spec.scenario("auto")
    assert fast == _full_load(spec, "auto")
    assert type(fast.duration) is float and type(fast.seed) is int
    assert dump_scenario(fast) == dump_scenario(_full_load(spec, "auto"))


def test_a_run_key_the_probe_does_not_hold_is_refused():
    probe = DS.RunSpec(seed=3, duration=3.0).scenario()
    base = {"plant": {"arms": 2}, "fdi": {"detector": "none"}}
    spec = {"seed": 3, "duration": 3.0, "trajectory": {"goal": [0, 0, 0], "duration": 2.0}, **base}
    DS._scenario_from_probe(probe, spec, base)
    with pytest.raises(ValueError, match="run key 'plant.load_mass'"):
        DS._scenario_from_probe(probe, {**spec, "plant": {"arms": 2, "load_mass": 0.1}}, base)
    with pytest.raises(ValueError, match="run key 'hedge'"):
        DS._scenario_from_probe(probe, {**spec, "hedge": True}, base)


def test_overrides_that_set_a_run_value_take_the_yaml_path():
    DS.RunSpec(seed=9, duration=3.0).scenario()  # a probe without overrides
    spec = DS.RunSpec(seed=9, duration=3.0, fault=("FSJF", 0, 1.0), overrides=("faults: []", "trajectory: {duration: 2.0}"))
    s = spec.scenario()
    assert s.faults == [] and s.trajectory.duration == 2.0  # the overrides win, as in load_scenario
    key = next(k for k in DS._PROBES if k[1] == spec.overrides)
    assert DS._PROBES[key][2] is False
    assert DS._PROBES[next(k for k in DS._PROBES if k[1] == ())][2] is True


def test_override_paths():
    assert override_paths("plant: {arms: 3, friction: {viscous: [0.1]}}\nseed: 2") >= {"plant", "plant.arms", "seed"}
    assert "plant.friction" in override_paths("plant: {friction: {}}")
    assert override_paths("") == set()
    with pytest.raises(ScenarioError):
        override_paths("plant: {armz: 3}")


def test_a_bad_run_value_is_still_refused():
    spec = DS.RunSpec(seed=10, duration=3.0, fault=("FSJF", 1, 3.5))  # onset after the end of the run
    with pytest.raises(ScenarioError, match="onset"):
        spec.scenario()


class _Plant:
    """The bits of a MultibodyPlant plant_divergence reads: its state [q; v] (here q = stacked angles)."""

    def __init__(self, x):
        self.x = np.asarray(x, dtype=float)

    def num_positions(self):
        return len(self.x) // 2

    def GetMyContextFromRoot(self, root):
        return root

    def get_state_output_port(self):
        return SimpleNamespace(Eval=lambda context: self.x.copy())


def _built(x, geometry):
    cp = SimpleNamespace(plant=_Plant(x), position_indices=np.arange(len(x) // 2), geometry=geometry)
    return SimpleNamespace(cooperative=cp)


def test_divergence_check_catches_each_case():
    g = joint_limits(PlantConfig()).geometry
    q = cooperative_inverse_kinematics(np.array([0.01, -0.02, 0.1]), g)
    v = np.full(6, 0.5)

    def why(q, v):
        return plant_divergence(_built(np.concatenate([q, v]), g), None)

    assert why(q, v) is None
    for bad in (np.nan, np.inf, -np.inf):
        for k in (0, 7):
            x = np.concatenate([q, v])
            x[k] = bad
            assert plant_divergence(_built(x, g), None) == "non-finite plant state"
    for speed, diverged in (
        (DIVERGENCE_JOINT_SPEED * 1.01, True),
        (-DIVERGENCE_JOINT_SPEED * 1.01, True),
        (DIVERGENCE_JOINT_SPEED * 0.99, False),
    ):
        vv = v.copy()
        vv[4] = speed
        assert (why(q, vv) == f"joint speed above {DIVERGENCE_JOINT_SPEED} rad/s") is diverged
    # arm 2's first joint turned: its end effector leaves the grasp by about (distance to the base) x angle
    for dq, diverged in ((0.03, True), (0.001, False)):
        qq = q.copy()
        qq[3] += dq
        err = loop_closure_errors(qq, g).max()
        assert bool(err > DIVERGENCE_LOOP_ERROR) is diverged
        assert (why(qq, v) == f"loop-closure error above {DIVERGENCE_LOOP_ERROR} m") is diverged


def test_loop_closure_errors_match_the_pose_composition():
    """The float form against eq 4 and the grasp offset composed with numpy."""
    for arms in (2, 3):
        g = joint_limits(PlantConfig(arms=arms)).geometry
        rng = np.random.default_rng(arms)
        for _ in range(200):
            q = rng.normal(size=3 * arms)
            qs = q.reshape(arms, 3)
            x_o = load_pose_from_arm(qs[0], g.bases[0], g.grasps[0], g.link_lengths)
            want = [
                np.linalg.norm(
                    arm_forward_kinematics(qs[i], g.bases[i], g.link_lengths)[:2]
                    - end_effector_pose_from_load(x_o, g.grasps[i])[:2]
                )
                for i in range(1, arms)
            ]
            np.testing.assert_allclose(loop_closure_errors(q, g), want, rtol=0, atol=1e-15)
    assert np.isnan(loop_closure_errors(np.full(6, np.nan), joint_limits(PlantConfig()).geometry)).all()
