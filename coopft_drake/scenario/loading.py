"""Reading scenarios: YAML text (bounded in size and alias expansion) -> a checked document -> the
Scenario tree (``yaml_load_typed``) -> validated; the shipped scenario files; dumping.

The document is checked before ``yaml_load_typed`` sees it, because drake's loader names no field path
and coerces what a user most likely mistyped (``'1'`` into a float field reads 1.0, ``1.0`` into an int
field reads 1): :func:`check_document` refuses unknown keys and wrong types by dotted path, with the
allowed keys. That is the one type check; the configs' ``validate`` methods then check values only.
"""

import dataclasses
import importlib.resources
import re
import typing
from pathlib import Path

import yaml as pyyaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from coopft_drake.scenario.checks import MAX_MESSAGE_VALUE, ScenarioError, short
from coopft_drake.scenario.tree import Scenario

MAX_YAML_BYTES = 1_000_000
"""Largest scenario file or override text [bytes] (a scenario is a few kB)."""
MAX_YAML_NODES = 200_000
"""Most nodes a scenario document may expand to once YAML aliases are followed (a billion-laughs alias
bomb of under 1 kB expands to millions)."""


def shipped_scenarios() -> dict:
    """{name: one-line description} of the scenarios shipped with the package (``scenarios/NAME.yaml``;
    the description is the first sentence of the file's leading comment)."""
    out = {}
    for entry in sorted(importlib.resources.files("coopft_drake.scenarios").iterdir(), key=lambda e: e.name):
        if not entry.name.endswith(".yaml"):
            continue
        comment = []
        for line in entry.read_text().splitlines():
            if not line.startswith("#"):
                break
            comment.append(line.lstrip("#").strip())
        text = " ".join(comment) or "(no description)"
        end = text.find(". ")
        out[entry.name[: -len(".yaml")]] = text if end < 0 else text[: end + 1]
    return out


def shipped_scenario_text(name: str) -> str:
    """The text of the scenario shipped with the package as ``scenarios/NAME.yaml``.

    Raises:
        ScenarioError: no such scenario (naming ``--scenario-name`` and the shipped names).
    """
    names = shipped_scenarios()
    if name not in names:
        raise ScenarioError("--scenario-name", f"no shipped scenario {name!r}", ", ".join(names))
    return (importlib.resources.files("coopft_drake.scenarios") / f"{name}.yaml").read_text()


DEFAULT_SCENARIO_YAML = shipped_scenario_text("fig3_fsjf")
"""The embedded default of `coopft simulate` and `coopft diagram` (docs/interface.md §1): the paper's Figs 3-5 case, a
free-swinging joint fault at joint 1 of arm 1 from t = 1 s with the 0.45 kg load (scenarios/fig3_fsjf.yaml,
read from the package: one copy)."""


def default_scenario() -> Scenario:
    """The embedded default scenario (DEFAULT_SCENARIO_YAML). ``Scenario()`` itself is fault-free: an
    absent ``faults`` key means no faults."""
    return load_scenario(overrides=[DEFAULT_SCENARIO_YAML])


def load_scenario(filename: typing.Union[str, Path, None] = None, overrides: typing.Sequence[str] = ()) -> Scenario:
    """Loads the default scenario, then ``filename``, then each override YAML text, and validates.

    Raises:
        ScenarioError: unreadable file, unknown key, wrong type, or a value out of range.
    """
    scenario = Scenario()
    if filename is not None:
        path = Path(filename)
        if not path.is_file():
            raise ScenarioError("--scenario", f"cannot read file {str(path)!r}", "a readable YAML file")
        scenario = _load_checked(scenario, text=_read_text(str(path)), source=str(path))
    for text in overrides:
        scenario = _load_checked(scenario, text=text, source="override")
    scenario.validate()
    return scenario


def override_paths(text: str, source: str = "override") -> set:
    """The dotted paths of the keys an override text sets (``plant.arms``, ``faults``: a list counts as a
    whole), read and checked as :func:`load_scenario` reads it."""
    raw = _parse_yaml(text, source)
    if raw is None:
        return set()
    if not isinstance(raw, dict):
        raise ScenarioError(source, "the document must be a mapping of scenario keys", _schema_keys(Scenario))
    check_document(raw, Scenario)

    def paths(doc: dict, prefix: str):
        for key, value in doc.items():
            yield prefix + key
            if isinstance(value, dict):
                yield from paths(value, f"{prefix}{key}.")

    return set(paths(raw, ""))


def dump_scenario(s: Scenario) -> str:
    """The scenario as YAML (every field, defaults included), e.g. to record next to a run's outputs."""
    return yaml_dump_typed(s)


def _load_checked(defaults: Scenario, *, text: str, source: str) -> Scenario:
    raw = _parse_yaml(text, source)
    if raw is None:
        return defaults
    if not isinstance(raw, dict):
        raise ScenarioError(source, "the document must be a mapping of scenario keys", _schema_keys(Scenario))
    check_document(raw, Scenario)
    try:  # the checked document, re-emitted by pyyaml (unambiguous numbers): drake reads what was checked
        return yaml_load_typed(data=pyyaml.safe_dump(raw, sort_keys=False), defaults=defaults)
    except Exception as e:  # yaml_load_typed raises RuntimeError/TypeError/ValueError with C++-style text
        raise ScenarioError(source, str(e).splitlines()[0][: 2 * MAX_MESSAGE_VALUE]) from None


def _read_text(filename: str) -> str:
    """A scenario file's text, or ScenarioError naming ``--scenario``."""
    path = Path(filename)
    try:
        if path.stat().st_size > MAX_YAML_BYTES:
            raise ScenarioError("--scenario", f"{str(path)!r} is larger than {MAX_YAML_BYTES} bytes", "a scenario of a few kB")
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise ScenarioError("--scenario", f"{str(path)!r} is not UTF-8 text ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise ScenarioError(
            "--scenario", f"cannot read file {str(path)!r} ({e.strerror or e})", "a readable YAML file"
        ) from None


def _yaml_loader():
    """pyyaml's SafeLoader with numbers as a user means them (YAML 1.2): ``1e-3`` is a float (YAML 1.1
    reads it as a string), and sexagesimal ``1:30`` is not the integer 90 but a string, so a number field
    rejects it by name."""

    class Loader(pyyaml.SafeLoader):
        pass

    Loader.yaml_implicit_resolvers = {
        first: [(tag, regexp) for tag, regexp in resolvers if tag not in ("tag:yaml.org,2002:float", "tag:yaml.org,2002:int")]
        for first, resolvers in pyyaml.SafeLoader.yaml_implicit_resolvers.items()
    }
    float_re = re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    )
    int_re = re.compile(r"^(?:[-+]?0b[0-1_]+|[-+]?0o?[0-7_]+|[-+]?(?:0|[1-9][0-9_]*)|[-+]?0x[0-9a-fA-F_]+)$")
    Loader.add_implicit_resolver("tag:yaml.org,2002:float", float_re, list("-+0123456789."))
    Loader.add_implicit_resolver("tag:yaml.org,2002:int", int_re, list("-+0123456789"))
    return Loader


def _expanded_size(node, memo: dict, budget: int) -> int:
    """Nodes of a composed YAML document with aliases followed (memoized, so a shared node costs one
    visit here however often it is referenced); stops counting past ``budget``."""
    key = id(node)
    if key in memo:
        return memo[key]
    memo[key] = 1  # a recursive alias counts once
    total = 1
    if isinstance(node.value, list):
        for item in node.value:
            for sub in item if isinstance(item, tuple) else (item,):
                total += _expanded_size(sub, memo, budget)
                if total > budget:
                    break
    memo[key] = total
    return total


def _parse_yaml(text: str, source: str):
    """The document of ``text`` (size- and alias-bounded), or ScenarioError naming ``source``."""
    if len(text.encode("utf-8", "replace")) > MAX_YAML_BYTES:
        raise ScenarioError(source, f"is larger than {MAX_YAML_BYTES} bytes", "a scenario of a few kB")
    loader = _yaml_loader()(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        if _expanded_size(node, {}, MAX_YAML_NODES) > MAX_YAML_NODES:
            raise ScenarioError(source, f"expands to more than {MAX_YAML_NODES} YAML nodes (aliases)", "a plain scenario")
        return loader.construct_document(node)
    except pyyaml.YAMLError as e:
        raise ScenarioError(source, f"not valid YAML: {str(e).splitlines()[0]}") from None
    except RecursionError:
        raise ScenarioError(source, "nests too deeply", "a plain scenario") from None
    finally:
        loader.dispose()


def _schema_keys(schema) -> str:
    return ", ".join(f.name for f in dataclasses.fields(schema))


def check_document(raw: dict, schema=Scenario, prefix: str = "") -> None:
    """Refuses unknown keys (naming the allowed ones) and values of the wrong type, by dotted path, in a
    parsed YAML mapping for the dataclass ``schema``; the types are the fields' annotations."""
    fields = {f.name: f for f in dataclasses.fields(schema)}
    for key, value in raw.items():
        path = f"{prefix}{key}"
        if key not in fields:
            raise ScenarioError(path, "unknown key", _schema_keys(schema))
        tp = fields[key].type
        sub = _dataclass_of(tp)
        if sub is None:
            _check_type(path, value, tp)
        elif typing.get_origin(tp) is list:
            if not isinstance(value, list):
                raise ScenarioError(path, f"must be a list of mappings ([] for none), got {short(value)}", _schema_keys(sub))
            for i, item in enumerate(value):
                if not isinstance(item, dict):
                    raise ScenarioError(f"{path}[{i}]", f"must be a mapping, got {short(item)}", _schema_keys(sub))
                check_document(item, sub, f"{path}[{i}].")
        elif isinstance(value, dict):
            check_document(value, sub, f"{path}.")
        else:
            raise ScenarioError(path, f"must be a mapping ({{}} for the defaults), got {short(value)}", _schema_keys(sub))


_TYPE_NAMES = {float: "a number", int: "an integer", str: "a string", bool: "true or false"}
_TYPE_TESTS = {
    float: lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    int: lambda v: isinstance(v, int) and not isinstance(v, bool),
    str: lambda v: isinstance(v, str),
    bool: lambda v: isinstance(v, bool),
}


def _check_type(path: str, value, tp) -> None:
    """Scalar and list-of-scalar type check with the field's path in the message."""
    if typing.get_origin(tp) is typing.Union:  # Optional[X]
        if value is None:
            return
        tp = [a for a in typing.get_args(tp) if a is not type(None)][0]
    if typing.get_origin(tp) is list:
        if not isinstance(value, list):
            raise ScenarioError(path, f"must be a list, got {short(value)}")
        for i, item in enumerate(value):
            _check_type(f"{path}[{i}]", item, typing.get_args(tp)[0])
        return
    test = _TYPE_TESTS.get(tp)
    if test is not None and not test(value):
        raise ScenarioError(path, f"must be {_TYPE_NAMES.get(tp, str(tp))}, got {short(value)}")


def _dataclass_of(tp) -> typing.Optional[type]:
    """The dataclass a field holds (directly or as list items), else None."""
    if typing.get_origin(tp) is list:
        tp = typing.get_args(tp)[0]
    return tp if dataclasses.is_dataclass(tp) else None
