"""The scenario key reference (docs/scenario.md), generated from the dataclasses and the docstrings beside
their fields, so it cannot drift from what the loader accepts (tests/test_scenario_reference.py checks the
committed page is current). Regenerate with ``.venv/bin/python -m coopft_drake.scenario.reference >
docs/scenario.md``."""

import ast
import dataclasses
import inspect
import textwrap
import typing

from coopft_drake.scenario.tree import Scenario


def field_docs(cls: type) -> dict:
    """{field name: the docstring written right after the field} of a dataclass."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    out = {}
    for node, nxt in zip(body, body[1:] + [None], strict=True):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str):
                out[node.target.id] = " ".join(inspect.cleandoc(nxt.value.value).split())
    return out


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin in (list, tuple):
        args = typing.get_args(tp)
        return f"list of {_type_name(args[0])}" if args else "list"
    if origin is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return f"{_type_name(args[0])} or null"
    return getattr(tp, "__name__", str(tp))


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _yaml_value(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_yaml_value(x) for x in v) + "]"
    return str(v)


def _rows(cls: type, prefix: str) -> list:
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    rows, sections = [], []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        key = f"{prefix}{f.name}"
        inner = typing.get_args(tp)[0] if typing.get_origin(tp) in (list, tuple) and typing.get_args(tp) else None
        if dataclasses.is_dataclass(tp):
            rows.append((key, "mapping", "", docs.get(f.name, "")))
            sections.append((key, tp, f"{key}."))
        elif inner is not None and dataclasses.is_dataclass(inner):
            rows.append((key, f"list of {inner.__name__}", "[]", docs.get(f.name, "")))
            sections.append((f"{key}[i]", inner, f"{key}[i]."))
        else:
            rows.append((key, _type_name(tp), _yaml_value(_default(f)), docs.get(f.name, "")))
    return rows, sections


def reference_markdown() -> str:
    """The whole key reference as Markdown: one table per config, in tree order."""
    lines = [
        "# Scenario keys",
        "",
        "Every key is optional. A scenario file (`--scenario FILE` or `--scenario-name NAME`) is read over the",
        "defaults below, then each `--set YAML` in order. Unknown keys, wrong types and out-of-range values",
        "exit with code 2 and name the dotted key. This page is generated from the dataclasses in",
        "`coopft_drake/scenario/` (`python -m coopft_drake.scenario.reference > docs/scenario.md`).",
        "",
    ]
    queue = [("(top level)", Scenario, "")]
    while queue:
        title, cls, prefix = queue.pop(0)
        rows, sections = _rows(cls, prefix)
        doc = " ".join(inspect.cleandoc(cls.__doc__ or "").split())
        lines += [f"## `{title}` ({cls.__name__})", "", doc, "", "| key | type | default | meaning |", "|---|---|---|---|"]
        lines += [
            f"| `{k}` | {t} | `{d}` | {m.replace('|', '/')} |" if d != "" else f"| `{k}` | {t} | | {m} |"
            for k, t, d, m in rows
        ]
        lines.append("")
        queue += sections
    return "\n".join(lines)


if __name__ == "__main__":
    print(reference_markdown(), end="")
