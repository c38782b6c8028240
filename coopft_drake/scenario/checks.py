"""ScenarioError and the value checks the configs' ``validate`` methods share.

Each check raises :class:`ScenarioError` naming the dotted field path (``faults[0].onset``) and what
would be accepted. The checks look at values only: the field types are checked once, on the YAML
document, when a scenario is read (coopft_drake.scenario.loading), before ``yaml_load_typed`` builds
the tree; a config built in Python is trusted to hold the annotated types.
"""

import dataclasses
import math
import typing

MAX_MESSAGE_VALUE = 80
"""Characters of an offending value an error message shows (the rest is cut)."""


class ScenarioError(ValueError):
    """Invalid scenario input. ``field`` is the dotted key path, ``allowed`` what would be accepted."""

    def __init__(self, field_name: str, problem: str, allowed: typing.Optional[str] = None):
        self.field = field_name
        self.problem = problem
        self.allowed = allowed
        msg = f"scenario field '{field_name}': {problem}"
        if allowed:
            msg += f" (allowed: {allowed})"
        super().__init__(msg)

    def __reduce__(self):  # picklable, so an error raised in a campaign worker process reaches the parent
        return (ScenarioError, (self.field, self.problem, self.allowed))


def short(value) -> str:
    """repr(value) cut to MAX_MESSAGE_VALUE characters (error messages stay one readable line)."""
    text = repr(value)
    return text if len(text) <= MAX_MESSAGE_VALUE else text[: MAX_MESSAGE_VALUE - 3] + "..."


def join(path: str, name: str) -> str:
    """The dotted path of field ``name`` of the config at ``path`` ("" is the scenario itself)."""
    return f"{path}.{name}" if path else name


def choice(default, allowed: tuple, noun: str, *, null: typing.Optional[str] = None):
    """A string field that takes one of ``allowed`` (checked by :func:`check_choices`, which reports an
    unknown value as "unknown NOUN 'value'"). ``null``: what a null value means, for an Optional field."""
    text = ", ".join(allowed) + (f", or null ({null})" if null else "")
    return dataclasses.field(default=default, metadata={"allowed": tuple(allowed), "noun": noun, "allowed_text": text})


def allowed_values(config_class, name: str) -> tuple:
    """The values field ``name`` of ``config_class`` takes (declared with :func:`choice`)."""
    return next(f for f in dataclasses.fields(config_class) if f.name == name).metadata["allowed"]


def check_choices(config, path: str) -> None:
    """Every :func:`choice` field of ``config`` holds one of its allowed values (or null where allowed)."""
    for f in dataclasses.fields(config):
        if "allowed" not in f.metadata:
            continue
        value = getattr(config, f.name)
        if value is None and f.default is None:
            continue
        if value not in f.metadata["allowed"]:
            raise ScenarioError(join(path, f.name), f"unknown {f.metadata['noun']} {short(value)}", f.metadata["allowed_text"])


def finite(path: str, value, *, positive=False, nonnegative=False) -> None:
    """``value`` is a finite number (and > 0 or >= 0 if asked)."""
    if not math.isfinite(value):
        raise ScenarioError(path, f"must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ScenarioError(path, f"must be > 0, got {value!r}", "> 0")
    if nonnegative and value < 0:
        raise ScenarioError(path, f"must be >= 0, got {value!r}", ">= 0")


def vector(path: str, values, length: typing.Optional[int]) -> None:
    """``values`` has ``length`` finite entries (any number if ``length`` is None)."""
    if length is not None and len(values) != length:
        raise ScenarioError(path, f"needs {length} values, got {len(values)}")
    for i, v in enumerate(values):
        finite(f"{path}[{i}]", v)


def nonnegative_vector(path: str, values, length: int) -> None:
    """``values`` has ``length`` finite entries, each >= 0."""
    vector(path, values, length)
    for i, v in enumerate(values):
        if v < 0:
            raise ScenarioError(f"{path}[{i}]", f"must be >= 0, got {v!r}", ">= 0")


def integer_in(
    path: str, value: int, low: int, high: typing.Optional[int] = None, allowed: typing.Optional[str] = None
) -> None:
    """``low <= value`` (and ``<= high``); ``allowed`` overrides the default description of the range."""
    if value < low or (high is not None and value > high):
        text = allowed or (f"an integer >= {low}" if high is None else f"an integer from {low} to {high}")
        raise ScenarioError(path, f"got {short(value)}", text)
