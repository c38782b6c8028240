"""`coopft train --from-runs DIR...`: the MLPs and the RBFN trained on recorded run directories
(coopft_drake.recorded_runs), here short simulated runs; the model loads and serves a run. Bad input: one
line on stderr, exit 2, nothing written."""

import json

import numpy as np
import pytest

from coopft_drake.cli import main
from coopft_drake.fdi import dataset as DS
from coopft_drake.fdi.neural import load_model
from coopft_drake.recorded_runs import RecordedRunError, recorded_run, recorded_runs, sidecar_faults

RUNS = {
    "free1": ["faults: []", "seed: 1"],
    "free2": ["faults: []", "seed: 2", "control: {model_error: 0.1}"],
    "fsjf": ["faults: [{kind: FSJF, arm: 1, joint: 2, onset: 0.8}]", "seed: 3"],
    "ljf": ["faults: [{kind: LJF, arm: 2, joint: 1, onset: 0.8}]", "seed: 4"],
}
TINY = ["--epochs", "30", "--no-progress"]


def _sets(texts):
    return [a for t in texts for a in ("--set", t)]


@pytest.fixture(scope="module")
def run_dirs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    for name, texts in RUNS.items():
        args = ["simulate", *_sets(["duration: 2.0", "fdi: {detector: none}", *texts]), "--out", str(root / name)]
        assert main([*args, "--no-progress"]) == 0
    return root


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("coopft: error: "), err
    return err[0]


def test_a_simulated_run_directory_reads_as_run_data_labelled_from_its_faults(run_dirs):
    run = recorded_run(run_dirs / "fsjf")
    assert run.spec.arms == 2 and run.spec.period == pytest.approx(0.05) and run.spec.fault == ("FSJF", 1, 0.8)
    normal, fsjf = DS.class_index(None, 0, 2), DS.class_index("FSJF", 1, 2)
    assert set(run.labels[run.time < 0.8 - 1e-9]) == {normal} and set(run.labels[run.time >= 0.8 - 1e-9]) == {fsjf}
    log = np.load(run_dirs / "fsjf" / "log.npz")
    np.testing.assert_allclose(run.q, log["joint_position_corrected"][: len(run.time)])
    np.testing.assert_allclose(run.tau, log["joint_torque_commanded"][: len(run.time)])
    assert recorded_run(run_dirs / "free1").spec.fault is None


def test_train_from_runs_writes_a_model_that_loads_and_serves(run_dirs, tmp_path, capsys):
    out = tmp_path / "model"
    assert main(["train", "--from-runs", *(str(run_dirs / n) for n in RUNS), "--out", str(out), *TINY]) == 0
    model = load_model(out / "model_m2.npz", num_arms=2)
    assert model.control_period == pytest.approx(0.05) and len(model.mlps) == 2
    assert "kinematic_noise" in model.meta
    report = json.loads((out / "report.json").read_text())
    assert report["data"]["recorded_runs"] == [str(run_dirs / n) for n in RUNS]
    assert report["data"]["rbfn_faulty_runs"] == 2 and report["patterns"]["rbfn_faulty_class"] > 0
    served = tmp_path / "served"
    args = ["simulate", *_sets([f"fdi: {{model: '{out / 'model_m2.npz'}'}}", "duration: 1.5"]), "--out", str(served)]
    assert main([*args, "--no-progress"]) == 0
    assert json.loads((served / "summary.json").read_text())["completed"]


@pytest.mark.parametrize(
    "case",
    ["no_log", "garbled_sidecar", "bad_sidecar_kind", "too_little", "unwritable_out", "with_set"],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(run_dirs, tmp_path, capsys, case):
    dirs = [str(run_dirs / n) for n in RUNS]
    out = tmp_path / "out"
    extra = []
    if case == "no_log":
        (tmp_path / "empty").mkdir()
        dirs.append(str(tmp_path / "empty"))
        want = "has no log.parquet"
    elif case in ("garbled_sidecar", "bad_sidecar_kind"):
        copy = tmp_path / "free_copy"
        copy.mkdir()
        for name in ("log.parquet", "summary.json", "scenario.yaml"):
            (copy / name).write_bytes((run_dirs / "free1" / name).read_bytes())
        text = "faults: [{kind: FSJF" if case == "garbled_sidecar" else "faults: [{kind: JPF, arm: 1, joint: 1, onset: 0.5}]"
        (copy / "faults.yaml").write_text(text)
        dirs.append(str(copy))
        want = "does not read as YAML" if case == "garbled_sidecar" else "kind 'JPF'"
    elif case == "too_little":
        dirs = dirs[:2]
        want = "too little data"
    elif case == "unwritable_out":
        (tmp_path / "a_file").write_text("x")
        out = tmp_path / "a_file" / "out"
        want = "is not a directory"
    else:
        extra = ["--set", "plant: {load_mass: 0.5}"]
        want = "--set with --from-runs"
    assert main(["train", "--from-runs", *dirs, "--out", str(out), *extra, *TINY]) == 2
    assert want in _one_line_error(capsys)
    assert not out.exists()


def test_sidecar_entries_are_checked(tmp_path):
    f = tmp_path / "faults.json"
    f.write_text(json.dumps({"faults": [{"kind": "LJF", "arm": 2, "joint": 3, "onset": 1.5}]}))
    assert sidecar_faults(f, 2) == [{"kind": "LJF", "arm": 2, "joint": 3, "onset": 1.5}]
    for bad in (
        {"faults": [{"kind": "LJF", "arm": 3, "joint": 1, "onset": 1.0}]},
        {"faults": [{"kind": "LJF", "arm": 1, "joint": 1}]},
        {"faults": [{"kind": "LJF", "arm": 1, "joint": 1, "onset": -1}]},
        {"fault": []},
        [],
    ):
        f.write_text(json.dumps(bad))
        with pytest.raises(RecordedRunError):
            sidecar_faults(f, 2)


def test_runs_of_different_periods_are_refused(run_dirs, tmp_path):
    other = tmp_path / "fast"
    args = ["simulate", *_sets(["duration: 1.0", "faults: []", "control: {period: 0.025}", "fdi: {detector: none}"])]
    assert main([*args, "--out", str(other), "--no-progress"]) == 0
    with pytest.raises(RecordedRunError, match="one of each"):
        recorded_runs([run_dirs / "fsjf", other])
