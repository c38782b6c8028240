"""How Table 1 is counted from per-run records (docs/interface.md §4): pure functions, no I/O.

A record is a dict with at least ``fault`` (None for a fault-free run, else a dict with ``kind``, ``arm``,
``joint``, ``onset``) and ``detections`` (the run's declarations, ``[{"time", "kind", "arm", "joint"}]``).
Everything is recomputed from the declarations, so a run that failed (no declarations) counts as not
detected, and the counts do not depend on the order of the records.

- detected: a faulty run with a declaration at or after the onset;
- isolated: the first declaration at or after the onset names the injected kind, arm and joint;
- false alarm: a declaration in a fault-free run (rate over the fault-free runs); declarations before
  the onset in faulty runs are counted separately (``declarations_before_onset``);
- MTD: mean of (first declaration at or after the onset - onset) over the detected runs;
- confirmed isolation: the first declaration the supervisor reconfigured with at or after the onset (the
  first ``reconfigurations`` entry that answers a fault: after an active test the kind, arm and joint the
  test confirmed or corrected, without one the FDI's declaration as switched on; a sensor fault's
  estimated reading) names the injected kind, arm and joint; ``time_to_confirmed_isolation`` is its time
  - onset (mean over the runs that have one). A declaration an active test cancelled is no confirmed
  isolation; ``false_alarms_cancelled`` counts the fault-free runs where that happened and
  ``false_reconfigurations`` those where the supervisor still reconfigured;
- the hedge (``hedge: true``): ``hedges_fault_free`` counts the fault-free runs where an alarm braked the
  chain, ``hedges_before_onset`` the faulty runs where one did before the onset; ``mean_time_to_first_brake``
  is the mean of (first brake command at or after the onset - onset), an alarm's or a declaration's,
  over the runs that have one (what bounds how far the load strays);
- the sensor check (``fdi.sensor_check``): ``checks_fault_free`` counts the fault-free runs where one
  braked the chain, ``checks_before_onset`` the faulty runs where one did before the onset;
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


def answered_faults(record: dict) -> list:
    """{"time", "kind", "arm", "joint"} of every ``reconfigurations`` entry that answers a fault (the
    supervisor's reconfiguration for it, module docstring), in time order."""
    out = []
    for r in sorted(record.get("reconfigurations") or [], key=lambda r: r["time"]):
        if r.get("fault"):
            kind, _, arm, _, joint = r["fault"].split()
            out.append({"time": r["time"], "kind": kind, "arm": int(arm), "joint": int(joint)})
    return out


def confirmed_isolation(record: dict) -> dict | None:
    """{"time", "kind", "arm", "joint"} of the first reconfiguration at or after the onset (any time for a
    fault-free run) that answers a fault (module docstring), or None."""
    fault = record["fault"]
    t0 = -math.inf if fault is None else fault["onset"] - ONSET_TOLERANCE
    return next((a for a in answered_faults(record) if a["time"] >= t0), None)


def time_to_confirmed_isolation(record: dict) -> float | None:
    """[s] from the onset to the confirmed isolation (None: none, or a fault-free run)."""
    c = confirmed_isolation(record)
    return None if c is None or record["fault"] is None else c["time"] - record["fault"]["onset"]


def is_isolated_confirmed(record: dict) -> bool:
    c, f = confirmed_isolation(record), record["fault"]
    return c is not None and f is not None and (c["kind"], c["arm"], c["joint"]) == (f["kind"], f["arm"], f["joint"])


def cancelled(record: dict) -> bool:
    """An active test cancelled a declaration of this run (found every joint healthy)."""
    return any(r.get("event") == "cancelled" for r in record.get("reconfigurations") or [])


def _had_event(record: dict, event: str, before: float) -> bool:
    return any(r.get("event") == event and r["time"] < before for r in record.get("reconfigurations") or [])


def hedged(record: dict, before: float = math.inf) -> bool:
    """The hedge braked on an alarm in this run (before ``before`` [s])."""
    return _had_event(record, "alarm", before)


def checked(record: dict, before: float = math.inf) -> bool:
    """A sensor check braked the chain in this run (before ``before`` [s])."""
    return _had_event(record, "check", before)


BRAKING_EVENTS = ("alarm", "search", "check", "brake", "test", "stopped")
"""``reconfigurations[].event`` after which every brake is (still) commanded; any other event releases."""


def time_to_first_brake(record: dict) -> float | None:
    """[s] from the onset to the first brake command at or after it (an alarm's or a declaration's); 0 when
    the chain was already braked at the onset (a hedge's test under way); None when there is none or the
    run is fault-free."""
    f = record["fault"]
    if f is None:
        return None
    t0 = f["onset"] - ONSET_TOLERANCE
    braked = False
    for r in sorted(record.get("reconfigurations") or [], key=lambda r: r["time"]):
        if r["time"] >= t0:
            if braked:
                return 0.0
            if r.get("event") in ("alarm", "search", "check", "brake"):
                return r["time"] - f["onset"]
        braked = r.get("event") in BRAKING_EVENTS
    return 0.0 if braked else None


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
    confirmed = sum(is_isolated_confirmed(r) for r in faulty)
    times = [t for t in map(time_to_confirmed_isolation, faulty) if t is not None]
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
        "isolated_confirmed": confirmed,
        "isolation_rate_confirmed": confirmed / n if n else None,
        "mean_time_to_confirmed_isolation": _mean(times),
        "false_alarms_cancelled": sum(cancelled(r) for r in fault_free),
        "false_reconfigurations": sum(confirmed_isolation(r) is not None for r in fault_free),
        "hedges_fault_free": sum(hedged(r) for r in fault_free),
        "hedges_before_onset": sum(hedged(r, r["fault"]["onset"] - ONSET_TOLERANCE) for r in faulty),
        "checks_fault_free": sum(checked(r) for r in fault_free),
        "checks_before_onset": sum(checked(r, r["fault"]["onset"] - ONSET_TOLERANCE) for r in faulty),
        "mean_time_to_first_brake": _mean([t for t in map(time_to_first_brake, faulty) if t is not None]),
    }


def _group_rates(records: list) -> dict:
    r = rates(records, [])
    keys = ("faulty_runs", "detected", "isolated", "detection_rate", "isolation_rate", "mtd")
    keys += ("isolated_confirmed", "isolation_rate_confirmed", "mean_time_to_confirmed_isolation")
    out = {k: r[k] for k in keys}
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
    """One set's Table 1 row (the table.json fields of docs/interface.md §3) and its breakdowns."""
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
