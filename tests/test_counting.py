"""Table 1 counting rules (SPEC §5) on hand-made records: coopft_drake.evaluation.counting."""

import random

import pytest

from coopft_drake.evaluation import counting


def rec(kind=None, arm=1, joint=1, onset=1.0, detections=(), error=None):
    fault = None if kind is None else {"kind": kind, "arm": arm, "joint": joint, "onset": onset}
    dets = [{"time": t, "kind": k, "arm": a, "joint": j} for t, k, a, j in detections]
    return {"fault": fault, "detections": dets, "error": error, "diverged": False}


RECORDS = [
    rec("FSJF", 1, 1, 1.0, [(1.4, "FSJF", 1, 1)]),  # detected, isolated, 0.4 s
    rec("FSJF", 1, 2, 0.5, [(0.7, "FSJF", 1, 3)]),  # detected, wrong joint, 0.2 s
    rec("FSJF", 2, 1, 1.0, [(0.9, "LJF", 2, 1), (1.6, "LJF", 2, 1)]),  # before the onset, then LJF at 0.6 s
    rec("LJF", 1, 1, 1.0, [(1.0 - 1e-12, "LJF", 1, 1)]),  # at the onset (round-off): isolated, 0 s
    rec("LJF", 2, 3, 1.2, []),  # missed
    rec("LJF", 2, 3, 1.2, [], error="RuntimeError: boom"),  # failed run: counts as missed
    rec(None, detections=[(2.0, "JPF", 1, 1)]),  # false alarm
    rec(None),
]


def test_first_declaration_after_onset_and_isolation():
    assert counting.first_after_onset(RECORDS[2])["time"] == 1.6
    assert counting.is_isolated(RECORDS[0]) and not counting.is_isolated(RECORDS[1]) and not counting.is_isolated(RECORDS[2])
    assert counting.is_isolated(RECORDS[3])  # a declaration 1e-12 s before the onset is at the onset
    assert counting.declared_before_onset(RECORDS[2]) and not counting.declared_before_onset(RECORDS[3])
    assert counting.first_after_onset(RECORDS[6]) is None  # fault-free


def test_set_table_rates():
    t = counting.set_table(RECORDS)
    assert (t["faulty_runs"], t["fault_free_runs"]) == (6, 2)
    assert (t["detected"], t["isolated"], t["false_alarms"]) == (4, 2, 1)
    assert t["detection_rate"] == pytest.approx(4 / 6)
    assert t["isolation_rate"] == pytest.approx(2 / 6)
    assert t["false_alarm_rate"] == pytest.approx(0.5)
    assert t["mtd"] == pytest.approx((0.4 + 0.2 + 0.6 + 1e-12) / 4)
    assert t["declarations_before_onset"] == 1
    assert t["failed_runs"] == 1


def test_breakdowns_and_confusion():
    t = counting.set_table(RECORDS)
    assert list(t["by_kind"]) == ["FSJF", "LJF"]
    assert t["by_kind"]["FSJF"]["detected"] == 3 and t["by_kind"]["FSJF"]["isolated"] == 1
    assert t["by_kind"]["LJF"]["detection_rate"] == pytest.approx(1 / 3)
    assert list(t["by_joint"]) == [
        "FSJF arm 1 joint 1",
        "FSJF arm 1 joint 2",
        "FSJF arm 2 joint 1",
        "LJF arm 1 joint 1",
        "LJF arm 2 joint 3",
    ]
    assert t["by_joint"]["LJF arm 2 joint 3"]["faulty_runs"] == 2 and t["by_joint"]["LJF arm 2 joint 3"]["mtd"] is None
    assert t["confusion"] == {"FSJF": {"FSJF": 2, "LJF": 1, "none": 0}, "LJF": {"FSJF": 0, "LJF": 1, "none": 2}}


def test_counts_do_not_depend_on_record_order():
    shuffled = RECORDS[:]
    random.Random(3).shuffle(shuffled)
    assert counting.set_table(shuffled) == counting.set_table(RECORDS)


def test_empty_groups():
    t = counting.set_table([rec(None)])
    assert t["detection_rate"] is None and t["mtd"] is None and t["false_alarm_rate"] == 0.0
    assert t["by_kind"] == {} and t["confusion"] == {}


def test_run_recipes_do_not_tie_model_error_or_mode_to_a_joint():
    """Every (kind, joint) class gets both model-error signs (and, for sensor faults, every mode) equally."""
    from collections import Counter

    from coopft_drake.evaluation.table1 import SENSOR_MODES, set_specs
    from coopft_drake.fdi import dataset as DS

    for specs in (DS.fault_specs(1_000, 4, 0), set_specs(1, "all", 4, 0, 0)):
        by_class = {}
        for sp in specs:
            by_class.setdefault(sp.fault[:2], []).append(sp)
        for (kind, _idx), runs in by_class.items():
            assert Counter(sp.model_error for sp in runs) == {-0.1: 2, 0.1: 2}
            if kind in ("JPF", "JVF"):
                assert sorted(sp.fault_mode for sp in runs) == sorted(SENSOR_MODES)


def test_at_goal_needs_the_final_error_within_tolerance_and_no_safe_stop():
    from coopft_drake.evaluation.counting import at_goal

    ok = {"final_load_error": {"position": 0.004, "orientation": 0.01}, "reconfigurations": [], "diverged": False}
    assert at_goal(ok)
    assert not at_goal(ok | {"final_load_error": {"position": 0.006, "orientation": 0.01}})
    assert not at_goal(ok | {"final_load_error": {"position": 0.001, "orientation": 0.03}})
    assert not at_goal(ok | {"reconfigurations": [{"controller": "stopped"}]})
    assert not at_goal(ok | {"final_load_error": None}) and not at_goal(ok | {"diverged": True})


def _with(record, reconfigurations):
    return record | {"reconfigurations": reconfigurations}


def test_isolation_counted_from_the_confirmed_declaration():
    """The first reconfiguration after the onset that answers a fault: an active test's corrected kind
    counts, the FDI's first declaration does not; a cancelled declaration is no isolation."""
    corrected = _with(
        rec("LJF", 1, 1, 1.0, [(1.3, "FSJF", 1, 1)]),
        [
            {"time": 1.35, "event": "brake", "controller": "braking"},
            {"time": 1.5, "event": "test", "controller": "testing", "outcome": "kind corrected"},
            {"time": 1.5, "event": "locked", "controller": "locked", "fault": "LJF arm 1 joint 1"},
        ],
    )
    assert not counting.is_isolated(corrected) and counting.is_isolated_confirmed(corrected)
    assert counting.confirmed_isolation(corrected) == {"time": 1.5, "kind": "LJF", "arm": 1, "joint": 1}
    assert counting.time_to_confirmed_isolation(corrected) == pytest.approx(0.5)
    passive = _with(
        rec("FSJF", 2, 3, 1.0, [(1.2, "FSJF", 2, 3)]), [{"time": 1.25, "event": "passive", "fault": "FSJF arm 2 joint 3"}]
    )
    cancelled = _with(
        rec(None, detections=[(2.0, "FSJF", 1, 2)]),
        [{"time": 2.05, "event": "brake"}, {"time": 2.5, "event": "test"}, {"time": 2.5, "event": "cancelled"}],
    )
    t = counting.set_table([corrected, passive, cancelled, rec("LJF", 2, 1, 1.0, [])])
    assert (t["isolated"], t["isolated_confirmed"], t["isolation_rate_confirmed"]) == (1, 2, pytest.approx(2 / 3))
    assert t["mean_time_to_confirmed_isolation"] == pytest.approx((0.5 + 0.25) / 2)
    assert (t["false_alarms"], t["false_alarms_cancelled"], t["false_reconfigurations"]) == (1, 1, 0)
    assert t["by_kind"]["LJF"]["isolated_confirmed"] == 1 and t["by_kind"]["LJF"]["mean_time_to_confirmed_isolation"] == 0.5
    assert counting.confirmed_isolation(RECORDS[0]) is None  # no reconfigurations recorded


def test_hedges_and_the_first_brake_are_counted():
    """An alarm's brake is the run's first reaction; alarms in fault-free runs and before the onset are
    counted apart (they are not declarations, so not false alarms)."""
    hedge = [
        {"time": 1.1, "event": "alarm", "controller": "braking"},
        {"time": 1.1, "event": "brake", "controller": "braking"},
        {"time": 1.4, "event": "test", "controller": "testing", "outcome": "found"},
        {"time": 1.4, "event": "passive", "controller": "passive", "fault": "FSJF arm 1 joint 1"},
    ]
    found = _with(rec("FSJF", 1, 1, 1.0, [(1.4, "FSJF", 1, 1)]), hedge)
    early = _with(rec("FSJF", 1, 1, 1.2, [(1.4, "FSJF", 1, 1)]), hedge)  # the alarm came before the onset
    declared = _with(rec("LJF", 2, 1, 1.0, [(1.3, "LJF", 2, 1)]), [{"time": 1.35, "event": "brake"}])
    quiet = _with(
        rec(None), [{"time": 0.8, "event": "alarm"}, {"time": 0.8, "event": "brake"}, {"time": 2.6, "event": "cancelled"}]
    )
    assert counting.time_to_first_brake(found) == pytest.approx(0.1)
    assert counting.time_to_first_brake(early) == 0.0  # the alarm's test was still braking at the onset
    assert counting.time_to_first_brake(quiet) is None
    searched = _with(  # reconfigured before the onset (a known fault), then a search on lost tracking
        rec("FSJF", 2, 2, 2.0, [(2.6, "FSJF", 2, 2)]),
        [
            {"time": 0.0, "event": "passive", "controller": "passive", "fault": "FSJF arm 1 joint 1"},
            {"time": 2.3, "event": "search", "controller": "braking"},
            {"time": 2.3, "event": "brake", "controller": "braking"},
            {"time": 2.6, "event": "test", "controller": "testing", "outcome": "found"},
        ],
    )
    assert counting.time_to_first_brake(searched) == pytest.approx(0.3)
    t = counting.set_table([found, early, declared, quiet, rec(None)])
    assert (t["hedges_fault_free"], t["hedges_before_onset"], t["false_alarms"]) == (1, 1, 0)
    assert t["mean_time_to_first_brake"] == pytest.approx((0.1 + 0.0 + 0.35) / 3)


def test_sensor_checks_are_counted_and_brake_first():
    """A sensor check's brake is the run's first reaction too; checks in fault-free runs and before the
    onset are counted apart (a check declares nothing: no false alarm)."""
    check = [
        {"time": 1.1, "event": "check", "controller": "braking"},
        {"time": 1.1, "event": "brake", "controller": "braking"},
        {"time": 1.3, "controller": "braking", "fault": "JVF arm 1 joint 1"},
        {"time": 1.4, "event": "release", "controller": "fault_free"},
    ]
    answered = _with(rec("JVF", 1, 1, 1.0, [(1.3, "JVF", 1, 1)]), check)
    early = _with(rec("JVF", 1, 1, 1.2, [(1.3, "JVF", 1, 1)]), check)
    quiet = _with(rec(None), check[:2] + check[3:])
    assert counting.time_to_first_brake(answered) == pytest.approx(0.1)
    assert counting.time_to_first_brake(early) == 0.0  # still braked at the onset
    t = counting.set_table([answered, early, quiet, rec(None)])
    assert (t["checks_fault_free"], t["checks_before_onset"], t["false_alarms"], t["hedges_fault_free"]) == (1, 1, 0, 0)
