"""How Table 1 is counted from per-run records (SPEC §5): pure functions, no I/O.

A record is a dict with at least ``fault`` (None for a fault-free run, else a dict with ``kind``, ``arm``,
``joint``, ``onset``) and ``detections`` (the run's declarations, ``[{"time", "kind", "arm", "joint"}]``).
Everything is recomputed from the declarations, so a run that failed (no declarations) counts as not
detected, and the counts do not depend on the order of the records.

- detected: a faulty run with a declaration at or after the onset;
- isolated: the first declaration at or after the onset names the injected kind, arm and joint;
- false alarm: a declaration in a fault-free run (rate over the fault-free runs); declarations before
  the onset in faulty runs are counted separately (``declarations_before_onset``);
- MTD: mean of (first declaration at or after the onset - onset) over the detected runs;
- at goal: the load ends within GOAL_TOLERANCE of the pose it was finally sent to (the goal, or after an
  LJF the nearest goal reachable with the joint locked), not safe-stopped. Meaningful only when runs last
  long enough for the (replanned) motion to end (``coopft evaluate --duration``).
"""

import math

KINDS = ("FSJF", "LJF", "JPF", "JVF")
NOT_DETECTED = "none"
ONSET_TOLERANCE = 1e-9
"""[s] a declaration this close before the onset counts as at the onset (float round-off of tick times)."""
GOAL_TOLERANCE = (5e-3, 0.02)
"""[m, rad] the load counts as at the goal within this final position and orientation error."""


def at_goal(record: dict) -> bool:
    """The run ended with the load at the pose it was finally sent to (module docstring)."""
    e = record.get("final_load_error") or {}
    pos, ori = e.get("position"), e.get("orientation")
    stopped = any(r.get("controller") == "stopped" for r in record.get("reconfigurations") or [])
    if pos is None or ori is None or stopped or record.get("diverged"):
        return False
    return bool(pos <= GOAL_TOLERANCE[0] and ori <= GOAL_TOLERANCE[1])


def first_after_onset(record: dict) -> dict | None:
    """The first declaration at or after the fault onset, or None (also None for a fault-free run)."""
    fault = record["fault"]
    if fault is None:
        return None
    after = [d for d in record["detections"] if d["time"] >= fault["onset"] - ONSET_TOLERANCE]
    return min(after, key=lambda d: d["time"]) if after else None


def is_isolated(record: dict) -> bool:
    first = first_after_onset(record)
    f = record["fault"]
    return first is not None and (first["kind"], first["arm"], first["joint"]) == (f["kind"], f["arm"], f["joint"])


def declared_before_onset(record: dict) -> bool:
    f = record["fault"]
    return f is not None and any(d["time"] < f["onset"] - ONSET_TOLERANCE for d in record["detections"])


def _mean(values: list) -> float | None:
    return math.fsum(values) / len(values) if values else None


def rates(faulty: list, fault_free: list) -> dict:
    """Detection, isolation, false-alarm rates and MTD of a group of faulty and fault-free records."""
    firsts = [first_after_onset(r) for r in faulty]
    delays = [d["time"] - r["fault"]["onset"] for r, d in zip(faulty, firsts, strict=True) if d is not None]
    n = len(faulty)
    return {
        "faulty_runs": n,
        "fault_free_runs": len(fault_free),
        "detected": len(delays),
        "isolated": sum(is_isolated(r) for r in faulty),
        "false_alarms": sum(bool(r["detections"]) for r in fault_free),
        "detection_rate": len(delays) / n if n else None,
        "isolation_rate": sum(is_isolated(r) for r in faulty) / n if n else None,
        "false_alarm_rate": sum(bool(r["detections"]) for r in fault_free) / len(fault_free) if fault_free else None,
        "mtd": _mean(delays),
        "declarations_before_onset": sum(declared_before_onset(r) for r in faulty),
    }


def _group_rates(records: list) -> dict:
    r = rates(records, [])
    out = {k: r[k] for k in ("faulty_runs", "detected", "isolated", "detection_rate", "isolation_rate", "mtd")}
    n = sum(at_goal(x) for x in records)
    return out | {"at_goal": n, "at_goal_rate": n / len(records) if records else None}


def by_kind(records: list) -> dict:
    """{kind: counts} over the faulty records, kinds in the order FSJF, LJF, JPF, JVF (those present)."""
    faulty = [r for r in records if r["fault"] is not None]
    return {
        k: _group_rates([r for r in faulty if r["fault"]["kind"] == k])
        for k in KINDS
        if any(r["fault"]["kind"] == k for r in faulty)
    }


def by_joint(records: list) -> dict:
    """{"FSJF arm 1 joint 2": counts} over the faulty records, by kind, then arm, then joint."""
    faulty = [r for r in records if r["fault"] is not None]
    keys = sorted(
        {(r["fault"]["kind"], r["fault"]["arm"], r["fault"]["joint"]) for r in faulty},
        key=lambda k: (KINDS.index(k[0]) if k[0] in KINDS else len(KINDS), k[0], k[1], k[2]),
    )
    out = {}
    for kind, arm, joint in keys:
        rs = [r for r in faulty if (r["fault"]["kind"], r["fault"]["arm"], r["fault"]["joint"]) == (kind, arm, joint)]
        out[f"{kind} arm {arm} joint {joint}"] = _group_rates(rs)
    return out


def confusion(records: list) -> dict:
    """{injected kind: {declared kind or "none": runs}}: the kind of the first declaration at or after the
    onset against the injected kind (every declared kind column present, zeros included)."""
    faulty = [r for r in records if r["fault"] is not None]
    injected = [k for k in KINDS if any(r["fault"]["kind"] == k for r in faulty)]
    declared = sorted(
        {d["kind"] for r in faulty for d in [first_after_onset(r)] if d is not None} | set(injected), key=KINDS.index
    )
    out = {k: {c: 0 for c in (*declared, NOT_DETECTED)} for k in injected}
    for r in faulty:
        d = first_after_onset(r)
        out[r["fault"]["kind"]][NOT_DETECTED if d is None else d["kind"]] += 1
    return out


def detection_delays(records: list) -> dict:
    """{kind: [first declaration - onset, ...]} of the detected faulty runs (for the histogram)."""
    out = {}
    for r in records:
        d = first_after_onset(r)
        if d is not None:
            out.setdefault(r["fault"]["kind"], []).append(d["time"] - r["fault"]["onset"])
    return out


def set_table(records: list) -> dict:
    """One set's Table 1 row (SPEC table.json fields) and its breakdowns."""
    faulty = [r for r in records if r["fault"] is not None]
    free = [r for r in records if r["fault"] is None]
    row = rates(faulty, free)
    return {
        **row,
        "by_kind": by_kind(records),
        "by_joint": by_joint(records),
        "confusion": confusion(records),
        "failed_runs": sum(r.get("error") is not None for r in records),
        "diverged_runs": sum(bool(r.get("diverged")) for r in records),
    }
