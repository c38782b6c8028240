"""The scenario tree: every default documented next to its field, YAML round trip, field-named errors."""

import ast
import dataclasses
import typing
from pathlib import Path

import pytest
import yaml

from coopft_drake import scenario as S


def _module_classes():
    """Every class definition of the scenario package's modules."""
    for module in sorted(Path(S.__file__).parent.glob("*.py")):
        yield from (n for n in ast.parse(module.read_text()).body if isinstance(n, ast.ClassDef))


def test_every_field_has_a_docstring():
    undocumented = []
    for cls in _module_classes():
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


def _field_docstrings() -> dict:
    """(class name, field name) -> the docstring written right after the field."""
    docs = {}
    for cls in _module_classes():
        for node, nxt in zip(cls.body, cls.body[1:], strict=False):
            if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
                docs[(cls.name, node.target.id)] = nxt.value.value
    return docs


def _config_paths(schema=S.Scenario, path="", wrap=lambda doc: doc):
    """(dotted path, config class, wrap) for every config in the tree; ``wrap(doc)`` puts a mapping for the
    config at its place in a whole scenario document (list fields as their first item)."""
    yield path, schema, wrap
    for f in dataclasses.fields(schema):
        tp = f.type
        inner = typing.get_args(tp)[0] if typing.get_origin(tp) is list else tp
        if not dataclasses.is_dataclass(inner):
            continue
        if inner is tp:
            sub_path, sub_wrap = S.checks.join(path, f.name), (lambda doc, w=wrap, n=f.name: w({n: doc}))
        else:
            sub_path, sub_wrap = f"{S.checks.join(path, f.name)}[0]", (lambda doc, w=wrap, n=f.name: w({n: [doc]}))
        yield from _config_paths(inner, sub_path, sub_wrap)


def _choice_fields():
    for path, schema, wrap in _config_paths():
        for f in dataclasses.fields(schema):
            if "allowed" in f.metadata:
                yield pytest.param(path, schema, f, wrap, id=S.checks.join(path, f.name))


def _load(doc: dict):
    return S.load_scenario(overrides=[yaml.safe_dump(doc)])


@pytest.mark.parametrize("path, schema, f, wrap", list(_choice_fields()))
def test_the_allowed_values_beside_a_field_are_the_ones_enforced(path, schema, f, wrap):
    allowed = f.metadata["allowed"]
    docstring = _field_docstrings()[(schema.__name__, f.name)]
    assert all(value in docstring for value in allowed), f"{schema.__name__}.{f.name}: {docstring}"
    for value in allowed:
        _load(wrap({f.name: value}))  # every documented value is accepted
    with pytest.raises(S.ScenarioError) as e:
        _load(wrap({f.name: "bogus_value"}))
    assert e.value.field == S.checks.join(path, f.name)
    assert all(value in e.value.allowed for value in allowed) and "bogus_value" in str(e.value)


def test_the_allowed_value_tuples_are_the_fields_own():
    assert S.FAULT_KINDS == S.checks.allowed_values(S.FaultConfig, "kind") == ("FSJF", "LJF", "JPF", "JVF")
    pairs = {
        "SENSOR_FAULT_MODES": (S.FaultConfig, "mode"),
        "RECONFIGURATION_STRATEGIES": (S.Scenario, "reconfiguration"),
        "CONTROLLERS": (S.ControlConfig, "controller"),
        "DETECTORS": (S.FdiConfig, "detector"),
        "FDI_METHODS": (S.FdiConfig, "method"),
        "PLANT_PROFILES": (S.PlantConfig, "profile"),
        "LINK_MODES": (S.LinkConfig, "mode"),
        "LINK_FAULT_KINDS": (S.LinkFaultConfig, "kind"),
    }
    for name, (schema, field_name) in pairs.items():
        assert getattr(S, name) == S.checks.allowed_values(schema, field_name), name


def test_every_config_validates_itself():
    for path, schema, _ in _config_paths():
        assert callable(getattr(schema, "validate", None)), schema.__name__
        schema().validate(path, S.Scenario())  # the defaults are valid in place


REALISM_SECTIONS = ("friction", "brakes", "actuator", "spread", "links")


def _realism_fields():
    for section in REALISM_SECTIONS:
        schema = type(getattr(S.PlantConfig(), section))
        for f in dataclasses.fields(schema):
            yield pytest.param(section, schema, f, id=f"plant.{section}.{f.name}")


@pytest.mark.parametrize("section, schema, f", list(_realism_fields()))
def test_a_bad_realism_value_names_its_field_and_the_range(section, schema, f):
    bad = [-1.0, -1.0, -1.0] if typing.get_origin(typing.get_args(f.type)[0]) is list else -1
    with pytest.raises(S.ScenarioError) as e:
        _load({"plant": {section: {f.name: bad}}})
    assert e.value.field.startswith(f"plant.{section}.{f.name}") and e.value.allowed, str(e.value)
    # the config's own validate names the path it is given
    with pytest.raises(S.ScenarioError) as e:
        schema(**{f.name: bad}).validate(f"elsewhere.{section}", S.Scenario())
    assert e.value.field.startswith(f"elsewhere.{section}.{f.name}") and e.value.allowed


@pytest.mark.parametrize(
    "text, field, allowed",
    [
        ("plant: {friction: {stribeck_velocity: 0}}", "plant.friction.stribeck_velocity", "> 0"),
        (
            "plant: {friction: {coulomb: [0.2, 0, 0], static: [0.1, 0, 0]}}",
            "plant.friction.static[0]",
            ">= plant.friction.coulomb",
        ),
        ("plant: {brakes: {delay: 0.05}}", "plant.brakes.delay", "0 <= value < 0.05"),
        ("plant: {actuator: {gain_error: 0.5}}", "plant.actuator.gain_error", "0 <= gain_error < 0.5"),
        ("plant: {actuator: {ripple_cycles: 0}}", "plant.actuator.ripple_cycles", "an integer >= 1"),
        ("plant: {spread: {mass: 0.9}}", "plant.spread.mass", "0 <= spread < 0.9"),
        ("plant: {spread: {damping: 1.1}}", "plant.spread.damping", "0 <= spread <= 1"),
        ("plant: {links: {com: [0.1, 0.3, 0.1]}}", "plant.links.com", "0 < com < 0.203"),
        ("sensors: {wrench_bias: [1, -1, 0]}", "sensors.wrench_bias[1]", ">= 0"),
        ("fdi: {max_joint_faults: 3}", "fdi.max_joint_faults", "from 1 to plant.arms (2)"),
        ("fdi: {criterion: x}", "fdi.criterion", "joint, paper, or null"),
        ("link: {faults: [{delay: 0}]}", "link.faults[0].delay", "an integer >= 1"),
        ("link: {status_channel: COOPFT_SERVO_COMMAND}", "link.status_channel", None),
        ("faults: [{arm: 3}]", "faults[0].arm", "1..2"),
        ("lcm_url: udpm://10.0.0.1:7667", "lcm_url", "multicast GROUP"),
    ],
)
def test_each_section_names_the_dotted_path(text, field, allowed):
    with pytest.raises(S.ScenarioError) as e:
        S.load_scenario(overrides=[text])
    assert e.value.field == field, str(e.value)
    assert allowed is None or allowed in str(e.value)


@pytest.mark.parametrize(
    "text, field, words",
    [
        ("plant: {friction: {bogus: 1}}", "plant.friction.bogus", "viscous, coulomb, static, stribeck_velocity"),
        ("link: {faults: [{bogus: 1}]}", "link.faults[0].bogus", "kind, onset, clear, delay"),
        ("plant: {arms: 2.0}", "plant.arms", "must be an integer"),
        ("trajectory: {duration: '3'}", "trajectory.duration", "must be a number"),
        ("plant: {friction: {coulomb: [1, x, 2]}}", "plant.friction.coulomb[1]", "must be a number"),
        ("hardware: 1", "hardware", "true or false"),
    ],
)
def test_unknown_keys_and_wrong_types_name_the_dotted_path(text, field, words):
    """The document check that runs before yaml_load_typed (which would read 2.0 as 2 and '3' as 3.0)."""
    with pytest.raises(S.ScenarioError) as e:
        S.load_scenario(overrides=[text])
    assert e.value.field == field and words in str(e.value), str(e.value)
