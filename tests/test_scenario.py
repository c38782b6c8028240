"""The scenario tree: every default documented next to its field, YAML round trip, field-named errors."""

import ast
import dataclasses
from pathlib import Path

import pytest

from coopft_drake import scenario as S


def test_every_field_has_a_docstring():
    tree = ast.parse(Path(S.__file__).read_text())
    undocumented = []
    for cls in (n for n in tree.body if isinstance(n, ast.ClassDef)):
        body = cls.body
        for i, node in enumerate(body):
            if isinstance(node, ast.AnnAssign):
                nxt = body[i + 1] if i + 1 < len(body) else None
                documented = isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant)
                if not (documented and isinstance(nxt.value.value, str)):
                    undocumented.append(f"{cls.name}.{node.target.id}")
    assert not undocumented, f"fields without a docstring: {undocumented}"


def test_dump_and_reload_round_trip(tmp_path):
    s = S.load_scenario(overrides=["plant: {arms: 3, load_mass: 0.025}", "control: {model_error: 0.1}"])
    p = tmp_path / "s.yaml"
    p.write_text(S.dump_scenario(s))
    assert S.load_scenario(p) == s


def test_overrides_apply_in_order():
    s = S.load_scenario(overrides=["duration: 2.0", "duration: 3.0"])
    assert s.duration == 3.0


@pytest.mark.parametrize(
    "text, field, allowed",
    [
        ("control: {controller: pid}", "control.controller", "hybrid, joint_hold"),
        ("control: {squeeze_kf: 50.0}", "control.squeeze_kf", "< 40"),
        ("control: {period: 0.001}", "control.period", ">= plant.time_step"),
        ("sensors: {encoder_counts_per_rev: 2}", "sensors.encoder_counts_per_rev", ">= 4"),
        ("plant: {elbows: [1, 0]}", "plant.elbows[1]", "1 or -1"),
        ("faults: [{kind: JPF, mode: sticky}]", "faults[0].mode", "bias, frozen, drift, noise"),
        ("faults: [{onset: 9.0}]", "faults[0].onset", "duration"),
    ],
)
def test_errors_name_the_field_and_the_allowed_values(text, field, allowed):
    with pytest.raises(S.ScenarioError) as e:
        S.load_scenario(overrides=[text])
    assert e.value.field == field
    assert allowed in str(e.value)


def test_defaults_are_valid():
    S.validate(S.Scenario())
    assert [f.name for f in dataclasses.fields(S.Scenario)][:3] == ["duration", "seed", "plant"]


def test_embedded_default_is_the_fig3_case_and_matches_the_shipped_file():
    s = S.default_scenario()
    assert [(f.kind, f.arm, f.joint, f.onset) for f in s.faults] == [("FSJF", 1, 1, 1.0)]
    assert s.plant.load_mass == 0.45
    shipped = S.load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "fig3_fsjf.yaml")
    assert shipped == s
    assert S.Scenario().faults == []  # an absent faults key is fault-free


def test_scenario_error_survives_pickling():
    """Campaign workers are processes: their errors are pickled back to the parent."""
    import pickle

    from coopft_drake.scenario import ScenarioError

    e = pickle.loads(pickle.dumps(ScenarioError("plant.arms", "must be >= 2", "2, 3, ...")))
    assert (e.field, e.problem, e.allowed) == ("plant.arms", "must be >= 2", "2, 3, ...") and "plant.arms" in str(e)


def test_the_embedded_default_is_the_shipped_fig3_file():
    from pathlib import Path

    from coopft_drake.scenario import DEFAULT_SCENARIO_YAML, shipped_scenario_text

    repo = Path(__file__).resolve().parents[1]
    assert DEFAULT_SCENARIO_YAML == (repo / "scenarios" / "fig3_fsjf.yaml").read_text() == shipped_scenario_text("fig3_fsjf")
