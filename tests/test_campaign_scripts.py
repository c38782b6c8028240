"""The held-out campaign scripts (actuator_campaign, sensor_campaign): counting, failures, end to end."""

import json
import os

import pytest

from coopft_drake.evaluation import actuator_campaign as A
from coopft_drake.evaluation import sensor_campaign as S
from coopft_drake.evaluation.common import run_records


def _act(fault, detections, diverged=False):
    return {"fault": fault, "detections": detections, "diverged": diverged}


def test_actuator_table_counts_like_table1():
    d = lambda t, kind, arm, joint: {"time": t, "kind": kind, "arm": arm, "joint": joint}  # noqa: E731
    records = [
        _act(["FSJF", 0, 1.0], [d(1.3, "FSJF", 1, 1)]),  # isolated, delay 0.3
        _act(["FSJF", 4, 1.0], [d(0.5, "LJF", 2, 2), d(1.2, "LJF", 2, 2)]),  # before onset + wrong kind
        _act(["LJF", 2, 1.0], []),  # not detected
        _act(["LJF", 5, 1.0], [d(1.5, "LJF", 2, 3)], diverged=True),  # isolated, delay 0.5
        _act(None, []),
        _act(None, [d(2.0, "FSJF", 1, 2)]),  # false alarm
    ]
    t = A.table(records)
    assert (t["faulty_runs"], t["fault_free_runs"]) == (4, 2)
    assert t["detection_rate"] == 0.75 and t["isolation_rate"] == 0.5 and t["false_alarm_rate"] == 0.5
    assert t["declarations_before_onset"] == 1 and t["diverged"] == 1 and t["failed_runs"] == 0
    assert t["mtd"] == pytest.approx((0.3 + 0.2 + 0.5) / 3)
    assert t["confusion_kind"] == {"FSJF->FSJF": 1, "FSJF->LJF": 1, "LJF->LJF": 1}
    assert t["by_kind"]["FSJF"] == {"runs": 2, "detected": 2, "isolated": 1, "mtd": pytest.approx(0.25)}
    assert t["by_kind"]["LJF"]["detected"] == 1
    only_faulty = A.table(records[:4])
    assert only_faulty["false_alarm_rate"] is None  # no fault-free runs: no rate (not a misleading 0)


def _die(job):
    if job == "crash":
        os._exit(3)  # the process dies as a crashing simulation would take it down
    return {"job": job}


def test_a_run_whose_process_dies_becomes_a_failed_record():
    records, _ = run_records(_die, ["a", "crash", "b"], workers=2, failed=lambda job, msg: {"job": job, "error": msg})
    assert [r["job"] for r in records] == ["a", "crash", "b"]
    assert records[1]["error"] and "error" not in records[0]
    with pytest.raises(RuntimeError, match="could not finish"):
        run_records(_die, ["crash"], workers=2)


def test_two_dying_runs_among_good_ones_fail_alone():
    jobs = ["a", "crash", "b", "c", "crash", "d", "e"]
    records, _ = run_records(_die, jobs, workers=3, failed=lambda job, msg: {"job": job, "error": msg})
    assert [r["job"] for r in records] == jobs
    assert [bool(r.get("error")) for r in records] == [job == "crash" for job in jobs]


def test_actuator_campaign_end_to_end(tmp_path, capsys):
    out = tmp_path / "act"
    A.main(
        ["--per-class", "1", "--fault-free", "1", "--kinds", "FSJF", "--duration", "2.0", "--workers", "1", "--out", str(out)]
    )
    table = json.loads((out / "table.json").read_text())
    records = json.loads((out / "records.json").read_text())
    assert table["faulty_runs"] == 6 and table["fault_free_runs"] == 1 and len(records) == 7
    assert table["failed_runs"] == 0 and table["false_alarm_rate"] == 0.0
    assert table["detection_rate"] >= 5 / 6  # the shipped model detects FSJF (99 % on the 360 held-out runs)


def test_sensor_campaign_end_to_end_on_two_processes(tmp_path, capsys):
    out = tmp_path / "sens"
    S.main(["--faulty", "2", "--fault-free", "1", "--workers", "2", "--out", str(out)])
    table = json.loads((out / "table.json").read_text())
    assert (table["faulty_runs"], table["fault_free_runs"], table["failed_runs"]) == (2, 1, 0)
    assert table["false_alarm_rate"] == 0.0
    assert set(table["by_kind_mode"]) == {"JPF/bias", "JVF/bias"}
    # run 0: a 0.3 rad JPF, far above the calibrated noise: found; run 1: a 0.065 rad/s JVF, too small for
    # the closure to isolate, found by the velocity increment test (T x 0.065 rad is 9 times the encoder
    # filter's band) in its second faulty tick
    modes = table["by_kind_mode"]
    assert (modes["JPF/bias"]["isolated"], modes["JVF/bias"]["isolated"], table["detection_rate"]) == (1, 1, 1.0)
    assert 0.05 - 1e-9 < modes["JVF/bias"]["mtd"] <= 0.1 + 1e-9
