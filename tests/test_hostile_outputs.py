"""Hostile and careless output places and model files (issue 14 items 5-8, 12): each case gives exit 2
with one line naming the option, file or key, or a safe logged stop; never a traceback, a half-written
output set or a simulation whose results are then lost."""

import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from coopft_drake import cli
from coopft_drake.evaluation import engines
from coopft_drake.evaluation.store import CampaignParamsError
from coopft_drake.evaluation.table1 import evaluate, spec_fields
from coopft_drake.fdi.neural import ModelError, default_model_path, load_model
from coopft_drake.scenario import load_scenario
from coopft_drake.simulation import figures
from coopft_drake.simulation import outputs as simulation_outputs
from coopft_drake.simulation import run as simulation_run

SHORT = ["duration: 0.3", "faults: []"]


def _stderr_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# --- item 5: the outputs of `coopft simulate` are one set ------------------------------------------------


def _png_run_id(path: Path) -> str | None:
    """The coopft_run_id tEXt chunk of a PNG (None without one)."""
    data = path.read_bytes()
    pos = 8
    while pos < len(data):
        n = int.from_bytes(data[pos : pos + 4], "big")
        kind, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + n]
        if kind == b"tEXt" and body.startswith(b"coopft_run_id\0"):
            return body.split(b"\0", 1)[1].decode()
        pos += 12 + n
    return None


def _run_ids(d: Path) -> dict:
    """The run id each output of ``d`` carries (None for one that is missing)."""
    ids = {}
    s = d / "summary.json"
    ids["summary.json"] = json.loads(s.read_text()).get("run_id") if s.is_file() else None
    log = d / "log.npz"
    ids["log.npz"] = str(np.load(log)["run_id"]) if log.is_file() else None
    sc = d / "scenario.yaml"
    m = re.match(r"# coopft simulate run_id: (\w+)", sc.read_text()) if sc.is_file() else None
    ids["scenario.yaml"] = m.group(1) if m else None
    pngs = sorted((d / "figures").glob("*.png")) if (d / "figures").is_dir() else []
    for p in pngs:
        ids[f"figures/{p.name}"] = _png_run_id(p)
    ids["figures"] = "present" if pngs else None
    return ids


def _one_set(d: Path) -> str:
    """The run id of the one complete set in ``d`` (fails on a mix or a missing file)."""
    ids = _run_ids(d)
    assert ids.pop("figures") == "present", ids
    assert len(set(ids.values())) == 1 and None not in ids.values(), ids
    return next(iter(ids.values()))


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """One short run (a mock FDI-free, fault-free scenario), returning (built, summary, data) for
    write_outputs, and the directory its complete set was written to."""
    from coopft_drake.simulation.diagram import build_diagram

    scenario = load_scenario(overrides=SHORT)
    d = tmp_path_factory.mktemp("template")
    r = simulation_run.simulate(scenario, d, progress=False)
    built = build_diagram(scenario)
    return built, r.summary, r.log, d


def _old_set(short_run, tmp_path) -> tuple:
    built, summary, data, template = short_run
    d = tmp_path / "run"
    shutil.copytree(template, d)
    (d / "notes.txt").write_text("the user's own file")
    return d, _one_set(d)


STEPS = [
    ("scenario", lambda mp: mp.setattr(simulation_outputs, "dump_scenario", _raise)),
    ("log", lambda mp: mp.setattr(simulation_outputs.np, "savez_compressed", _raise)),
    ("figures", lambda mp: mp.setattr(figures, "write_figures", _raise)),
    ("summary", lambda mp: mp.setattr(simulation_outputs.json, "dumps", _raise)),
] + [(f"rename{k}", k) for k in range(8)]


def _raise(*args, **kwargs):
    raise KeyboardInterrupt


@pytest.mark.parametrize("step, how", STEPS, ids=[s for s, _ in STEPS])
def test_an_interrupt_while_writing_leaves_the_old_set(short_run, tmp_path, monkeypatch, step, how):
    """A second Ctrl-C at any step of write_outputs over an earlier run: the directory holds the old set,
    whole, and nothing of the new one (4 moves out, 4 moves in: an interrupt at any of them is undone)."""
    built, summary, data, _ = short_run
    d, old = _old_set(short_run, tmp_path)
    if isinstance(how, int):
        calls = []
        real = simulation_outputs._rename

        def rename(src, dst):
            calls.append(src)
            if len(calls) == how + 1:
                raise KeyboardInterrupt
            real(src, dst)

        monkeypatch.setattr(simulation_outputs, "_rename", rename)
    else:
        how(monkeypatch)
    with pytest.raises(KeyboardInterrupt) as e:
        simulation_outputs.write_outputs(d, built, dict(summary), data)
    monkeypatch.undo()
    assert not hasattr(e.value, "coopft_outputs")
    assert _one_set(d) == old
    assert (d / "notes.txt").read_text() == "the user's own file"
    assert not list(d.glob(".coopft-tmp-*"))  # the temporary folder went with the interrupt
    simulation_outputs.write_outputs(d, built, dict(summary), data)  # the next write is whole again
    assert _one_set(d) not in (old, None)


def test_a_signal_during_the_swap_is_held_back_until_the_new_set_is_in(short_run, tmp_path, monkeypatch):
    built, summary, data, _ = short_run
    d, old = _old_set(short_run, tmp_path)
    real = simulation_outputs._rename
    sent = []

    def rename(src, dst):
        if not sent:
            sent.append(os.kill(os.getpid(), signal.SIGINT))
        real(src, dst)

    monkeypatch.setattr(simulation_outputs, "_rename", rename)
    # Python's own Ctrl-C handler as the one the deferral hands the signal to (other libraries loaded in
    # the test process, e.g. Dask's, may have installed their own)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    s = dict(summary)
    try:
        with pytest.raises(KeyboardInterrupt) as e:
            simulation_outputs.write_outputs(d, built, s, data)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert e.value.coopft_outputs == str(d)  # raised after the swap: the CLI says the outputs are written
    assert _one_set(d) == s["run_id"] != old
    assert not list(d.glob(".coopft-tmp-*"))


def test_an_interrupt_in_the_cleanup_keeps_the_new_set(short_run, tmp_path, monkeypatch):
    built, summary, data, _ = short_run
    d, old = _old_set(short_run, tmp_path)
    real_rmtree = shutil.rmtree
    monkeypatch.setattr(shutil, "rmtree", _raise)
    s = dict(summary)
    with pytest.raises(KeyboardInterrupt) as e:
        simulation_outputs.write_outputs(d, built, s, data)
    monkeypatch.setattr(shutil, "rmtree", real_rmtree)
    assert e.value.coopft_outputs == str(d)
    assert _one_set(d) == s["run_id"] != old
    simulation_outputs.write_outputs(d, built, dict(summary), data)  # removes the leftover temporary folder
    assert not list(d.glob(".coopft-tmp-*"))


_WRAPPER = (
    "import signal, sys\n"
    "from coopft_drake.cli import main\n"
    "print('ready', flush=True)\n"
    "rc = main(sys.argv[1:])\n"
    "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
    "sys.exit(rc)\n"
)


def test_two_ctrl_c_at_random_times_never_leave_a_mix(short_run, tmp_path):
    """`coopft simulate` over an earlier run, SIGINT twice at random times (the first mostly inside the
    simulation, which records it and writes; the second mostly while writing): every time the directory
    holds one whole set, the old or the new, the process ends with one logged stop and no traceback.
    (The wrapper prints 'ready' once the CLI is imported: a signal before is Python's start-up, not ours.)"""
    rng = random.Random(14)
    outcomes = []
    for trials in range(20):  # the quality bar: 20 double-interrupt trials, none lost or mixed
        d, old = _old_set(short_run, tmp_path / f"t{trials}")
        args = ["simulate", "--no-progress", "--out", str(d), "--set", "duration: 0.6", "--set", "faults: []"]
        p = subprocess.Popen(
            [sys.executable, "-c", _WRAPPER, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        assert p.stdout.readline().strip() == "ready"
        t1 = rng.uniform(0.3, 2.3)
        t2 = rng.uniform(0.0, 0.8)
        for wait in (t1, t2):
            time.sleep(wait)
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
        assert "Traceback" not in err, err
        assert p.returncode in (0, 128 + signal.SIGINT), (p.returncode, err)
        if p.returncode:
            assert "interrupted" in err.splitlines()[-1], err
        now = _one_set(d)
        outcomes.append("old" if now == old else "new")
        if p.returncode == 0 or "partial outputs in" in err:
            assert now != old, err
        elif "no outputs written" in err:
            assert now == old, err
    assert len(outcomes) == 20, outcomes


# --- item 6: model files are checked completely when they load -------------------------------------------


def _model_with(tmp_path, name="m.npz", meta=None, **arrays) -> Path:
    d = dict(np.load(default_model_path(2)))
    m = json.loads(str(d["meta"]))
    if meta is not None:
        m = meta(m)
    d["meta"] = np.array(json.dumps(m))
    for k, v in arrays.items():
        if v is None:
            d.pop(k)
        else:
            d[k] = v
    path = tmp_path / name
    np.savez(path, **d)
    return path


def _shipped(name):
    return np.load(default_model_path(2))[name]


def _with(name, fn):
    a = _shipped(name).astype(float).copy()
    return fn(a)


def _nan(a):
    a.flat[7] = np.nan
    return a


BAD_ARRAYS = [
    ("mlp0_W1", _with("mlp0_W1", _nan), "non-finite"),  # loaded and declared a false LJF at 0.2 s
    ("rbfn_W", _with("rbfn_W", lambda a: np.where(a > 0, np.inf, a)), "non-finite"),
    ("mlp1_W2", _with("mlp1_W2", lambda a: a[:, :-1]), "shape (3, 36), expected (3, H)"),  # crashed at 0.05 s
    ("mlp0_b1", _with("mlp0_b1", lambda a: a[:-2]), "shape (35,)"),
    ("mlp0_x_std", _with("mlp0_x_std", lambda a: a * 0.0), "<= 0"),
    ("rbfn_centres", _with("rbfn_centres", lambda a: a[:, :-1]), "expected (K, 12)"),
    ("rbfn_widths", _with("rbfn_widths", lambda a: a[:-1]), "shape (224,)"),
    ("rbfn_r_std", _with("rbfn_r_std", lambda a: -a), "<= 0"),
    ("rbfn_zeta_scale", np.ones(3), "expected a scalar"),
    ("mlp1_y_mean", None, "is missing"),
    ("mlp0_b2", np.array(["a", "b", "c"]), "expected numbers"),
]


@pytest.mark.parametrize("key, value, words", BAD_ARRAYS, ids=[f"{k}-{w[:12]}" for k, _, w in BAD_ARRAYS])
def test_bad_model_arrays_are_refused_at_load_naming_the_array(tmp_path, key, value, words):
    path = _model_with(tmp_path, **{key: value})
    with pytest.raises(ModelError) as e:
        load_model(path, 2)
    assert str(path) in str(e.value) and repr(key) in str(e.value) and words in str(e.value), str(e.value)


BAD_META = [
    ("control_period", "0.05 s", "positive finite number"),  # crashed the run
    ("control_period", -0.05, "positive finite number"),
    ("control_period", float("inf"), "positive finite number"),
    ("control_period", True, "positive finite number"),
    ("residual_leak", 1.0, "[0, 1)"),
    ("residual_leak", "half", "[0, 1)"),
    ("method", "mine", "one of default, paper"),
    ("method", 3, "one of default, paper"),
    ("residual", "lstm", "one of mlp, momentum"),
    ("num_arms", "2", "an integer"),
    ("kinematic_noise", [1e-4, 4e-3], "an object"),
    ("kinematic_noise.sigma_q", -1e-4, "positive finite"),
    ("kinematic_noise.sigma_v", None, "positive finite"),
    ("kinematic_noise.sigma_v", "4e-3", "positive finite"),
]


@pytest.mark.parametrize("key, value, words", BAD_META, ids=[f"{k}={v!r}" for k, v, _ in BAD_META])
def test_bad_model_metadata_is_refused_naming_the_key(tmp_path, key, value, words):
    def edit(m):
        if key.startswith("kinematic_noise."):
            m["kinematic_noise"][key.split(".")[1]] = value
        else:
            m[key] = value
        return m

    path = _model_with(tmp_path, meta=edit)
    with pytest.raises(ModelError) as e:
        load_model(path)
    assert str(path) in str(e.value) and f"'{key}'" in str(e.value) and words in str(e.value), str(e.value)


def test_every_shipped_model_passes_the_checks():
    for path in sorted(default_model_path(2).parent.glob("*.npz")):
        load_model(path)


def _nan_model(tmp_path) -> Path:
    return _model_with(tmp_path, "nan_m2.npz", mlp0_W1=_with("mlp0_W1", _nan))


def test_simulate_with_a_bad_model_exits_2_with_one_line(tmp_path, capsys):
    path = _nan_model(tmp_path)
    assert cli.main(["simulate", "--no-progress", "--out", str(tmp_path / "o"), "--set", f"fdi: {{model: '{path}'}}"]) == 2
    line = _stderr_line(capsys)
    assert str(path) in line and "'mlp0_W1'" in line and "non-finite" in line
    assert not (tmp_path / "o" / "summary.json").exists()


def test_evaluate_with_a_bad_model_exits_2_with_one_line(tmp_path, capsys):
    path = _model_with(tmp_path, "period_m2.npz", meta=lambda m: m | {"control_period": "fast"})
    assert cli.main(["evaluate", "--model", str(path), "--out", str(tmp_path / "c")]) == 2
    line = _stderr_line(capsys)
    assert "--model" in line and "'control_period'" in line
    assert not (tmp_path / "c").exists()


def test_train_with_unreadable_data_exits_2_with_one_line(tmp_path, capsys):
    data = tmp_path / "data"
    data.mkdir()
    (data / "mlp_runs.npz").write_bytes(b"not a zip at all")
    assert cli.main(["train", "--data", str(data), "--out", str(tmp_path / "t"), "--no-progress"]) == 2
    line = _stderr_line(capsys)
    assert "--data" in line and "mlp_runs.npz" in line
    (data / "mlp_runs.npz").unlink()
    (data / "mlp_runs.npz").mkdir()  # a directory in its place
    assert cli.main(["train", "--data", str(data), "--out", str(tmp_path / "t"), "--no-progress"]) == 2
    assert "mlp_runs.npz" in _stderr_line(capsys)


# --- item 7: a bad --out is refused before any work -------------------------------------------------------


def _no_work(monkeypatch):
    """Every command's work, replaced by a failure: a bad --out must stop before it."""

    def work(*args, **kwargs):
        raise AssertionError("the command started its work with a bad --out")

    from coopft_drake.evaluation import table1
    from coopft_drake.fdi import training
    from coopft_drake.hardware import servo
    from coopft_drake.simulation import diagram

    monkeypatch.setattr(simulation_run, "simulate", work)
    monkeypatch.setattr(diagram, "build_diagram", work)
    monkeypatch.setattr(table1, "evaluate", work)
    monkeypatch.setattr(training, "train", work)
    monkeypatch.setattr(servo, "ServoBoard", work)


COMMANDS = {
    "simulate": ["simulate", "--no-progress", "--set", "duration: 0.3", "--set", "faults: []"],
    "evaluate": ["evaluate", "--sets", "1", "--runs-per-class", "1", "--fault-free", "1", "--duration", "2"],
    "diagram": ["diagram"],
    "servo": ["servo"],
    "train": ["train", "--no-progress"],
}


def _unwritable_dir(tmp_path) -> Path:
    """A directory this process cannot write: a read-only one, or for root (who writes anywhere else) /sys."""
    if os.geteuid() != 0:
        d = tmp_path / "ro"
        d.mkdir()
        d.chmod(0o555)
        return d
    try:
        Path("/sys/.coopft-probe").write_text("")
    except OSError:
        return Path("/sys")
    Path("/sys/.coopft-probe").unlink()
    pytest.skip("no unwritable directory for root here")


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("where", ["file", "under_a_file", "unwritable"])
def test_a_bad_out_exits_2_before_any_work(tmp_path, capsys, monkeypatch, command, where):
    _no_work(monkeypatch)
    a_file = tmp_path / "results.txt"
    a_file.write_text("keep me")
    out = {"file": a_file, "under_a_file": a_file / "run", "unwritable": None}[where]
    if out is None:
        out = _unwritable_dir(tmp_path)
    assert cli.main([*COMMANDS[command], "--out", str(out)]) == 2
    line = _stderr_line(capsys)
    assert "--out" in line and str(out) in line, line
    assert a_file.read_text() == "keep me"


# --- item 8 (part): a directory where a campaign run file belongs -----------------------------------------


KW = {"sets": (1,), "runs_per_class": 1, "fault_free": 1, "duration": 2.0, "workers": 1}


def _fake_engine(seen):
    def run_local(fn, jobs, workers):
        for key, job in jobs.items():
            seen.append(key)
            yield key, {"set": job.set_id, "run": job.run, **spec_fields(job.spec), "detections": [], "wall_time": 0.1}, None

    return run_local


def test_a_directory_in_place_of_a_run_file_is_moved_aside_and_the_run_redone(tmp_path, monkeypatch, caplog):
    """(Before: IsADirectoryError, a traceback.) The directory is kept as run0003.json.aside-1."""
    seen = []
    monkeypatch.setattr(engines, "run_local", _fake_engine(seen))
    first = evaluate(tmp_path, **KW)
    run3 = tmp_path / "runs" / "set1" / "run0003.json"
    run3.unlink()
    run3.mkdir()
    (run3 / "inside.txt").write_text("someone's file")
    seen.clear()
    again = evaluate(tmp_path, **KW)
    assert len(seen) == 1 and again["sets"] == first["sets"]
    assert run3.is_file() and (tmp_path / "runs" / "set1" / "run0003.json.aside-1" / "inside.txt").is_file()
    assert "is not a run file" in caplog.text and "run0003.json.aside-1" in caplog.text
    run3.unlink()
    os.mkfifo(run3)  # a FIFO would block the read forever
    seen.clear()
    evaluate(tmp_path, **KW)
    assert len(seen) == 1 and run3.is_file() and (tmp_path / "runs" / "set1" / "run0003.json.aside-2").exists()


def test_a_run_file_directory_that_cannot_be_moved_is_refused_in_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(engines, "run_local", _fake_engine([]))
    evaluate(tmp_path, **KW)
    run3 = tmp_path / "runs" / "set1" / "run0003.json"
    run3.unlink()
    run3.mkdir()
    real_rename = os.rename

    def rename(src, dst):
        if Path(src) == run3:
            raise PermissionError(13, "Permission denied")
        real_rename(src, dst)

    monkeypatch.setattr(os, "rename", rename)
    with pytest.raises(CampaignParamsError, match="run0003.json is not a run file"):
        evaluate(tmp_path, **KW)
    args = ["evaluate", "--sets", "1", "--runs-per-class", "1", "--fault-free", "1", "--duration", "2", "--workers", "1"]
    assert cli.main([*args, "--out", str(tmp_path), "--no-progress"]) == 2
    line = _stderr_line(capsys)
    assert "run0003.json is not a run file" in line and "remove it" in line


def test_an_unreadable_campaign_json_is_refused_in_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(engines, "run_local", _fake_engine([]))
    (tmp_path / "campaign.json").mkdir()
    args = ["evaluate", "--sets", "1", "--runs-per-class", "1", "--fault-free", "1", "--duration", "2", "--workers", "1"]
    assert cli.main([*args, "--out", str(tmp_path), "--no-progress"]) == 2
    assert "campaign.json is unreadable" in _stderr_line(capsys)


# --- item 12 (part): SIGTERM stops a campaign like Ctrl-C -------------------------------------------------


def test_evaluate_interrupted_in_process_gives_one_line_and_130(tmp_path, monkeypatch, capsys):
    def interrupted(fn, jobs, workers):
        yield from list(_fake_engine([])(fn, jobs, workers))[:3]
        raise KeyboardInterrupt

    monkeypatch.setattr(engines, "run_local", interrupted)
    args = ["evaluate", "--sets", "1", "--runs-per-class", "1", "--fault-free", "1", "--duration", "2", "--workers", "1"]
    assert cli.main([*args, "--out", str(tmp_path), "--no-progress"]) == 130
    line = _stderr_line(capsys)
    assert "campaign stopped" in line and "run the same command again to continue" in line
    assert len(list((tmp_path / "runs").rglob("run*.json"))) == 3


def test_evaluate_stopped_by_sigterm_says_how_to_continue(tmp_path):
    out = tmp_path / "c"
    args = ["--sets", "1", "--runs-per-class", "1", "--fault-free", "1", "--duration", "2", "--workers", "1"]
    p = subprocess.Popen(
        [sys.executable, "-m", "coopft_drake", "evaluate", *args, "--no-progress", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    t0 = time.monotonic()
    while not list((out / "runs").rglob("run*.json")) and time.monotonic() - t0 < 60 and p.poll() is None:
        time.sleep(0.1)  # wait for the first finished run
    assert p.poll() is None, p.communicate()
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 128 + signal.SIGTERM, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err and len(lines) == 1, err
    assert "campaign stopped (SIGTERM)" in lines[0] and "run the same command again to continue" in lines[0]
    for f in (out / "runs").rglob("run*.json"):  # what was saved is whole
        assert json.loads(f.read_text())["format"] == 1
