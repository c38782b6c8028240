"""Campaign execution without simulations: the local pool's failure handling, and evaluate's bookkeeping
(runs saved as they finish, lost runs reported, the rest continued) with a stand-in engine."""

import os

import pytest

from coopft_drake.evaluation import engines
from coopft_drake.evaluation.table1 import CampaignIncomplete, CampaignRun, evaluate, run_one, spec_fields
from coopft_drake.fdi.dataset import RunSpec


def square(x):
    return x * x


def die_on_two(x):
    if x == 2:
        os._exit(3)  # a worker process that dies (segfault, OOM kill)
    return x


def test_local_pool_yields_every_job():
    got = {k: (r, e) for k, r, e in engines.run_local(square, {"a": 2, "b": 3, "c": 4}, workers=2)}
    assert got == {"a": (4, None), "b": (9, None), "c": (16, None)}


def test_a_dead_worker_is_reported_per_job_not_raised():
    got = {k: (r, e) for k, r, e in engines.run_local(die_on_two, {"a": 1, "b": 2}, workers=1)}
    assert set(got) == {"a", "b"}
    assert got["b"][0] is None and "BrokenProcessPool" in got["b"][1]


def test_a_run_that_raises_is_recorded():
    bad = CampaignRun(1, 0, RunSpec(5, 2.0, 0.45, 0.0, 2, ("XYZ", 0, 1.0)))  # unknown fault kind
    r = run_one(bad)
    assert r["error"].startswith("ScenarioError") and r["detections"] == [] and r["completed"] is False
    assert (r["set"], r["run"], r["seed"]) == (1, 0, 5)


def fake_engine(lose: set):
    def run_local(fn, jobs, workers):
        for key, job in jobs.items():
            if key in lose:
                yield key, None, "BrokenProcessPool: a worker died"
                continue
            fault = spec_fields(job.spec)["fault"]
            dets = [] if fault is None else [{"time": fault["onset"] + 0.3, "kind": fault["kind"], "arm": 1, "joint": 1}]
            yield key, {"set": job.set_id, "run": job.run, **spec_fields(job.spec), "detections": dets, "wall_time": 0.1}, None

    return run_local


def test_lost_runs_are_reported_and_redone_by_the_next_call(tmp_path, monkeypatch):
    kw = {"sets": (1,), "runs_per_class": 1, "fault_free": 1, "duration": 2.0, "workers": 2}
    monkeypatch.setattr(engines, "run_local", fake_engine({"set1-run0004"}))
    with pytest.raises(CampaignIncomplete, match="1 of 13 runs could not be run"):
        evaluate(tmp_path, **kw)
    assert len(list((tmp_path / "runs").rglob("run*.json"))) == 12 and not (tmp_path / "table.json").exists()
    monkeypatch.setattr(engines, "run_local", fake_engine(set()))
    t = evaluate(tmp_path, **kw)
    assert (t["execution"]["runs_run"], t["execution"]["runs_reused"]) == (1, 12)
    s = t["sets"][0]
    assert s["detected"] == 12 and s["isolated"] == 2  # the stand-in always names joint 1 of arm 1
    assert s["mtd"] == pytest.approx(0.3)
