"""The one summary builder for simulated and hardware runs: what ``truth`` changes."""

import numpy as np

from coopft_drake.scenario import default_scenario
from coopft_drake.simulation.summary import fault_fields


def _data(detection_time: float) -> dict:
    """An FDI state with one JPF declared on arm 1 joint 2 at ``detection_time``, and a load that stays put."""
    n = 3 * default_scenario().plant.arms
    sensor = np.full(2 * n, np.inf)
    sensor[1] = detection_time
    t = np.linspace(0.0, 5.0, 11)
    still = np.zeros((11, 3))
    return {"sensor_fault_times": sensor, "true_time": t, "load_pose_true": still, "load_pose_desired": still}


def test_the_plant_truth_judges_the_fault_fields():
    s = default_scenario()  # an FSJF at its onset
    onset = min(f.onset for f in s.faults)
    judged = fault_fields(s, _data(onset - 0.5))
    assert judged["faults_injected"] and judged["false_alarm"] is True  # declared before the first onset
    assert judged["isolated_correctly"] is False and judged["max_stray"] is not None


def test_without_the_truth_nothing_is_judged_but_this_sides_decisions_are_listed():
    s = default_scenario()
    onset = min(f.onset for f in s.faults)
    hw = fault_fields(s, _data(onset - 0.5), truth=False)
    assert hw["faults_injected"] == [] and hw["false_alarm"] is False
    assert hw["first_detection_delay"] is None and hw["isolated_correctly"] is None and hw["max_stray"] is None
    assert [(d["kind"], d["arm"], d["joint"]) for d in hw["detections"]] == [("JPF", 1, 2)]
    assert [r["strategy"] for r in hw["reconfigurations"]] == ["estimated_reading"]
    assert list(hw) == list(fault_fields(s, _data(onset - 0.5)))  # the same fields, in the same order


def test_time_to_confirmed_isolation_is_the_first_switch_after_an_active_test():
    from coopft_drake.simulation.summary import active_test_fields

    s = default_scenario()  # FSJF arm 1 joint 1 at 1 s
    data = _data(np.inf) | {"time": np.linspace(0.0, 5.0, 101)}
    out = fault_fields(s, data)
    assert out["time_to_confirmed_isolation"] is None and out["confirmed_isolation"] is None
    assert out["active_test"] is None
    rc = [
        {"time": 1.4, "event": "brake"},
        {"time": 1.7, "event": "test", "outcome": "confirmed"},
        {"time": 1.7, "event": "passive", "fault": "FSJF arm 1 joint 1"},
    ]
    test = active_test_fields(rc, data)
    assert (test["start"], test["end"], test["outcome"]) == (1.4, 1.7, "confirmed")
    assert test["test_motion"] == {"position": 0.0, "orientation": 0.0}
