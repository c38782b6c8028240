"""A run's log as self-describing tables: ``log.parquet`` (one row per control tick, named columns with
units) and ``transitions.parquet`` (one row per supervisor transition), and :func:`load_run` to read a
run directory back.

The column names, units and meanings are :func:`log_columns` (docs/logs.md is generated from it, and
tests/test_run_log.py checks it is current). Simulated and hardware runs write the same columns; what a
hardware run cannot know (the plant's true state) is NaN there. Each column's unit and description
travel in the Parquet field metadata (``unit``, ``description``), and the file's metadata names the
schema version, the run id, the number of arms and the control period.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from coopft_drake.control.modes import JointStatus, Phase
from coopft_drake.scenario import JOINTS_PER_ARM, Scenario, load_scenario

LOG_SCHEMA_VERSION = "1"
"""Version of the log.parquet / transitions.parquet layout (file metadata ``coopft_log_schema``)."""


@dataclass(frozen=True)
class Column:
    """One column of log.parquet."""

    name: str
    unit: str
    description: str
    kind: str = "float64"
    """``float64`` or ``string``."""


def _joint_columns(num_arms: int, suffix: str, unit: str, what: str) -> list:
    return [
        Column(f"arm{a}_joint{j}_{suffix}", unit, f"{what}, arm {a} joint {j}")
        for a in range(1, num_arms + 1)
        for j in range(1, JOINTS_PER_ARM + 1)
    ]


def log_columns(num_arms: int) -> list:
    """The columns of log.parquet for ``num_arms`` arms, in file order (arms and joints counted from 1,
    as in the summaries)."""
    cols = [Column("time", "s", "control tick time")]
    cols += _joint_columns(num_arms, "position_measured", "rad", "encoder reading (after sensor faults)")
    cols += _joint_columns(num_arms, "velocity_estimated", "rad/s", "adaptive-window velocity estimate")
    carried = "; in a wrong angle reading's first ticks, the last one carried on (fdi.alarm_jump)"
    substituted = "after the kinematic FDI's substitution (§5.1)" + carried
    cols += _joint_columns(num_arms, "position_corrected", "rad", "reading " + substituted)
    cols += _joint_columns(num_arms, "velocity_corrected", "rad/s", "velocity " + substituted)
    cols += _joint_columns(num_arms, "torque_commanded", "N m", "controller torque command")
    cols += _joint_columns(num_arms, "residual", "N m", "neural FDI residual: measured minus predicted torque (§4.2)")
    cols += _joint_columns(num_arms, "position_true", "rad", "true joint angle (simulation; NaN on hardware)")
    cols += _joint_columns(num_arms, "velocity_true", "rad/s", "true joint velocity (simulation; NaN on hardware)")
    for a in range(1, num_arms + 1):
        for axis, unit in (("fx", "N"), ("fy", "N"), ("mz", "N m")):
            cols.append(Column(f"arm{a}_wrench_{axis}", unit, f"wrist F/T reading {axis}, arm {a}, sensor axes"))
    for suffix, what in (
        ("", "load pose estimated from the measured joints (eq 4, mean over arms)"),
        ("_desired", "desired load pose of the active plan"),
        ("_true", "true load pose (simulation; NaN on hardware)"),
    ):
        cols += [
            Column(f"load_x{suffix}", "m", f"{what}, x"),
            Column(f"load_y{suffix}", "m", f"{what}, y"),
            Column(f"load_theta{suffix}", "rad", f"{what}, orientation"),
        ]
    cols.append(Column("squeeze_force", "N", "largest compression among the grasps (measured)"))
    cols.append(Column("supervisor_phase", "", "controller phase: " + ", ".join(p.name.lower() for p in Phase), "string"))
    cols += [
        Column(f"arm{a}_joint{j}_status", "", "joint status: " + ", ".join(s.name.lower() for s in JointStatus), "string")
        for a in range(1, num_arms + 1)
        for j in range(1, JOINTS_PER_ARM + 1)
    ]
    cols.append(
        Column("declared_faults", "", "faults declared so far, e.g. 'FSJF arm 1 joint 1; JPF arm 2 joint 3'", "string")
    )
    return cols


TRANSITION_COLUMNS = (
    Column("time", "s", "time of the transition"),
    Column(
        "event",
        "",
        "what happened (passive, locked, brake, release, test, cancelled, stopped; alarm with the hedge;"
        " search on lost tracking or a joint over its speed limit; check, the sensor check)",
        "string",
    ),
    Column("controller", "", "the law in force afterwards", "string"),
    Column("strategy", "", "replanning strategy of a joint-fault reaction", "string"),
    Column("fault", "", "the fault acted on, e.g. 'FSJF arm 1 joint 1'", "string"),
    Column("reason", "", "why (a stop reason or an active test's outcome)", "string"),
)
"""The columns of transitions.parquet (from the summary's ``reconfigurations``)."""


def _at_ticks(t_ticks: np.ndarray, t_src: np.ndarray, values: np.ndarray, width: int) -> np.ndarray:
    """``values`` (sampled at ``t_src``) at the control ticks: the last sample at or before each tick."""
    if values is None or len(t_src) == 0:
        return np.full((len(t_ticks), width), np.nan)
    idx = np.clip(np.searchsorted(t_src, t_ticks + 1e-9, side="right") - 1, 0, len(t_src) - 1)
    return np.asarray(values, dtype=float).reshape(len(t_src), -1)[idx]


def _declared(joint_faults: np.ndarray, sensor_faults: np.ndarray, n: int) -> list:
    """Per row, the declared faults as text (the FDIs' outputs: declaration times, NaN while none)."""
    kinds = (("FSJF", joint_faults, 0), ("LJF", joint_faults, n), ("JPF", sensor_faults, 0), ("JVF", sensor_faults, n))
    out = []
    for k in range(len(joint_faults)):
        items = [
            f"{kind} arm {i // JOINTS_PER_ARM + 1} joint {i % JOINTS_PER_ARM + 1}"
            for kind, table, offset in kinds
            for i in range(n)
            if np.isfinite(table[k, offset + i])
        ]
        out.append("; ".join(items))
    return out


def log_table(data: dict, num_arms: int, *, run_id: str = "", period: float = float("nan")) -> pa.Table:
    """log.parquet's table from a run's log (:func:`coopft_drake.simulation.summary.collect_log`)."""
    n = JOINTS_PER_ARM * num_arms
    t = np.asarray(data["time"], dtype=float)
    N = len(t)

    def ticks(key, width):
        v = data.get(key)
        if v is None:
            return np.full((N, width), np.nan)
        return _at_ticks(t, np.asarray(data.get(f"{key}_time", t), dtype=float), np.asarray(v), width)

    values = {"time": t}

    def joints(suffix, block):
        for i in range(n):
            values[f"arm{i // 3 + 1}_joint{i % 3 + 1}_{suffix}"] = block[:, i]

    joints("position_measured", ticks("joint_position_measured", n))
    joints("velocity_estimated", ticks("joint_velocity_estimated", n))
    joints("position_corrected", ticks("joint_position_corrected", n))
    joints("velocity_corrected", ticks("joint_velocity_corrected", n))
    joints("torque_commanded", ticks("joint_torque_commanded", n))
    joints("residual", ticks("residual", n))
    truth = "true_time" in data and "v_true" in data
    t_true = np.asarray(data.get("true_time", []), dtype=float)
    joints("position_true", _at_ticks(t, t_true, data.get("q_true") if truth else None, n))
    joints("velocity_true", _at_ticks(t, t_true, data.get("v_true") if truth else None, n))
    h = ticks("wrist_wrench_measured", n)
    for i, axis in enumerate(("fx", "fy", "mz") * num_arms):
        values[f"arm{i // 3 + 1}_wrench_{axis}"] = h[:, i]
    measured = np.asarray(data.get("load_pose_measured", np.full((N, 3), np.nan)), dtype=float).reshape(N, 3)
    desired = ticks("load_desired", 9)[:, :3]
    true = _at_ticks(t, t_true, data.get("load_pose_true") if truth else None, 3)
    for suffix, block in (("", measured), ("_desired", desired), ("_true", true)):
        for k, axis in enumerate(("x", "y", "theta")):
            values[f"load_{axis}{suffix}"] = block[:, k]
    values["squeeze_force"] = np.asarray(data.get("squeeze_force", np.full(N, np.nan)), dtype=float).reshape(N)
    mode = ticks("supervisor_mode", 2 * n + 1)
    values["supervisor_phase"] = [Phase(int(p)).name.lower() if np.isfinite(p) else "" for p in mode[:, 0]]
    for i in range(n):
        values[f"arm{i // 3 + 1}_joint{i % 3 + 1}_status"] = [
            JointStatus(int(s)).name.lower() if np.isfinite(s) else "" for s in mode[:, 1 + i]
        ]
    values["declared_faults"] = _declared(ticks("joint_faults", 2 * n), ticks("sensor_faults", 2 * n), n)
    return _table(
        log_columns(num_arms), values, {"run_id": run_id, "num_arms": str(num_arms), "control_period": repr(float(period))}
    )


def transitions_table(summary: dict, *, run_id: str = "") -> pa.Table:
    """transitions.parquet's table: the summary's ``reconfigurations``, one row each."""
    rows = summary.get("reconfigurations") or []
    values = {c.name: [] for c in TRANSITION_COLUMNS}
    for r in rows:
        values["time"].append(float(r.get("time", np.nan)))
        for c in TRANSITION_COLUMNS[1:]:
            v = r.get(c.name)
            values[c.name].append("" if v is None else str(v))
    return _table(list(TRANSITION_COLUMNS), values, {"run_id": run_id})


def _table(columns: list, values: dict, metadata: dict) -> pa.Table:
    fields, arrays = [], []
    for c in columns:
        typ = pa.string() if c.kind == "string" else pa.float64()
        fields.append(pa.field(c.name, typ, metadata={"unit": c.unit, "description": c.description}))
        arrays.append(pa.array(values[c.name], type=typ))
    meta = {"coopft_log_schema": LOG_SCHEMA_VERSION, **{k: str(v) for k, v in metadata.items()}}
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))


def write_run_tables(directory: Path, data: dict, summary: dict, scenario: Scenario, run_id: str) -> None:
    """Writes log.parquet and transitions.parquet into ``directory``."""
    directory = Path(directory)
    pq.write_table(
        log_table(data, scenario.plant.arms, run_id=run_id, period=scenario.control.period), directory / "log.parquet"
    )
    pq.write_table(transitions_table(summary, run_id=run_id), directory / "transitions.parquet")


@dataclass(frozen=True)
class RunRecord:
    """A run directory read back (:func:`load_run`)."""

    directory: Path
    summary: dict
    scenario: Scenario
    log: pa.Table
    """log.parquet: one row per control tick (``log.schema.field(name).metadata`` holds unit and description)."""
    transitions: pa.Table
    """transitions.parquet: one row per supervisor transition."""

    def unit(self, column: str) -> str:
        """The unit of a log.parquet column ('' for dimensionless or text)."""
        return self.log.schema.field(column).metadata[b"unit"].decode()

    def column(self, name: str) -> np.ndarray:
        """One log.parquet column as a numpy array."""
        return self.log.column(name).to_numpy(zero_copy_only=False)

    def log_frame(self):
        """log.parquet as a pandas DataFrame."""
        return self.log.to_pandas()

    def transitions_frame(self):
        """transitions.parquet as a pandas DataFrame."""
        return self.transitions.to_pandas()


def load_run(directory) -> RunRecord:
    """Reads a run directory written by ``coopft simulate`` (or a hardware run, or ``coopft lcmlog``):
    summary.json, scenario.yaml, log.parquet and transitions.parquet.

    Raises:
        FileNotFoundError: naming the missing file (summary.json marks a complete set).
    """
    d = Path(directory)
    for name in ("summary.json", "log.parquet"):
        if not (d / name).is_file():
            raise FileNotFoundError(f"{d / name}: not a complete coopft run directory (missing {name})")
    summary = json.loads((d / "summary.json").read_text())
    scenario = load_scenario(d / "scenario.yaml") if (d / "scenario.yaml").is_file() else Scenario()
    log = pq.read_table(d / "log.parquet")
    version = (log.schema.metadata or {}).get(b"coopft_log_schema", b"").decode()
    if version != LOG_SCHEMA_VERSION:
        raise ValueError(f"{d / 'log.parquet'}: log schema {version!r}, this coopft_drake reads {LOG_SCHEMA_VERSION!r}")
    transitions = pq.read_table(d / "transitions.parquet") if (d / "transitions.parquet").is_file() else transitions_table({})
    return RunRecord(d, summary, scenario, log, transitions)


def schema_markdown(num_arms: int = 2) -> str:
    """docs/logs.md: the log.parquet and transitions.parquet columns (``python -m
    coopft_drake.simulation.run_log > docs/logs.md`` regenerates it)."""
    lines = [
        "# Run logs: log.parquet and transitions.parquet",
        "",
        "Every run directory (`coopft simulate --out DIR`, a hardware run, `coopft lcmlog`) holds",
        "`log.parquet`, one row per control tick, and `transitions.parquet`, one row per supervisor transition.",
        "Read them with `coopft_drake.load_run(DIR)` (a `RunRecord`: `.summary`, `.scenario`, `.log` and",
        "`.transitions` as pyarrow tables, `.log_frame()` / `.transitions_frame()` as pandas DataFrames,",
        "`.unit(column)`), or with any Parquet reader. Each field's `unit` and `description` are in the",
        "Parquet field metadata; the file metadata holds `coopft_log_schema` (this layout: "
        f"{LOG_SCHEMA_VERSION}), `run_id`, `num_arms` and `control_period`.",
        "",
        "Arms and joints are counted from 1. Columns marked *(simulation)* are NaN in hardware runs.",
        f"`log.npz` keeps the raw arrays. This page is generated by `schema_markdown()` for {num_arms} arms",
        "(`arm{a}_joint{j}_*` repeat for every arm and joint); tests/test_run_log.py checks it is current.",
        "",
        "A directory converted from an `lcm-logger` recording (`coopft lcmlog`) holds what crosses the bus:",
        "[training_from_runs.md](training_from_runs.md) lists what is NaN or empty there, and how to train",
        "detectors from run directories (`coopft train --from-runs`, the `faults.yaml` sidecar).",
        "",
        "## log.parquet",
        "",
        "| column | unit | meaning |",
        "|---|---|---|",
    ]
    lines += [f"| `{c.name}` | {c.unit or '-'} | {c.description} |" for c in log_columns(num_arms)]
    lines += ["", "## transitions.parquet", "", "| column | unit | meaning |", "|---|---|---|"]
    lines += [f"| `{c.name}` | {c.unit or '-'} | {c.description} |" for c in TRANSITION_COLUMNS]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(schema_markdown(), end="")
