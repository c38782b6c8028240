"""Diagram reuse across runs (coopft_drake.simulation.reuse): a run on a reused diagram, after other and
different runs on it, gives the same summary and the same log arrays as the run on a fresh build."""

import dataclasses
import json

import numpy as np
import pytest

from coopft_drake.evaluation import table1_specs as T
from coopft_drake.fdi import dataset as DS
from coopft_drake.scenario import load_scenario
from coopft_drake.simulation.reuse import FRESH_ENV, DiagramCache, process_cache, structure_key
from coopft_drake.simulation.run import simulate

WALL_CLOCK = ("wall_time", "realtime_rate")


def _ideal_runs() -> list:
    """Table 1 runs (neural detector on, supervised): two each of FSJF, LJF, JPF, JVF (the sensor faults
    in every mode, frozen included) and fault-free, plus a run with two faults."""
    runs = T.campaign_runs([1], "all", 1, 2, 0, 3.0, split="validation")
    picked, count = [], {}
    for r in runs:
        kind = r.spec.fault[0] if r.spec.fault else None
        if count.get(kind, 0) < (4 if kind in ("JPF", "JVF") else 2):
            count[kind] = count.get(kind, 0) + 1
            picked.append(r.spec.scenario(detector="auto"))
    multi = T.campaign_runs([1], "multi", 1, 0, 0, T.MULTI_DURATION, split="validation")
    picked.append(multi[0].spec.scenario(detector="auto"))
    # two FSJF runs whose replans depend on the run's nominal plan end (a supervisor keeping the end time
    # of the run it was built for gets them wrong)
    paper = T.campaign_runs([1], "paper", 2, 0, 0, 3.0, split="validation")
    picked += [paper[k].spec.scenario(detector="auto") for k in (2, 3)]
    # other load masses and model errors, in the same diagrams (sets 2 and 3)
    for set_id in (2, 3):
        other = T.campaign_runs([set_id], "paper", 1, 0, 0, 3.0, split="validation")
        picked += [other[k].spec.scenario(detector="auto") for k in (0, 7)]
    return picked


def _realistic_runs() -> list:
    """Realistic-profile runs sharing one structure: three of one seed (one drawn plant and start pose; an
    FSJF each) with different faults and plans, the fault-free one, and two runs of other seeds (other
    plants, other start poses; an FSJF and an LJF)."""
    overrides = T.run_overrides("realistic")
    a = DS.RunSpec(2**51 + 11, 3.0, 0.45, 0.1, 2, ("FSJF", 1, 0.8), overrides=overrides).scenario(detector="auto")
    b = load_scenario(
        overrides=[
            json.dumps({"trajectory": {"goal": [0.02, -0.01, 0.05], "duration": 2.5}}),
            "faults: [{kind: FSJF, arm: 2, joint: 3, onset: 1.1}]",
        ]
    )
    b = dataclasses.replace(a, trajectory=b.trajectory, faults=b.faults)
    c = dataclasses.replace(a, faults=[dataclasses.replace(a.faults[0], onset=2.5)])
    d = DS.RunSpec(2**51 + 12, 3.0, 0.45, 0.1, 2, ("FSJF", 4, 1.0), overrides=overrides).scenario(detector="auto")
    e = DS.RunSpec(2**51 + 13, 3.0, 0.45, 0.1, 2, ("LJF", 1, 0.9), overrides=overrides).scenario(detector="auto")
    assert d.plant.load_initial_pose != a.plant.load_initial_pose
    return [a, b, c, dataclasses.replace(a, faults=[]), d, e]


def _strip(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in WALL_CLOCK}


def _assert_same(fresh, reused) -> None:
    assert _strip(reused.summary) == _strip(fresh.summary)
    assert reused.log.keys() == fresh.log.keys()
    for k, v in fresh.log.items():
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(reused.log[k], v, err_msg=k)


@pytest.mark.parametrize("runs", [_ideal_runs, _realistic_runs], ids=["ideal", "realistic"])
def test_a_run_on_a_reused_diagram_equals_its_fresh_build(runs):
    scenarios = runs()
    assert len({structure_key(s) for s in scenarios}) < len(scenarios)  # they share diagrams
    fresh = [simulate(s, progress=False) for s in scenarios]
    cache = DiagramCache()
    for s in scenarios:  # every diagram has run the others first
        simulate(s, progress=False, reuse=cache)
    reused = [simulate(s, progress=False, reuse=cache) for s in reversed(scenarios)][::-1]
    assert cache.builds == len({structure_key(s) for s in scenarios})
    assert cache.hits == 2 * len(scenarios) - cache.builds
    for a, b in zip(fresh, reused, strict=True):
        _assert_same(a, b)
    assert len({json.dumps(_strip(r.summary), sort_keys=True, default=str) for r in fresh}) == len(fresh)


def test_the_ideal_runs_decide_what_they_should():
    """The reused runs are real runs: the joint faults are declared, the fault-free one is quiet."""
    scenarios = _ideal_runs()
    cache = DiagramCache()
    for s in scenarios:
        summary = simulate(s, progress=False, reuse=cache).summary
        if not s.faults:
            assert not summary["detections"]
        elif s.faults[0].kind in ("FSJF", "LJF") and len(s.faults) == 1:
            assert summary["detections"], s.faults


def test_a_scenario_of_another_structure_gets_another_diagram():
    base = _ideal_runs()[0]
    cache = DiagramCache()
    first = cache.diagram_for(base)
    other_fault = dataclasses.replace(base.faults[0], joint=base.faults[0].joint % 3 + 1, onset=1.234)
    same = dataclasses.replace(base, seed=base.seed + 1, faults=[other_fault], duration=2.0)
    assert cache.diagram_for(same) is first
    # the load mass and the model error are per run
    lighter = dataclasses.replace(base, plant=dataclasses.replace(base.plant, load_mass=0.025))
    assert cache.diagram_for(lighter) is first
    other_error = dataclasses.replace(base, control=dataclasses.replace(base.control, model_error=-base.control.model_error))
    assert cache.diagram_for(other_error) is first
    others = [
        load_scenario(overrides=["plant: {arms: 3}"]),
        dataclasses.replace(base, fdi=dataclasses.replace(base.fdi, detector="none")),
        dataclasses.replace(base, fdi=dataclasses.replace(base.fdi, detector="momentum")),
        dataclasses.replace(base, reconfiguration="none"),
        dataclasses.replace(base, faults=[]),  # no FSJF: no per-step update of the fault injector
        load_scenario(overrides=["plant: {profile: realistic}"]),
    ]
    diagrams = [cache.diagram_for(s) for s in others]
    assert len({id(d) for d in [first, *diagrams]}) == len(others) + 1
    assert len({structure_key(s) for s in [base, *others]}) == len(others) + 1
    # the realistic profile draws its plant from the seed: another seed, another plant in the same diagram
    realistic = others[-1]
    assert structure_key(dataclasses.replace(realistic, seed=realistic.seed + 1)) == structure_key(realistic)
    assert cache.diagram_for(dataclasses.replace(realistic, seed=realistic.seed + 1)) is diagrams[-1]
    assert cache.builds == len(others) + 1 and cache.hits == 4


def test_the_cache_keeps_at_most_its_size():
    cache = DiagramCache(size=2)
    scenarios = [load_scenario(overrides=[f"control: {{squeeze_force: {f}}}"]) for f in (1.0, 2.0, 3.0)]
    for s in scenarios:
        cache.diagram_for(s)
    assert len(cache) == 2
    cache.diagram_for(scenarios[0])  # dropped first, so built again
    assert cache.builds == 4


def test_the_fresh_switch_turns_the_process_cache_off(monkeypatch):
    monkeypatch.setenv(FRESH_ENV, "1")
    assert process_cache() is None
    monkeypatch.delenv(FRESH_ENV)
    assert process_cache() is process_cache() is not None


def test_a_fault_system_built_without_its_updates_refuses_a_fault_that_needs_them():
    from coopft_drake.faults.channels import SensorFaultChannel
    from coopft_drake.faults.injector import FaultInjector
    from coopft_drake.faults.schedule import ScheduledFault
    from coopft_drake.plant.brakes import JointBrakes

    with pytest.raises(ValueError, match="FSJF"):
        FaultInjector([ScheduledFault("FSJF", 1, 0.5)], 6, step=None)
    brakes = JointBrakes([ScheduledFault("LJF", 1, 0.0)], 6, 0.05, 0.0, step=None)  # from the start: fine
    with pytest.raises(ValueError, match="LJF"):
        brakes.set_locks(brakes.CreateDefaultContext(), [ScheduledFault("LJF", 1, 0.5)])
    channel = SensorFaultChannel([], "JPF", 6, 0.05, latch_period=None)
    with pytest.raises(ValueError, match="frozen"):
        channel.set_run(channel.CreateDefaultContext(), [ScheduledFault("JPF", 1, 0.5, mode="frozen")], 0)


def test_a_default_context_already_holds_the_scenario_it_was_built_for():
    """A user's plain Simulator (no set_run) gets the scenario's plant: every numeric parameter, the
    discrete and continuous state of a realistic diagram's default context equal what set_run writes for
    the scenario it was built for (the link inertias to rounding: the SDF parser's composition differs)."""
    from coopft_drake.simulation.diagram import build_diagram

    s = _realistic_runs()[4]
    built = build_diagram(s)
    default, written = built.diagram.CreateDefaultContext(), built.diagram.CreateDefaultContext()
    built.set_run(written, s)
    checked = 0
    for system in built.diagram.GetSystems():
        for name, sub in (
            ((system.get_name(), system),)
            if not hasattr(system, "GetSystems")
            else [(f"{system.get_name()}/{x.get_name()}", x) for x in system.GetSystems()]
        ):
            a, b = sub.GetMyContextFromRoot(default), sub.GetMyContextFromRoot(written)
            for k in range(a.num_numeric_parameter_groups()):
                np.testing.assert_allclose(
                    a.get_numeric_parameter(k).value(),
                    b.get_numeric_parameter(k).value(),
                    rtol=1e-12,
                    atol=1e-15,
                    err_msg=name,
                )
                checked += 1
            if a.num_discrete_state_groups():
                for k in range(a.num_discrete_state_groups()):
                    np.testing.assert_array_equal(
                        a.get_discrete_state(k).value(), b.get_discrete_state(k).value(), err_msg=name
                    )
            np.testing.assert_allclose(
                a.get_continuous_state_vector().CopyToVector(), b.get_continuous_state_vector().CopyToVector(), err_msg=name
            )
    assert checked > 50
    plant = built.cooperative.plant
    pa, pb = plant.GetMyContextFromRoot(default), plant.GetMyContextFromRoot(written)
    for body in [b for bodies in built.cooperative.link_bodies for b in bodies] + [built.cooperative.load_body]:
        np.testing.assert_allclose(
            body.CalcSpatialInertiaInBodyFrame(pa).CopyToFullMatrix6(),
            body.CalcSpatialInertiaInBodyFrame(pb).CopyToFullMatrix6(),
            atol=1e-15,
        )
    np.testing.assert_array_equal(plant.GetPositions(pa), plant.GetPositions(pb))
    controller = built.side.controller
    ga, gb = (
        controller.design(controller.GetMyContextFromRoot(default)),
        controller.design(controller.GetMyContextFromRoot(written)),
    )
    for field in ("kp", "kv", "kf", "squeeze_force", "integral_limit"):
        np.testing.assert_allclose(getattr(ga[0], field), getattr(gb[0], field), rtol=1e-12, err_msg=field)
    assert ga[1] == gb[1]


def test_after_a_run_the_cached_diagram_holds_its_own_scenario_again():
    """The static friction is a plant value outside the context (a stiction actuator's effort limit):
    a run writes its own, and the build's is written back when the run ends."""
    built_for, other = _realistic_runs()[0], _realistic_runs()[4]
    cache = DiagramCache()
    built = cache.diagram_for(built_for)
    simulate(dataclasses.replace(other, duration=0.2), progress=False, reuse=cache)
    cp = built.cooperative
    limits = [a.effort_limit() for a in cp.friction_actuators if a is not None]
    assert limits and np.allclose(limits, cp.realism.static)


def test_set_run_refuses_a_scenario_of_another_structure():
    from coopft_drake.simulation.diagram import build_diagram

    ideal = _ideal_runs()[0]
    built = build_diagram(ideal)
    with pytest.raises(ValueError, match="another structure"):
        built.set_run(built.diagram.CreateDefaultContext(), _realistic_runs()[0])
