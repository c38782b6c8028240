"""Hostile and careless scenario input: each case gives one clear line naming the field (exit 2 at the
CLI), never a traceback, a memory blow-up or a silently different number."""

import subprocess
import sys

import pytest

from coopft_drake.scenario import MAX_YAML_BYTES, ScenarioError, load_scenario


def _error(overrides=(), filename=None) -> ScenarioError:
    with pytest.raises(ScenarioError) as e:
        load_scenario(filename=filename, overrides=list(overrides))
    return e.value


@pytest.mark.parametrize(
    "override, field, words",
    [
        ("plant: ~", "plant", "must be a mapping"),
        ("faults: ~", "faults", "must be a list"),
        ("faults: {kind: FSJF}", "faults", "must be a list"),
        ("faults: [FSJF]", "faults[0]", "must be a mapping"),
        ("control: {period: 1:30}", "control.period", "must be a number, got '1:30'"),  # not 90
        ("duration: 1e9", "duration", "longer than"),
        ("plant: {arms: 1000000}", "plant.arms", "from 2 to"),
        ("seed: 18014398509481984", "seed", "2**53"),
        ("seed: -1", "seed", "2**53"),
        ("plant: {grasp_radius: 10}", "plant.grasp_radius", "reach"),
        (
            "faults: [{kind: FSJF, arm: 1, joint: 2, onset: 1.0}, {kind: LJF, arm: 1, joint: 2, onset: 1.0}]",
            "faults[1]",
            "overlaps",
        ),
        (
            "faults: [{kind: JVF, arm: 2, joint: 1, onset: 1.0}, {kind: JVF, arm: 2, joint: 1, onset: 2.0}]",
            "faults[1]",
            "second JVF",
        ),
    ],
)
def test_bad_values_name_their_field(override, field, words):
    e = _error([override])
    assert e.field == field and words in str(e), str(e)
    assert "np.float64" not in str(e) and "\\n" not in str(e)


def test_yaml_numbers_are_read_as_a_user_means_them():
    s = load_scenario(
        overrides=["control: {period: 1e-2}", "plant: {load_mass: 5E-1}", "trajectory: {goal: [1e-2, -2e-2, .1]}"]
    )
    assert (s.control.period, s.plant.load_mass, s.trajectory.goal) == (0.01, 0.5, [0.01, -0.02, 0.1])
    assert load_scenario(overrides=["seed: 0x10"]).seed == 16


def test_an_alias_bomb_is_refused_before_it_expands():
    levels = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    for k in range(1, 10):
        refs = ", ".join([f"*a{k - 1}"] * 9)
        levels.append(f"a{k}: &a{k} [{refs}]")
    bomb = "\n".join(levels) + "\nfaults: *a9\n"
    assert len(bomb) < 1500
    e = _error([bomb])
    assert "expands to more than" in str(e) and len(str(e)) < 300


def test_oversized_text_is_refused_by_size():
    e = _error(["faults: [" + ", ".join(["{kind: FSJF}"] * (MAX_YAML_BYTES // 10)) + "]"])
    assert "larger than" in str(e)


def test_files_that_are_not_utf8_unreadable_or_directories_name_the_option(tmp_path):
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes("duration: 2.0 # caf\xe9\n".encode("latin-1"))
    assert _error(filename=bad).field == "--scenario" and "UTF-8" in str(_error(filename=bad))
    assert _error(filename=tmp_path).field == "--scenario"
    assert _error(filename=tmp_path / "missing.yaml").field == "--scenario"


def test_long_offending_values_are_cut_in_the_message():
    e = _error(["plant: {arms: '" + "x" * 5000 + "'}"])
    assert len(str(e)) < 400 and "..." in str(e)


@pytest.mark.parametrize("override", ["plant: ~", "duration: 1e9", "seed: 18014398509481984"])
def test_the_cli_gives_exit_2_and_one_line(tmp_path, override):
    r = subprocess.run(
        [sys.executable, "-m", "coopft_drake", "simulate", "--set", override, "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
