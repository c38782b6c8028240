"""Self-describing run logs: log.parquet / transitions.parquet, their documented schema, load_run."""

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import coopft_drake
from coopft_drake.scenario import load_scenario
from coopft_drake.simulation.run import simulate
from coopft_drake.simulation.run_log import LOG_SCHEMA_VERSION, log_columns, schema_markdown

ROOT = Path(__file__).resolve().parents[1]
FIG3 = ROOT / "scenarios" / "fig3_fsjf.yaml"


@pytest.fixture(scope="module")
def fig3_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("fig3")
    res = simulate(load_scenario(FIG3, ["duration: 2.0"]), out_dir=out, progress=False)
    return out, res


def test_docs_logs_md_is_current():
    assert (ROOT / "docs" / "logs.md").read_text() == schema_markdown(), (
        "docs/logs.md is stale: .venv/bin/python -m coopft_drake.simulation.run_log > docs/logs.md"
    )


def test_columns_are_named_with_units_and_one_row_per_tick(fig3_run):
    out, res = fig3_run
    table = pq.read_table(out / "log.parquet")
    assert table.column_names == [c.name for c in log_columns(2)]
    for required in (
        "time",
        "arm1_joint1_position_measured",
        "arm2_joint3_velocity_estimated",
        "arm1_joint2_torque_commanded",
        "arm2_joint1_position_true",
        "load_x",
        "load_y",
        "load_theta",
        "load_x_desired",
        "load_theta_desired",
        "supervisor_phase",
        "declared_faults",
    ):
        assert required in table.column_names
    meta = table.schema.metadata
    assert meta[b"coopft_log_schema"].decode() == LOG_SCHEMA_VERSION
    assert meta[b"run_id"].decode() == res.summary["run_id"]
    assert table.schema.field("arm1_joint1_torque_commanded").metadata[b"unit"] == b"N m"
    assert table.schema.field("load_theta").metadata[b"unit"] == b"rad"
    assert table.num_rows == len(res.log["time"])  # one row per control tick
    np.testing.assert_allclose(table.column("time").to_numpy(), res.log["time"])
    np.testing.assert_array_equal(
        table.column("arm1_joint1_position_measured").to_numpy(), res.log["joint_position_measured"][:, 0]
    )
    np.testing.assert_array_equal(
        table.column("arm2_joint3_torque_commanded").to_numpy(), res.log["joint_torque_commanded"][:, 5]
    )


def test_load_run_reads_the_set_back_with_phases_and_declarations(fig3_run):
    out, res = fig3_run
    run = coopft_drake.load_run(out)
    assert run.summary["run_id"] == res.summary["run_id"]
    assert run.scenario.faults[0].kind == "FSJF"
    assert run.unit("arm1_joint1_velocity_estimated") == "rad/s"
    phase = run.column("supervisor_phase")
    declared = run.column("declared_faults")
    t = run.column("time")
    d = res.summary["detections"][0]
    assert phase[0] == "normal" and "reconfigured" in set(phase)
    first = t[np.flatnonzero(declared != "")[0]]
    assert first == pytest.approx(d["time"]) and declared[-1] == "FSJF arm 1 joint 1"
    assert run.column("arm1_joint1_status")[-1] == "passive"
    # the true joint angle at a tick is the plant's at that tick; the load estimate tracks the truth
    assert np.nanmax(np.abs(run.column("load_x") - run.column("load_x_true"))) < 1e-3
    frame = run.log_frame()
    assert list(frame.columns) == run.log.column_names
    tr = run.transitions_frame()
    assert list(tr["event"]) == [r["event"] for r in res.summary["reconfigurations"]]
    assert tr["time"].tolist() == pytest.approx([r["time"] for r in res.summary["reconfigurations"]])


def test_load_run_refuses_an_incomplete_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="summary.json"):
        coopft_drake.load_run(tmp_path)
