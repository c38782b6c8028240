"""`coopft evaluate` end to end on a small campaign: outputs, determinism across workers, a real kill and
resume, corrupt run files, a real Dask cluster, bad input (SPEC §4, issue 7)."""

import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import SMALL_CAMPAIGN, run_coopft

from coopft_drake.evaluation.records import read_parquet

RUNS = 26  # SMALL_CAMPAIGN: 2 sets x (12 + 1)


def comparable_table(out: Path) -> dict:
    """table.json without what depends on the execution (wall times, engine, runs reused)."""
    t = json.loads((out / "table.json").read_text())
    t.pop("wall_time")
    t.pop("execution")
    return t


def comparable_records(out: Path) -> list:
    rows = read_parquet(out / "records.parquet")
    for r in rows:
        r.pop("wall_time")
    return rows


def assert_same_results(out: Path, ref: Path) -> None:
    assert comparable_table(out) == comparable_table(ref)
    assert (out / "table.md").read_text() == (ref / "table.md").read_text()
    assert comparable_records(out) == comparable_records(ref)


def test_outputs_of_a_campaign(small_campaign):
    t = json.loads((small_campaign / "table.json").read_text())
    assert t["protocol"] == "paper" and [s["set"] for s in t["sets"]] == [1, 2]
    assert [s["load_mass"] for s in t["sets"]] == [0.45, 0.025]
    assert isinstance(t["wall_time"], float) and t["execution"]["runs_run"] == RUNS
    for s in t["sets"]:
        assert (s["faulty_runs"], s["fault_free_runs"]) == (12, 1)
        for key in ("detection_rate", "isolation_rate", "false_alarm_rate"):
            assert 0.0 <= s[key] <= 1.0
        assert s["mtd"] is None or s["mtd"] > 0
        assert set(s["by_kind"]) == {"FSJF", "LJF"} and len(s["by_joint"]) == 12
        assert set(s["confusion"]) == {"FSJF", "LJF"}
    md = (small_campaign / "table.md").read_text()
    assert md.startswith("# Table 1") and "## Per joint" in md and "## Confusion" in md and "/ 93.6 %" in md
    rows = read_parquet(small_campaign / "records.parquet")
    assert len(rows) == RUNS and [(r["set"], r["run"]) for r in rows[:2]] == [(1, 0), (1, 1)]
    assert sum(bool(r["detected"]) for r in rows if r["set"] == 1) == t["sets"][0]["detected"]
    assert len(list((small_campaign / "runs").rglob("run*.json"))) == RUNS
    assert {p.name for p in (small_campaign / "figures").iterdir()} == {"detection_times.png", "confusion.png"}
    stderr = (small_campaign.parent / "ref_stderr.txt").read_text()
    assert f"{RUNS}/{RUNS}" in stderr and "run/s" in stderr  # the progress bar (with its ETA while running)


def test_one_and_two_workers_give_identical_results(small_campaign, tmp_path):
    r = run_coopft(["evaluate", *SMALL_CAMPAIGN, "--workers", "1", "--no-progress", "--out", str(tmp_path)])
    assert r.returncode == 0, r.stderr[-2000:]
    assert_same_results(tmp_path, small_campaign)


def test_a_killed_campaign_continues_to_the_same_table(small_campaign, tmp_path):
    cmd = [sys.executable, "-m", "coopft_drake", "evaluate", *SMALL_CAMPAIGN, "--workers", "2", "--no-progress"]
    proc = subprocess.Popen(
        [*cmd, "--out", str(tmp_path)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        t_end = time.monotonic() + 120
        while len(list((tmp_path / "runs").rglob("run*.json"))) < 4 and proc.poll() is None and time.monotonic() < t_end:
            time.sleep(0.05)
        assert proc.poll() is None, "the campaign ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        # the pool's workers die with the campaign process (no orphaned simulations)
        t_end = time.monotonic() + 15
        while time.monotonic() < t_end:
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.1)
        else:
            pytest.fail("processes of the killed campaign are still running")
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    saved = len(list((tmp_path / "runs").rglob("run*.json")))
    assert 4 <= saved < RUNS and not (tmp_path / "table.json").exists()
    r = run_coopft(["evaluate", *SMALL_CAMPAIGN, "--workers", "2", "--no-progress", "--out", str(tmp_path)])
    assert r.returncode == 0, r.stderr[-2000:]
    t = json.loads((tmp_path / "table.json").read_text())
    assert t["execution"]["runs_reused"] == saved and t["execution"]["runs_run"] == RUNS - saved
    assert_same_results(tmp_path, small_campaign)


def test_corrupt_run_files_are_redone(small_campaign, tmp_path):
    out = tmp_path / "c"
    shutil.copytree(small_campaign, out)
    truncated = out / "runs" / "set1" / "run0003.json"
    truncated.write_bytes(truncated.read_bytes()[:40])
    garbled = out / "runs" / "set2" / "run0005.json"
    data = json.loads(garbled.read_text())
    fake = {"time": 1.9, "kind": "LJF", "arm": 2, "joint": 3}
    data["record"]["detections"] = [*data["record"]["detections"], fake]  # valid JSON, wrong checksum: not counted
    garbled.write_text(json.dumps(data))
    (out / "table.json").unlink()
    r = run_coopft(["evaluate", *SMALL_CAMPAIGN, "--workers", "2", "--no-progress", "--out", str(out)])
    assert r.returncode == 0, r.stderr[-2000:]
    assert "run0003.json: not valid JSON" in r.stderr and "run0005.json: checksum mismatch" in r.stderr
    t = json.loads((out / "table.json").read_text())
    assert (t["execution"]["runs_run"], t["execution"]["runs_reused"]) == (2, RUNS - 2)
    assert_same_results(out, small_campaign)


def test_other_parameters_into_the_same_directory_are_refused(small_campaign, tmp_path):
    out = tmp_path / "p"
    shutil.copytree(small_campaign, out)
    args = [a if a != "2.0" else "2.5" for a in SMALL_CAMPAIGN]
    r = run_coopft(["evaluate", *args, "--no-progress", "--out", str(out)], timeout=60)
    assert r.returncode == 2 and "duration 2.0 there, 2.5 now" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert comparable_table(out) == comparable_table(small_campaign)  # nothing touched


@pytest.fixture
def dask_cluster(tmp_path):
    """A real Dask cluster on this machine: `dask scheduler` and `dask worker` with 2 worker processes."""
    from distributed import Client

    sched_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    common = {"cwd": tmp_path, "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "start_new_session": True}
    procs = [
        subprocess.Popen(
            [*dask, "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)], **common
        )
    ]
    try:
        t_end = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < t_end:
            time.sleep(0.1)
        assert sched_file.exists(), "the scheduler did not start within 60 s"
        worker = [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file", str(sched_file)]
        procs.append(subprocess.Popen([*worker, "--nworkers", "2", "--nthreads", "1", "--no-dashboard"], **common))
        address = json.loads(sched_file.read_text())["address"]
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=90)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5)


def test_campaign_on_a_dask_cluster(small_campaign, dask_cluster, tmp_path):
    r = run_coopft(["evaluate", *SMALL_CAMPAIGN, "--scheduler", dask_cluster, "--no-progress", "--out", str(tmp_path / "d")])
    assert r.returncode == 0, r.stderr[-2000:]
    t = json.loads((tmp_path / "d" / "table.json").read_text())
    assert t["execution"]["engine"] == "dask" and t["execution"]["runs_run"] == RUNS
    assert_same_results(tmp_path / "d", small_campaign)


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(
    ("bad", "words"),
    [
        (["--sets", "4"], ("--sets", "1, 2, 3")),
        (["--sets", "1,x"], ("--sets", "1, 2, 3")),
        (["--faults", "some"], ("--faults", "paper, all")),
        (["--runs-per-class", "0"], ("--runs-per-class", ">= 1")),
        (["--fault-free", "-1"], ("--fault-free", ">= 1")),
        (["--workers", "0"], ("--workers", ">= 1")),
        (["--duration", "1.0"], ("--duration", "> 1.5")),
        (["--duration", "nan"], ("--duration", "> 1.5")),
        (["--seed", "-3000"], ("--seed", ">= 0")),
        (["--seed", "1.5"], ("--seed", ">= 0")),
        (["--seed", "ten"], ("--seed", ">= 0")),
        (["--profile", "real"], ("--profile", "ideal, realistic")),
        (["--method", "ours"], ("--method", "default, paper")),
        (["--split", "train"], ("--split", "validation, test")),
        (["--model", "/nonexistent/m.npz"], ("--model", "/nonexistent/m.npz")),
        (["--model", "{tmp}"], ("--model", "cannot read")),
        (["--model", "{file}"], ("--model", "not a readable neural FDI model")),
        (["--set", "plant: {armz: 2}"], ("plant.armz", "allowed")),
        (["--set", "[1, 2"], ("override", "not valid YAML")),
        (["--runs-per-class", "900"], ("--runs-per-class", "< 10000")),
        (["--scheduler", "tcp://127.0.0.1:{port}"], ("--scheduler", "cannot connect", "allowed")),
        (["--scheduler", "http://x"], ("--scheduler", "allowed")),
    ],
)
def test_bad_options_exit_2_with_one_line(bad, words, tmp_path):
    (tmp_path / "junk.npz").write_text("not a model")
    fill = {"{port}": str(_closed_port()), "{tmp}": str(tmp_path), "{file}": str(tmp_path / "junk.npz")}
    for mark, value in fill.items():
        bad = [a.replace(mark, value) for a in bad]
    t0 = time.monotonic()
    r = run_coopft(["evaluate", *bad, "--out", str(tmp_path / "bad")], timeout=60)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and all(w in r.stderr for w in words), r.stderr
    assert time.monotonic() - t0 < 20 and not (tmp_path / "bad").exists()


def test_protocol_options_end_to_end(tmp_path):
    """--split, a large --seed, --model and --set: in table.json and campaign.json, run seeds in the split's range."""
    from coopft_drake.evaluation.table1 import SPLIT_SEED_RANGES
    from coopft_drake.fdi.neural import default_model_path

    model = default_model_path(2)
    out = tmp_path / "v"
    opts = ["--sets", "1", "--runs-per-class", "1", "--fault-free", "1", "--duration", "2.0", "--split", "validation"]
    opts += ["--seed", "123456789012345678901234567890", "--model", str(model), "--set", "fdi: {consecutive: 4}"]
    r = run_coopft(["evaluate", *opts, "--workers", "2", "--no-progress", "--out", str(out)])
    assert r.returncode == 0, r.stderr[-2000:]
    t = json.loads((out / "table.json").read_text())
    assert (t["profile"], t["method"], t["split"]) == ("ideal", "default", "validation")
    p = t["parameters"]
    assert p["seed"] == 123456789012345678901234567890 and p["overrides"] == ["fdi: {consecutive: 4}"]
    assert p["neural_fdi_model_sha256"] == hashlib.sha256(model.read_bytes()).hexdigest()
    assert t["sets"][0]["failed_runs"] == 0 and t["sets"][0]["false_alarm_rate"] == 0.0
    low, high = SPLIT_SEED_RANGES["validation"]
    seeds = [row["seed"] for row in read_parquet(out / "records.parquet")]
    assert len(seeds) == 13 and all(low <= x < high for x in seeds)
    r = run_coopft(["evaluate", *opts[:-2], "--no-progress", "--out", str(out)], timeout=60)  # without the --set
    assert r.returncode == 2 and "overrides" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_an_address_where_no_dask_scheduler_answers_exits_2_quickly(tmp_path):
    with socket.socket() as silent:  # accepts connections (kernel backlog) and never answers
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        t0 = time.monotonic()
        r = run_coopft(["evaluate", "--scheduler", address, "--out", str(tmp_path / "bad")], timeout=60)
    assert r.returncode == 2 and "--scheduler" in r.stderr and "no Dask scheduler answered" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and time.monotonic() - t0 < 20
