"""Several faults per run: the multi protocol's runs and counting, known joint faults, and the joint-fault
detectors held while brakes grip."""

import dataclasses

import numpy as np
import pytest
from conftest import validation_multi_scenario
from pydrake.systems.analysis import Simulator
from test_neural_fdi import _tiny_model

from coopft_drake.evaluation import multi_counting as MC
from coopft_drake.evaluation.table1_report import make_table, table_md
from coopft_drake.evaluation.table1_specs import MULTI_DURATION, MULTI_GAP, PROTOCOLS, set_specs, spec_fields
from coopft_drake.fdi.neural import BRAKE_SETTLE_TICKS, NeuralFDI
from coopft_drake.scenario import ScenarioError, joint_fault_limit, load_scenario
from coopft_drake.simulation.run import simulate
from coopft_drake.supervisor.records import StopReason


def test_multi_runs_pair_two_faults_on_distinct_joints_in_random_order():
    specs = set_specs(1, "multi", 3, 2, seed=5, duration=3.0, split="validation")
    assert len(specs) == 3 * 6 * len(PROTOCOLS["multi"]) + 2
    orders = set()
    for sp in specs[:-2]:
        f = spec_fields(sp)["faults"]
        assert len(f) == 2 and sp.duration >= MULTI_DURATION
        (a, b) = f
        assert (a["arm"], a["joint"]) != (b["arm"], b["joint"])
        assert MULTI_GAP[0] - 1e-9 <= b["onset"] - a["onset"] <= MULTI_GAP[1] + 1e-9
        classes = ["joint" if x["kind"] in ("FSJF", "LJF") else "sensor" for x in f]
        if classes == ["joint", "joint"]:
            assert a["arm"] != b["arm"]  # joint + joint: different arms
        orders.add(tuple(classes))
        load_scenario(overrides=[__import__("json").dumps({"faults": f, "duration": sp.duration})])  # valid
    assert {("joint", "sensor"), ("sensor", "joint")} <= orders  # both orders occur
    assert all(spec_fields(sp)["faults"] == [] for sp in specs[-2:])
    again = set_specs(1, "multi", 3, 2, seed=5, duration=3.0, split="validation")
    assert [spec_fields(s) for s in again] == [spec_fields(s) for s in specs]  # a pure function


def _record(faults, detections, reconfigurations=(), error=(0.001, 0.001)):
    return {
        "set": 1,
        "fault": faults[0] if faults else None,
        "faults": faults,
        "detections": [dict(zip(("time", "kind", "arm", "joint"), d, strict=True)) for d in detections],
        "reconfigurations": [dict(zip(("time", "event", "controller"), r, strict=True)) for r in reconfigurations],
        "final_load_error": {"position": error[0], "orientation": error[1]},
        "diverged": False,
        "completed": True,
        "error": None,
    }


F1 = {"kind": "FSJF", "arm": 1, "joint": 1, "onset": 1.0}
F2 = {"kind": "JPF", "arm": 2, "joint": 3, "onset": 2.0}


def test_rank_counting_follows_the_documented_rules():
    ok = _record([F1, F2], [(1.3, "FSJF", 1, 1), (2.05, "JPF", 2, 3)], [(1.35, "passive", "passive")])
    assert MC.rank_outcome(ok, 0) == {
        "detected": True,
        "isolated": True,
        "delay": pytest.approx(0.3),
        "confirmed": False,  # no reconfiguration in this record answers a fault
        "confirmed_delay": None,
    }
    assert MC.rank_outcome(ok, 1)["detected"] and MC.rank_outcome(ok, 1)["delay"] == pytest.approx(0.05)
    assert MC.spurious_after_first_reconfiguration(ok) == 0
    # the second fault missed, a working joint declared instead after the switch: spurious
    bad = _record([F1, F2], [(1.3, "FSJF", 1, 1), (1.9, "LJF", 2, 2)], [(1.35, "passive", "passive")])
    assert MC.rank_outcome(bad, 1) == {
        "detected": False,
        "isolated": False,
        "delay": None,
        "confirmed": False,
        "confirmed_delay": None,
    }
    assert MC.spurious_after_first_reconfiguration(bad) == 1
    # isolated means: the first declaration after the onset naming no earlier fault names it
    late = _record([F1, F2], [(1.3, "FSJF", 1, 1), (2.1, "JVF", 1, 2), (2.2, "JPF", 2, 3)], [(1.35, "passive", "passive")])
    assert MC.rank_outcome(late, 1)["detected"] and not MC.rank_outcome(late, 1)["isolated"]
    assert MC.task_feasible([F1, F2]) and not MC.task_feasible([dict(F1, kind="LJF"), dict(F1, kind="LJF", joint=2)])


def _answer(t, fault, event="passive"):
    return {"time": t, "event": event, "controller": event, "fault": fault}


def test_a_hypothesis_an_active_test_corrects_is_a_spurious_declaration_but_no_spurious_reconfiguration():
    f2 = {"kind": "LJF", "arm": 2, "joint": 3, "onset": 2.0}
    r = _record([F1, f2], [(1.3, "FSJF", 1, 1), (2.2, "FSJF", 2, 3), (2.4, "LJF", 2, 3)])
    r["reconfigurations"] = [
        {"time": 1.3, "event": "brake", "controller": "braking"},
        _answer(1.45, "FSJF arm 1 joint 1"),
        {"time": 2.25, "event": "brake", "controller": "braking"},
        {
            "time": 2.4,
            "event": "test",
            "controller": "testing",
            "outcome": "kind corrected",
            "fault_found": "LJF arm 2 joint 3",
        },
        _answer(2.4, "LJF arm 2 joint 3", "locked"),
    ]
    second = MC.rank_outcome(r, 1)
    assert second["detected"] and not second["isolated"]  # the FDI's first hypothesis had the wrong kind
    assert second["confirmed"] and second["confirmed_delay"] == pytest.approx(0.4)
    assert MC.rank_outcome(r, 0)["confirmed"] and MC.rank_outcome(r, 0)["confirmed_delay"] == pytest.approx(0.45)
    assert MC.spurious_after_first_reconfiguration(r) == 1 and MC.spurious_reconfigurations(r) == 0
    # the supervisor acting on a working joint is a spurious reconfiguration; the earlier fault's answer is not
    r["reconfigurations"].append(_answer(3.0, "FSJF arm 1 joint 2"))
    assert MC.spurious_reconfigurations(r) == 1
    # a first answer at a wrong joint of the second fault's arm is no confirmed isolation, a later right one neither
    r["reconfigurations"][4] = _answer(2.4, "LJF arm 2 joint 2", "locked")
    r["reconfigurations"].append(_answer(3.5, "LJF arm 2 joint 3", "locked"))
    assert not MC.rank_outcome(r, 1)["confirmed"] and MC.rank_outcome(r, 1)["confirmed_delay"] is None
    # the answers to two faults at one tick, in either order: each fault's own answer decides it
    both = _record([F1, F2], [(2.1, "FSJF", 1, 1), (2.1, "JPF", 2, 3)])
    both["reconfigurations"] = [_answer(2.1, "JPF arm 2 joint 3", None), _answer(2.1, "FSJF arm 1 joint 1")]
    assert MC.rank_outcome(both, 0)["confirmed"] and MC.rank_outcome(both, 1)["confirmed"]
    # an answer naming the second fault before its onset is a wrong answer to the first
    early = _record([F1, F2], [(1.2, "JPF", 2, 3), (1.5, "FSJF", 1, 1)])
    early["reconfigurations"] = [_answer(1.2, "JPF arm 2 joint 3", None), _answer(1.5, "FSJF arm 1 joint 1")]
    assert not MC.rank_outcome(early, 0)["confirmed"]
    m = make_table([r], "multi", {})["sets"][0]["multi"]
    assert m["spurious_reconfiguration_runs"] == 1 and m["by_rank"]["first"]["isolated_confirmed"] == 1
    assert m["by_rank"]["second"]["isolation_rate_confirmed"] == 0.0
    assert m["by_rank"]["first"]["mean_time_to_confirmed_isolation"] == pytest.approx(0.45)


def test_the_multi_table_reports_per_rank_and_after_the_first_reconfiguration():
    recs = [
        _record([F1, F2], [(1.3, "FSJF", 1, 1), (2.05, "JPF", 2, 3)], [(1.35, "passive", "passive")]),
        _record(
            [F1, F2], [(1.3, "FSJF", 1, 1), (1.9, "LJF", 2, 2)], [(1.35, "passive", "passive"), (2.5, "stopped", "stopped")]
        ),
        _record([], []),
    ]
    t = make_table(recs, "multi", {})
    m = t["sets"][0]["multi"]
    assert m["runs"] == 2 and m["by_rank"]["second"]["detected"] == 1 and m["by_rank"]["first"]["isolation_rate"] == 1.0
    assert m["spurious_runs"] == 1 and m["safe_stops"] == 1 and m["completed_feasible"] == 1 and m["feasible_runs"] == 2
    assert set(m["by_pair"]) == {"joint+sensor"}
    assert "per fault rank" in table_md(t)


def test_known_joint_faults_are_validated_and_reconfigure_at_the_start():
    with pytest.raises(ScenarioError, match=r"fdi.known_joint_faults\[1\]"):
        load_scenario(overrides=["fdi: {known_joint_faults: [{kind: FSJF, arm: 1, joint: 1}, {kind: LJF, arm: 1, joint: 1}]}"])
    with pytest.raises(ScenarioError, match=r"fdi.known_joint_faults\[0\].kind"):
        load_scenario(overrides=["fdi: {known_joint_faults: [{kind: JPF, arm: 1, joint: 1}]}"])
    s = load_scenario(
        overrides=[
            "duration: 1.0",
            "faults: [{kind: LJF, arm: 2, joint: 1, onset: 0.0}]",
            "fdi: {detector: none, known_joint_faults: [{kind: LJF, arm: 2, joint: 1}]}",
        ]
    )
    summary = simulate(s, progress=False).summary
    assert summary["reconfigurations"][0]["time"] == 0.0 and summary["reconfigurations"][0]["event"] == "locked"
    assert summary["completed"] and not summary["diverged"]


def test_one_joint_fault_per_arm_by_default_with_a_per_mode_model():
    """null: one per arm when the model carries per-mode MLPs (the shipped default two-arm models), else
    one per run (the shipped three-arm model, the momentum baseline); the paper method: one per run."""
    from coopft_drake.simulation.controller_side import make_momentum_fdi, make_neural_fdi

    assert joint_fault_limit(load_scenario().fdi, 2, model_modes=True) == 2
    assert joint_fault_limit(load_scenario().fdi, 2) == 1
    assert joint_fault_limit(load_scenario(overrides=["plant: {arms: 3}"]).fdi, 3, model_modes=True) == 3
    assert joint_fault_limit(load_scenario(overrides=["fdi: {max_joint_faults: 1}"]).fdi, 2, model_modes=True) == 1
    assert joint_fault_limit(load_scenario(overrides=["plant: {arms: 3}", "fdi: {max_joint_faults: 2}"]).fdi, 3) == 2
    assert make_neural_fdi(load_scenario())._max_faults == 2
    assert make_neural_fdi(load_scenario(overrides=["plant: {profile: realistic}"]))._max_faults == 2
    assert make_neural_fdi(load_scenario(overrides=["plant: {arms: 3}"]))._max_faults == 1  # no per-mode MLPs
    assert make_neural_fdi(load_scenario(overrides=["fdi: {method: paper}"]))._max_faults == 1
    from pydrake.systems.framework import DiagramBuilder

    from coopft_drake.plant.cooperative import add_cooperative_plant

    cp = add_cooperative_plant(DiagramBuilder(), load_scenario().plant)
    assert make_momentum_fdi(load_scenario(), cp)._max_faults == 1
    assert joint_fault_limit(load_scenario(overrides=["fdi: {method: paper}"]).fdi, 2) == 1
    spec = set_specs(1, "multi", 1, 1, seed=0, duration=3.0, split="validation")[0]
    assert joint_fault_limit(spec.scenario().fdi, 2) == 2
    late = set_specs(1, "multi", 1, 1, seed=0, duration=3.0, split="validation", overrides=("fdi: {max_joint_faults: 1}",))[0]
    assert joint_fault_limit(late.scenario().fdi, 2) == 1  # the campaign's own --set still wins


def test_no_joint_fault_is_declared_while_a_brake_grips():
    """A classifier that always votes a fault declares nothing while brakes are commanded, nor for
    BRAKE_SETTLE_TICKS after; then it declares after d samples."""
    model = _tiny_model()
    model.rbfn.W[:] = 0.0
    model.rbfn.W[-1, 4] = 1.0  # class 4 always wins
    fdi = NeuralFDI(model, 0.05, consecutive=4, criterion="joint")
    ctx = fdi.CreateDefaultContext()
    for name in ("joint_position", "wrist_wrench", "joint_torque_commanded"):
        fdi.GetInputPort(name).FixValue(ctx, np.zeros(6))
    fdi.GetInputPort("joint_velocity").FixValue(ctx, np.full(6, 0.1))
    fdi.GetInputPort("joint_brake_commanded").FixValue(ctx, np.ones(6))
    sim = Simulator(fdi, ctx)
    sim.AdvanceTo(0.51)
    assert np.all(np.isnan(fdi.GetOutputPort("joint_faults").Eval(ctx)))
    fdi.GetInputPort("joint_brake_commanded").FixValue(ctx, np.zeros(6))
    release = 0.55  # the first tick without a brake
    alarm = fdi.GetOutputPort("fault_alarm")
    sim.AdvanceTo(release + 0.05 * (BRAKE_SETTLE_TICKS - 1) + 0.01)
    assert alarm.Eval(ctx)[0] == 0.0  # still settling
    sim.AdvanceTo(release + 0.05 * BRAKE_SETTLE_TICKS + 0.01)
    assert alarm.Eval(ctx)[0] == 1.0  # the first vote for a fault: the alarm, before any declaration
    sim.AdvanceTo(release + 0.05 * (BRAKE_SETTLE_TICKS + 2) + 0.01)
    assert np.all(np.isnan(fdi.GetOutputPort("joint_faults").Eval(ctx)))  # settle ticks, then 3 votes
    sim.AdvanceTo(release + 0.05 * (BRAKE_SETTLE_TICKS + 3) + 0.01)
    faults = fdi.GetOutputPort("joint_faults").Eval(ctx)
    assert np.isfinite(faults[4]) and np.isnan(np.delete(faults, 4)).all()
    assert alarm.Eval(ctx)[0] == 0.0  # declared: no longer an alarm


def test_a_fault_set_no_law_fits_ends_in_a_logged_safe_stop_with_every_output(tmp_path):
    """Two locked joints on one arm leave no reconfigured law (§5.3 needs at most one per arm): the
    supervisor brakes for good, says why, and the run's outputs are all written."""
    s = load_scenario(
        overrides=[
            "duration: 1.0",
            "faults: [{kind: LJF, arm: 1, joint: 1, onset: 0.0}, {kind: LJF, arm: 1, joint: 2, onset: 0.0}]",
            "fdi: {detector: none, known_joint_faults: [{kind: LJF, arm: 1, joint: 1}, {kind: LJF, arm: 1, joint: 2}]}",
        ]
    )
    summary = simulate(s, out_dir=tmp_path, progress=False).summary
    assert summary["safe_stop"] is not None and "locked" in summary["safe_stop"]["reason"]
    assert summary["completed"] and not summary["diverged"]
    for name in ("summary.json", "log.npz", "log.parquet", "transitions.parquet", "scenario.yaml"):
        assert (tmp_path / name).is_file(), name


def test_a_lock_the_law_pushes_against_holds_torque_and_a_working_joint_does_not():
    """fault_motion.lock_reaction: the shift of a joint's static balance tau - J^T h across an onset.
    The fault-free law moving the load through an LJF at arm 1 joint 2 (no detector, so nothing reacts)
    loads the lock; the other joints, and the same joint in the same run without the fault, stay near the
    wrist sensor's noise."""
    from coopft_drake.evaluation.fault_motion import lock_reaction
    from coopft_drake.plant.cooperative import default_geometry

    def reactions(faults):
        s = load_scenario(overrides=["duration: 1.5", f"faults: {faults}", "fdi: {detector: none}"])
        log = simulate(s, progress=False).log
        return np.array([lock_reaction(log, default_geometry(s.plant), i, 0.5, 0.5) for i in range(6)])

    locked = reactions("[{kind: LJF, arm: 1, joint: 2, onset: 0.5}]")
    free = reactions("[]")
    assert locked[1] > 0.2  # [N m]
    assert locked[1] > 4.0 * max(np.delete(locked, 1).max(), free[1])
    assert free.max() < 0.1


def test_fault_motion_measures_the_joint_motion_a_left_out_fault_would_have_stopped(tmp_path, capsys):
    """evaluation.fault_motion on a small multi campaign: one row per run whose fault of the rank is of the
    kind, with the campaign's own per-rank outcome and the motion of the run without that fault (the
    earlier fault kept); a bad option exits 2."""
    import json

    from coopft_drake.evaluation import fault_motion as FM
    from coopft_drake.evaluation.table1 import evaluate

    out = tmp_path / "multi"
    # seed 1: its 18 runs hold second LJFs and frozen JPF and JVF readings
    evaluate(
        out, sets=(1,), protocol="multi", runs_per_class=1, fault_free=0, duration=3.0, split="validation", seed=1, workers=1
    )
    records = [json.loads(p.read_text())["record"] for p in sorted((out / "runs" / "set1").glob("run*.json"))]
    second_ljf = [r for r in records if r["faults"][1]["kind"] == "LJF"]
    rows = FM.fault_motion(out, "LJF", 1, rank=1, window=3.0)
    assert len(rows) == len(second_ljf) > 0
    for (detected, isolated, motion), r in zip(rows, second_ljf, strict=True):
        o = MC.rank_outcome(r, 1)
        assert (detected, isolated) == (o["detected"], o["isolated"]) and 0.0 <= motion < 1.0
    first_fsjf = [r for r in records if r["faults"][0]["kind"] == "FSJF"]
    assert len(FM.fault_motion(out, "FSJF", 1, rank=0)) == len(first_fsjf)
    frozen = [r for k in (0, 1) for r in records if r["faults"][k]["kind"] == "JVF" and r["faults"][k]["mode"] == "frozen"]
    jvf_rows = FM.fault_motion(out, "JVF", 1, rank=0, window=3.0) + FM.fault_motion(out, "JVF", 1, rank=1, window=3.0)
    assert len(jvf_rows) == len(frozen) > 0  # frozen readings only: the other modes' error is their magnitude
    assert all(0.0 <= m < 10.0 for _, _, m in jvf_rows)
    frozen_jpf = [r for k in (0, 1) for r in records if r["faults"][k]["kind"] == "JPF" and r["faults"][k]["mode"] == "frozen"]
    jpf_rows = FM.fault_motion(out, "JPF", 1, rank=0, window=3.0) + FM.fault_motion(out, "JPF", 1, rank=1, window=3.0)
    assert len(jpf_rows) == len(frozen_jpf) > 0 and all(0.0 <= m < 3.0 for _, _, m in jpf_rows)  # [rad]
    assert [r[1:] for r in FM.fault_motion_by_run(out, "LJF", 1, rank=1, window=3.0)] == rows
    torque = FM.fault_motion(out, "FSJF", 1, rank=0, measure="torque")
    assert len(torque) == len(first_fsjf) and all(0.0 < m < 50.0 for _, _, m in torque)  # [N m], the law's command
    with pytest.raises(ValueError, match="for FSJF"):
        FM.fault_motion(out, "LJF", 1, rank=1, measure="torque")
    reaction = FM.fault_motion(out, "LJF", 1, rank=1, window=0.5, measure="reaction")
    assert [r[:2] for r in reaction] == [r[:2] for r in rows] and all(0.0 <= m < 50.0 for _, _, m in reaction)
    with pytest.raises(ValueError, match="for LJF"):
        FM.fault_motion(out, "FSJF", 1, rank=0, measure="reaction")
    for bad in (["LJF", "--sets", "one"], ["LJF", "--torque"], ["FSJF", "--reaction"], ["LJF", "--torque", "--reaction"]):
        with pytest.raises(SystemExit) as e:
            FM.main([str(out), *bad])
        assert e.value.code == 2
    manifest = out / "campaign.json"  # a campaign made with another model than the one its runs would load now
    manifest.write_text(json.dumps(json.loads(manifest.read_text()) | {"neural_fdi_model_sha256": "0" * 64}))
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        FM.main([str(out), "LJF", "--rank", "second"])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and "not the model the campaign was made with" in err[0]


def test_three_faults_in_one_run_are_handled_in_turn():
    """FSJF arm 1 joint 1, then a JPF on arm 2, then a second free joint on arm 2: the first is declared,
    tested and the passive law takes it; the JPF's reading is estimated under that law; the second free
    joint runs the load off its path before the detector's d samples, the search brakes and finds it, and
    the law takes both. The load still ends at its goal."""
    sc = load_scenario(
        overrides=[
            "{duration: 6.0, trajectory: {goal: [0.03, 0.02, 0.1], duration: 4.0}}",
            "faults: [{kind: FSJF, arm: 1, joint: 1, onset: 1.0},"
            " {kind: JPF, arm: 2, joint: 2, onset: 1.8, mode: bias, magnitude: 0.2},"
            " {kind: FSJF, arm: 2, joint: 3, onset: 2.6}]",
        ]
    )
    s = simulate(sc, progress=False).summary
    assert [(d["kind"], d["arm"], d["joint"]) for d in s["detections"]] == [("FSJF", 1, 1), ("JPF", 2, 2), ("FSJF", 2, 3)]
    rec = [(r.get("event"), r["controller"], r.get("fault")) for r in s["reconfigurations"]]
    assert (None, "passive", "JPF arm 2 joint 2") in rec  # the substitution under the law in force
    assert ("search", "braking", None) in rec and rec[-1] == ("passive", "passive", "FSJF arm 2 joint 3")
    assert s["safe_stop"] is None and not s["diverged"]
    assert s["final_load_error"]["position"] < 5e-3 and s["final_load_error"]["orientation"] < 0.02


def test_a_second_jvf_is_found_by_the_standstill_test_while_the_brakes_hold():
    """Validation set 2 run 15: a JVF (noise) at arm 2 joint 1, then a JVF (bias) at arm 1 joint 1 that the
    closure cannot isolate with the first reading substituted. By default the velocity increment test
    declares it 2 ticks after its onset, with no brake. Without that test (``fdi.velocity_increment: 0``,
    velocity sensors of their own) the open alarm starts a sensor check: the brakes grip, the held
    joint's reading is not zero, and the standstill test declares the JVF before the neural FDI declares
    anything. Without the check too (``fdi.sensor_check: 0``) the neural FDI takes the JVF for an FSJF of
    that joint and the brakes grip for its test: the standstill test then declares the JVF during the
    test, which finds the joint healthy."""
    from coopft_drake.evaluation import table1 as T

    job = next(j for j in T.campaign_runs([2], "multi", 5, 5, 0, 3.0, split="validation") if j.run == 15)
    sc = job.spec.scenario(detector="auto")
    assert [(f.kind, f.arm, f.joint, f.mode) for f in sc.faults] == [("JVF", 2, 1, "noise"), ("JVF", 1, 1, "bias")]
    s = simulate(sc, progress=False).summary
    assert [(d["kind"], d["arm"], d["joint"]) for d in s["detections"]] == [("JVF", 2, 1), ("JVF", 1, 1)]
    assert s["detections"][1]["time"] <= sc.faults[1].onset + 2 * sc.control.period + 1e-9
    assert [r["event"] for r in s["reconfigurations"] if "event" in r] == []
    assert s["safe_stop"] is None and s["final_load_error"]["position"] < 5e-3

    sc = dataclasses.replace(sc, fdi=dataclasses.replace(sc.fdi, velocity_increment=0.0))
    s = simulate(sc, progress=False).summary
    assert [(d["kind"], d["arm"], d["joint"]) for d in s["detections"]] == [("JVF", 2, 1), ("JVF", 1, 1)]
    events = [r["event"] for r in s["reconfigurations"] if "event" in r]
    assert events == ["check", "brake", "release"]
    check = next(r["time"] for r in s["reconfigurations"] if r.get("event") == "check")
    assert check < s["detections"][1]["time"] < check + 0.3
    assert s["safe_stop"] is None and s["final_load_error"]["position"] < 5e-3

    sc = dataclasses.replace(sc, fdi=dataclasses.replace(sc.fdi, sensor_check=0))
    s = simulate(sc, progress=False).summary
    found = [(d["kind"], d["arm"], d["joint"]) for d in s["detections"]]
    assert found == [("JVF", 2, 1), ("FSJF", 1, 1), ("JVF", 1, 1)]
    brake = next(r["time"] for r in s["reconfigurations"] if r.get("event") == "brake")
    test = next(r for r in s["reconfigurations"] if r.get("event") == "test")
    assert brake < s["detections"][2]["time"] < test["time"] and test["outcome"] == "no fault found"
    assert s["safe_stop"] is None and s["final_load_error"]["position"] < 5e-3


def test_a_second_free_joint_past_its_speed_limit_is_searched_for_and_reconfigured():
    """Validation multi (seed 7, 10 runs per class) set 1 run 73: FSJF arm 1 joint 2, then FSJF arm 2
    joint 3, whose wrist swings past its velocity limit 0.14 s after its onset under the passive law,
    before the detector's d samples. The watchdog's search brakes, starts at that joint and finds it
    free; the two-free-joint law takes the load to its goal (before: the watchdog's safe stop)."""
    sc = validation_multi_scenario(1, 73, [("FSJF", 1, 2), ("FSJF", 2, 3)])
    s = simulate(sc, progress=False).summary
    assert [(d["kind"], d["arm"], d["joint"]) for d in s["detections"]] == [("FSJF", 1, 2), ("FSJF", 2, 3)]
    rec = [(r.get("event"), r.get("reason")) for r in s["reconfigurations"]]
    assert ("search", StopReason.SPEED_LIMIT.label) in rec and rec[-1][0] == "passive"
    search = next(r["time"] for r in s["reconfigurations"] if r.get("event") == "search")
    assert search < s["detections"][1]["time"] <= search + 0.5  # the search's own finding
    assert s["safe_stop"] is None and s["final_load_error"]["position"] < 1e-3


def test_a_second_lock_the_classifier_names_on_a_neighbour_is_declared_at_the_still_joint():
    """Validation multi (seed 7, 10 runs per class) set 1 run 166: LJF arm 2 joint 2, then LJF arm 1 joint
    2. Under the first lock's law the classifier votes LJF of arm 1 joint 1, which still moves; joint 2's
    readings have stopped. With ``fdi.lock_arm`` (the default) the declaration is the lock of joint 2, the
    test confirms it and the two-lock law takes the load to its goal; without it the declaration is an FSJF
    of joint 1 that the test has to correct."""
    sc = validation_multi_scenario(1, 166, [("LJF", 2, 2), ("LJF", 1, 2)])
    s = simulate(sc, progress=False).summary
    assert [(d["kind"], d["arm"], d["joint"]) for d in s["detections"]] == [("LJF", 2, 2), ("LJF", 1, 2)]
    assert s["safe_stop"] is None and s["final_load_error"]["position"] < 1e-3
    off = simulate(dataclasses.replace(sc, fdi=dataclasses.replace(sc.fdi, lock_arm=False)), progress=False).summary
    assert [(d["kind"], d["arm"], d["joint"]) for d in off["detections"]][:2] == [("LJF", 2, 2), ("FSJF", 1, 1)]
