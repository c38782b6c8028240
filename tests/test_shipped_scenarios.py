"""The scenarios shipped with the package: listed by `coopft scenarios`, run by `--scenario-name`."""

import json

import pytest

from coopft_drake.cli import main
from coopft_drake.scenario import DEFAULT_SCENARIO_YAML, load_scenario, shipped_scenario_text, shipped_scenarios


def test_every_shipped_scenario_loads_and_has_a_description():
    names = shipped_scenarios()
    assert {"fig3_fsjf", "fig6_jpf", "fault_free", "ljf"} <= set(names)
    for name, description in names.items():
        assert description and description != "(no description)", name
        load_scenario(None, [shipped_scenario_text(name)])  # valid
    assert DEFAULT_SCENARIO_YAML == shipped_scenario_text("fig3_fsjf")  # one copy of the default


def test_scenarios_lists_one_line_each(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(shipped_scenarios())
    assert any(line.startswith("fig6_jpf ") and "JPF" in line for line in lines)


def test_simulate_by_name_runs_the_shipped_scenario(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--scenario-name", "fig6_jpf", "--set", "duration: 1.5", "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["faults_injected"][0]["kind"] == "JPF"
    assert (out / "log.parquet").is_file()


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--scenario-name", "no_such"], "allowed: fault_free, fig3_fsjf"),
        (["--scenario-name", "fig3_fsjf", "--scenario", "scenarios/fig6_jpf.yaml"], "--scenario-name"),
    ],
)
def test_bad_scenario_name_exits_2_and_writes_nothing(tmp_path, capsys, argv, needle):
    out = tmp_path / "never"
    assert main(["simulate", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--scenario-name" in err[0] and needle in err[0]
    assert not out.exists()


def test_diagram_takes_a_named_scenario_and_overrides(tmp_path, capsys):
    if __import__("shutil").which("dot") is None:
        pytest.skip("graphviz not installed")
    out = tmp_path / "dg"
    assert main(["diagram", "--scenario-name", "fault_free", "--set", "plant: {arms: 3}", "--out", str(out)]) == 0
    dot = (out / "coopft_diagram.dot").read_text()
    assert "arm3" in dot
