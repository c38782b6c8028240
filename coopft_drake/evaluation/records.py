"""Per-run records of a campaign as one flat table (``records.parquet``, one row per run).

The counted columns (``detected``, ``isolated``, ``declared_before_onset``, ``detection_delay``, the first
declaration's kind/arm/joint) come from coopft_drake.evaluation.counting, so the rows add up to the table.
Lists (every declaration, every reconfiguration) are kept as JSON text columns.
"""

import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from coopft_drake.evaluation import counting

SCHEMA = pa.schema(
    [
        ("set", pa.int32()),
        ("run", pa.int32()),
        ("seed", pa.int64()),
        ("load_mass", pa.float64()),
        ("model_error", pa.float64()),
        ("duration", pa.float64()),
        ("fault_kind", pa.string()),
        ("fault_arm", pa.int32()),
        ("fault_joint", pa.int32()),
        ("onset", pa.float64()),
        ("fault_mode", pa.string()),
        ("fault_magnitude", pa.float64()),
        ("completed", pa.bool_()),
        ("diverged", pa.bool_()),
        ("error", pa.string()),
        ("detections", pa.int32()),
        ("detected", pa.bool_()),
        ("isolated", pa.bool_()),
        ("declared_before_onset", pa.bool_()),
        ("false_alarm", pa.bool_()),
        ("first_time", pa.float64()),
        ("first_kind", pa.string()),
        ("first_arm", pa.int32()),
        ("first_joint", pa.int32()),
        ("detection_delay", pa.float64()),
        ("final_position_error", pa.float64()),
        ("final_orientation_error", pa.float64()),
        ("max_stray_position", pa.float64()),
        ("max_stray_orientation", pa.float64()),
        ("max_squeeze_force", pa.float64()),
        ("wall_time", pa.float64()),
        ("detections_json", pa.string()),
        ("reconfigurations_json", pa.string()),
    ]
)


def flat_record(r: dict) -> dict:
    """One run's row (the SCHEMA columns)."""
    f = r["fault"] or {}
    first = counting.first_after_onset(r)
    fle = r.get("final_load_error") or {}
    stray = r.get("max_stray") or {}
    return {
        "set": r["set"],
        "run": r["run"],
        "seed": r["seed"],
        "load_mass": r["load_mass"],
        "model_error": r["model_error"],
        "duration": r["duration"],
        "fault_kind": f.get("kind"),
        "fault_arm": f.get("arm"),
        "fault_joint": f.get("joint"),
        "onset": f.get("onset"),
        "fault_mode": f.get("mode"),
        "fault_magnitude": f.get("magnitude"),
        "completed": bool(r.get("completed")),
        "diverged": bool(r.get("diverged")),
        "error": r.get("error"),
        "detections": len(r["detections"]),
        "detected": None if r["fault"] is None else first is not None,
        "isolated": None if r["fault"] is None else counting.is_isolated(r),
        "declared_before_onset": None if r["fault"] is None else counting.declared_before_onset(r),
        "false_alarm": bool(r["detections"]) if r["fault"] is None else counting.declared_before_onset(r),
        "first_time": None if first is None else first["time"],
        "first_kind": None if first is None else first["kind"],
        "first_arm": None if first is None else first["arm"],
        "first_joint": None if first is None else first["joint"],
        "detection_delay": None if first is None else first["time"] - f["onset"],
        "final_position_error": fle.get("position"),
        "final_orientation_error": fle.get("orientation"),
        "max_stray_position": stray.get("position"),
        "max_stray_orientation": stray.get("orientation"),
        "max_squeeze_force": r.get("max_squeeze_force"),
        "wall_time": r.get("wall_time"),
        "detections_json": json.dumps(r["detections"]),
        "reconfigurations_json": json.dumps(r.get("reconfigurations") or []),
    }


def records_table(records: list) -> pa.Table:
    rows = [flat_record(r) for r in sorted(records, key=lambda r: (r["set"], r["run"]))]
    return pa.Table.from_pylist(rows, schema=SCHEMA)


def write_parquet(records: list, path) -> None:
    """``records.parquet`` at ``path`` (through a temporary file and os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(records_table(records), tmp)
    os.replace(tmp, path)


def read_parquet(path) -> list:
    """The rows of a records.parquet as dicts (in set, run order)."""
    return pq.read_table(path).to_pylist()
