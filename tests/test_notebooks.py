"""The notebooks run top to bottom on real outputs: table1.ipynb on the small campaign, figures.ipynb on
two short `coopft simulate` runs (FSJF and JPF cases)."""

from pathlib import Path

import nbformat
import pytest
from conftest import run_coopft
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def execute(name: str, params: dict, cwd: Path):
    """Runs notebook ``name`` with ``params`` injected after its cell tagged ``parameters`` (as papermill
    does); returns the executed notebook. Any cell error fails the test."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    k = next(i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", []))
    nb.cells.insert(k + 1, nbformat.v4.new_code_cell("\n".join(f"{key} = {value!r}" for key, value in params.items())))
    NotebookClient(
        nb, timeout=120, startup_timeout=60, kernel_name="python3", resources={"metadata": {"path": str(cwd)}}
    ).execute()
    return nb


def outputs_text(nb) -> str:
    return "\n".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)


def images(nb) -> int:
    return sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)


def test_table1_notebook(small_campaign, tmp_path):
    nb = execute("table1.ipynb", {"campaign_dir": str(small_campaign)}, tmp_path)
    text = outputs_text(nb)
    assert "protocol paper, sets [1, 2], 26 runs" in text and "set 2:" in text
    assert images(nb) >= 3  # per-joint bars, detection times, confusion


@pytest.fixture(scope="module")
def short_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    for name, args in (("fsjf", []), ("jpf", ["--scenario", str(SCENARIOS / "fig6_jpf.yaml")])):
        r = run_coopft(["simulate", *args, "--set", "duration: 2.0", "--no-progress", "--out", str(d / name)], timeout=120)
        assert r.returncode == 0, r.stderr[-2000:]
    return d


def test_figures_notebook(short_runs, tmp_path):
    nb = execute("figures.ipynb", {"fsjf_run": str(short_runs / "fsjf"), "jpf_run": str(short_runs / "jpf")}, tmp_path)
    text = outputs_text(nb)
    assert "faults: FSJF arm 1 joint 1 at 1.0 s" in text and "faults: JPF arm 1 joint 2 at 1.0 s" in text
    assert images(nb) == 6  # Figs 3, 4, 5, 6, the tracking error, the faulty joint


def test_figures_notebook_on_a_hardware_run(tmp_path):
    """A hardware run's summary has faults_injected [] (fault_schedule: servo_board): the figures still
    draw, Fig 6 from the declared JPF."""
    from coopft_drake.hardware.run import simulate_in_process
    from coopft_drake.scenario import load_scenario

    run = tmp_path / "hardware_jpf"
    res, _ = simulate_in_process(load_scenario(SCENARIOS / "fig6_jpf.yaml", ["duration: 2.0"]), out_dir=run)
    assert res.summary["faults_injected"] == [] and res.summary["fault_schedule"] == "servo_board"
    nb = execute("figures.ipynb", {"fsjf_run": str(run), "jpf_run": str(run)}, tmp_path)
    text = outputs_text(nb)
    assert "faults: on the servo board" in text and "declared: JPF arm 1 joint 2 at 1.00 s" in text
    assert images(nb) == 5  # no joint fault: no faulty-joint figure


def test_your_stack_notebook(tmp_path):
    """A user's own diagram from make_station(builder=...) and add_controller_side: three arms, another
    load and geometry, a plain Simulator with Meshcat; the FSJF is declared and the load moves."""
    nb = execute("your_stack.ipynb", {"duration": 2.0, "arms": 3}, tmp_path)
    text = outputs_text(nb)
    assert "supervisor" in text and "neural_fdi" in text and "station" in text
    assert "declared (kind, arm, joint, time): [('FSJF', 2, 3," in text
    assert "Meshcat: http" in text
    final = next(line for line in text.splitlines() if line.startswith("final error"))
    assert float(final.split()[6]) < 5.0  # [mm]: the task went on after the switch
