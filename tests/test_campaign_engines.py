"""Campaign execution without simulations: the local pool's failure handling, evaluate's bookkeeping
(runs saved as they finish, lost runs reported, the rest continued) with a stand-in engine, the run seeds
of the splits, and the protocol options (profile, method, split, model, overrides)."""

import hashlib
import json
import os
import time

import pytest

from coopft_drake.evaluation import engines
from coopft_drake.evaluation import table1 as T
from coopft_drake.evaluation.store import CampaignParamsError
from coopft_drake.evaluation.table1 import CampaignIncomplete, CampaignRun, evaluate, run_one, spec_fields
from coopft_drake.fdi.dataset import RunSpec
from coopft_drake.fdi.neural import default_model_path
from coopft_drake.scenario import ScenarioError, load_scenario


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


def die_on_3_and_6(x):
    if x in (3, 6):
        os._exit(3)
    if x == 8:
        raise ValueError("eight")  # an ordinary exception: reported, the pool survives it
    time.sleep(0.1)  # the good jobs are still running when a neighbour dies
    return x


@pytest.mark.parametrize("workers", [2, 3])
def test_only_the_jobs_whose_process_died_fail(workers):
    """Two deaths among good jobs: the jobs beside them (and the queued ones) are retried and kept."""
    jobs = {f"j{k}": k for k in range(10)}
    got = list(engines.run_local(die_on_3_and_6, jobs, workers=workers))
    assert sorted(k for k, _, _ in got) == sorted(jobs)  # each job exactly once
    by_key = {k: (r, e) for k, r, e in got}
    failed = {k for k, (_, e) in by_key.items() if e is not None}
    assert failed == {"j3", "j6", "j8"}
    assert "BrokenProcessPool" in by_key["j3"][1] and "BrokenProcessPool" in by_key["j6"][1]
    assert by_key["j8"] == (None, "ValueError: eight")
    assert all(by_key[k] == (v, None) for k, v in jobs.items() if k not in failed)


def test_a_run_that_raises_is_recorded():
    bad = CampaignRun(1, 0, RunSpec(5, 2.0, 0.45, 0.0, 2, ("XYZ", 0, 1.0)))  # unknown fault kind
    r = run_one(bad)
    assert r["error"].startswith("ScenarioError") and r["detections"] == [] and r["completed"] is False
    assert (r["set"], r["run"], r["seed"]) == (1, 0, 5)


def fake_engine(lose: set, seen: list | None = None):
    def run_local(fn, jobs, workers):
        for key, job in jobs.items():
            if seen is not None:
                seen.append(job)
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


def _seeds(set_id, seed=0, split="test"):
    return [sp.seed for sp in T.set_specs(set_id, "paper", 1, 1, seed, split=split)]


def test_run_seeds_of_sets_seeds_and_splits():
    s2, s3 = T.set_specs(2, "paper", 1, 1, 0), T.set_specs(3, "paper", 1, 1, 0)
    assert [sp.seed for sp in s2] == [sp.seed for sp in s3]  # sets 2 and 3 share their trajectories
    assert [sp.fault for sp in s2] == [sp.fault for sp in s3]
    assert {sp.load_mass for sp in s2} == {0.025} and {sp.load_mass for sp in s3} == {0.45}
    groups = [_seeds(1), _seeds(2), _seeds(1, 1), _seeds(1, 10**30), _seeds(1, split="validation")]
    everything = [x for g in groups for x in g]
    assert len(set(everything)) == len(everything)  # no two campaigns (seed, split, group) share a run
    for g in groups:
        assert g == list(range(g[0], g[0] + len(g)))  # one block of consecutive seeds
    (v_low, v_high), (t_low, t_high) = T.SPLIT_SEED_RANGES["validation"], T.SPLIT_SEED_RANGES["test"]
    assert 2**40 <= v_low < v_high <= t_low < t_high <= 2**53  # above the training seeds, splits disjoint
    assert all(t_low <= x < t_high for g in groups[:4] for x in g)
    assert all(v_low <= x < v_high for x in groups[4])
    assert all(float(x) == x for x in everything)  # exact in the sensors' float seed parameter
    assert load_scenario(overrides=[f"seed: {max(everything)}"]).seed == max(everything)
    assert T.first_run_seed("test", 0, 1) == 7942277732901857  # the scheme is part of the results: pinned
    with pytest.raises(ValueError, match="seed"):
        T.set_specs(1, "paper", 1, 1, -1)
    with pytest.raises(ValueError, match="split"):
        T.set_specs(1, "paper", 1, 1, 0, split="train")


KW = {"sets": (1,), "runs_per_class": 1, "fault_free": 1, "duration": 2.0, "workers": 2}


def test_protocol_options_reach_every_run_and_the_table(tmp_path, monkeypatch):
    seen = []
    monkeypatch.setattr(engines, "run_local", fake_engine(set(), seen))
    opts = {"profile": "realistic", "split": "validation", "seed": 12345, "overrides": ("fdi: {consecutive: 3}",)}
    t = evaluate(tmp_path, **KW, **opts)
    assert (t["profile"], t["method"], t["split"]) == ("realistic", "default", "validation")
    p = json.loads((tmp_path / "campaign.json").read_text())
    assert (p["profile"], p["method"], p["split"], p["seed"]) == ("realistic", "default", "validation", 12345)
    realistic_model = default_model_path(2, profile="realistic")  # the shipped model of the realistic plant
    assert p["overrides"] == ["fdi: {consecutive: 3}"] and p["neural_fdi_model_sha256"] == T.model_fingerprint(realistic_model)
    assert len(seen) == 13 and all(job.spec.overrides == seen[0].spec.overrides for job in seen)
    scenario = seen[0].spec.scenario(detector="auto")
    assert (scenario.plant.profile, scenario.fdi.method, scenario.fdi.consecutive) == ("realistic", "default", 3)
    assert "profile `realistic`" in (tmp_path / "table.md").read_text()
    for other in ({"profile": "ideal"}, {"split": "test"}, {"overrides": ()}, {"method": "paper"}):
        with pytest.raises((CampaignParamsError, ValueError)):  # paper without its model: refused either way
            evaluate(tmp_path, **KW, **{**opts, **other})


def test_bad_overrides_are_refused_before_anything_runs(tmp_path, monkeypatch):
    monkeypatch.setattr(engines, "run_local", lambda *a: pytest.fail("a run started"))
    for text, field in (("plant: {armz: 2}", "plant.armz"), ("[1, 2", "override"), ("control: {period: -1}", "period")):
        with pytest.raises(ScenarioError, match=field):
            evaluate(tmp_path / "bad", **KW, overrides=(text,))
        assert not (tmp_path / "bad").exists()


def test_the_model_file_is_the_campaigns(tmp_path, monkeypatch):
    from coopft_drake.fdi.neural import ModelError, default_model_path, load_model, save_model

    model = load_model(default_model_path(2))
    model.meta["note"] = "a copy: other bytes, same networks"
    path = tmp_path / "m.npz"
    save_model(path, model)
    seen = []
    monkeypatch.setattr(engines, "run_local", fake_engine(set(), seen))
    evaluate(tmp_path / "c", **KW, model=path)
    p = json.loads((tmp_path / "c" / "campaign.json").read_text())
    assert p["neural_fdi_model_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest() != T.model_fingerprint()
    assert seen[0].spec.scenario(detector="auto").fdi.model == str(path.resolve())
    with pytest.raises(CampaignParamsError, match="neural_fdi_model_sha256"):
        evaluate(tmp_path / "c", **KW)  # the shipped model into a campaign of another model
    # the runs listed again from campaign.json (fault_motion, re-simulations) use the campaign's model
    assert p["neural_fdi_model"] == str(path.resolve())
    again = T.campaign_runs_of(p)
    assert [j.spec.scenario(detector="auto").fdi.model for j in again[:2]] == [str(path.resolve())] * 2
    T.check_campaign_model(p, again)
    model.meta["note"] = "changed since the campaign"
    save_model(path, model)
    with pytest.raises(ModelError, match="not the model the campaign was made with"):
        T.check_campaign_model(p, again)
    shipped = json.loads((tmp_path / "c" / "campaign.json").read_text()) | {"neural_fdi_model": None}
    assert T.campaign_runs_of(shipped)[0].spec.scenario(detector="auto").fdi.model is None
    with pytest.raises(ModelError):
        evaluate(tmp_path / "d", **KW, model=tmp_path / "none.npz")
    assert not (tmp_path / "d").exists()


def test_a_finished_campaign_is_counted_again_from_its_records(tmp_path, monkeypatch, capsys):
    """evaluation.retable: the same table from the saved records without simulating, written elsewhere;
    a campaign with a run missing, or --out over the campaign itself, exits 2 with one line."""
    from coopft_drake.evaluation import retable

    kw = {"sets": (1,), "runs_per_class": 1, "fault_free": 1, "duration": 2.0, "workers": 2}
    monkeypatch.setattr(engines, "run_local", fake_engine(set()))
    first = evaluate(tmp_path / "c", **kw)
    monkeypatch.setattr(engines, "run_local", None)  # nothing may be simulated from here on
    assert retable.main([str(tmp_path / "c"), "--out", str(tmp_path / "again")]) == 0
    again = json.loads((tmp_path / "again" / "table.json").read_text())
    assert again["recounted_from"] == str(tmp_path / "c") and again["sets"] == first["sets"]
    assert (tmp_path / "again" / "table.md").read_text() == (tmp_path / "c" / "table.md").read_text()
    assert retable.main([str(tmp_path / "c"), "--out", str(tmp_path / "c")]) == 2
    assert retable.main([str(tmp_path / "c"), "--out", str(tmp_path / "c" / "sub")]) == 2
    runs = tmp_path / "c" / "runs" / "set1"
    before = sorted(p.name for p in runs.iterdir())

    def one_error_line(name):
        capsys.readouterr()
        assert retable.main([str(tmp_path / "c"), "--out", str(tmp_path / "again2")]) == 2
        out = capsys.readouterr()
        err = out.err.strip().splitlines()
        assert len(err) == 1 and name in err[0] and not (tmp_path / "again2").exists(), out.err
        assert sorted(p.name for p in runs.iterdir()) == before  # nothing moved aside, nothing redone

    bad = runs / "run0002.json"
    bad.write_text(bad.read_text().replace('"set": 1', '"set":  1', 1).replace("0.1", "0.2", 1))
    one_error_line("run0002.json: checksum mismatch")
    bad.unlink()
    bad.mkdir()  # something other than a file in a run file's place
    one_error_line("run0002.json: not a run file")
    assert retable.main([str(tmp_path / "none"), "--out", str(tmp_path / "x")]) == 2
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "campaign.json").write_text("[1, 2]")
    assert retable.main([str(tmp_path / "p"), "--out", str(tmp_path / "x")]) == 2
