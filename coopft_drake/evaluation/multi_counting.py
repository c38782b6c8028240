"""How the ``multi`` protocol (two faults per run) is counted from per-run records (docs/interface.md §4):
pure functions, no I/O.

A record carries ``faults`` (every injected fault, in onset order), ``detections`` (every declaration)
and ``reconfigurations`` (every supervisor transition). For the fault of rank k:

- detected: a declaration after its onset names it (kind, arm, joint);
- isolated: the first declaration after its onset that names no earlier fault names it;
- its detection delay: the first declaration naming it, minus its onset;
- confirmed isolation: the first reconfiguration after its onset that answers a fault naming no other
  injected fault already there (after an active test the fault it confirmed or corrected;
  :func:`coopft_drake.evaluation.counting.answered_faults`) names it: the supervisor's right answers to
  the other faults, earlier or later, in whatever order they fall at one tick, do not decide it, but an
  answer naming a later fault before that fault's onset does; its time to confirmed isolation: that
  reconfiguration's time minus its onset.

A spurious declaration names no injected fault; the table counts the runs with one after the first
reconfiguration (the first transition or substitution of any kind). Declarations include the FDI's
hypotheses that an active test later corrected or cancelled; a spurious reconfiguration, the
supervisor's answer to a fault that names no injected fault, is what the controller acted on, and the
table counts the runs with one after the first reconfiguration too. A run's task is feasible when the
joint faults leave the chain a reconfigured law (at least as many actuated joints as the load has
degrees of freedom, at most one locked joint per arm: the supervisor's own rule); it is completed when
the load ends at the pose it was finally sent to (:func:`coopft_drake.evaluation.counting.at_goal`).
"""

import math

from coopft_drake.evaluation.counting import ONSET_TOLERANCE, answered_faults, at_goal

RANKS = ("first", "second")
LOAD_DOF = 3


def _names(d: dict, f: dict) -> bool:
    return (d["kind"], d["arm"], d["joint"]) == (f["kind"], f["arm"], f["joint"])


def _after(record: dict, t: float) -> list:
    return sorted((d for d in record["detections"] if d["time"] >= t - ONSET_TOLERANCE), key=lambda d: d["time"])


def rank_outcome(record: dict, k: int) -> dict:
    """{"detected", "isolated", "delay", "confirmed", "confirmed_delay"} of the fault of rank k of a record."""
    faults = record["faults"]
    f = faults[k]
    after = _after(record, f["onset"])
    naming = [d for d in after if _names(d, f)]
    earlier = faults[:k]
    fresh = [d for d in after if not any(_names(d, e) for e in earlier)]
    others = faults[:k] + faults[k + 1 :]
    answered = [
        a
        for a in answered_faults(record)
        if a["time"] >= f["onset"] - ONSET_TOLERANCE
        and not any(_names(a, e) and a["time"] >= e["onset"] - ONSET_TOLERANCE for e in others)
    ]
    confirmed = bool(answered) and _names(answered[0], f)
    return {
        "detected": bool(naming),
        "isolated": bool(fresh) and _names(fresh[0], f),
        "delay": naming[0]["time"] - f["onset"] if naming else None,
        "confirmed": confirmed,
        "confirmed_delay": answered[0]["time"] - f["onset"] if confirmed else None,
    }


def _after_first_reconfiguration(record: dict, entries: list) -> int:
    """How many of ``entries`` (declarations or answered faults) name no injected fault, after the run's
    first reconfiguration."""
    reconf = [r["time"] for r in record.get("reconfigurations") or [] if r.get("time") is not None]
    if not reconf:
        return 0
    t0 = min(reconf)
    injected = record.get("faults") or []
    return sum(1 for d in entries if d["time"] > t0 + ONSET_TOLERANCE and not any(_names(d, f) for f in injected))


def spurious_after_first_reconfiguration(record: dict) -> int:
    """Declarations naming no injected fault, made after the run's first reconfiguration."""
    return _after_first_reconfiguration(record, record["detections"])


def spurious_reconfigurations(record: dict) -> int:
    """Reconfigurations answering a fault that names no injected fault, after the run's first reconfiguration."""
    return _after_first_reconfiguration(record, answered_faults(record))


def task_feasible(faults: list, num_joints: int = 6) -> bool:
    """The joint faults leave a reconfigured law: n_a >= the load's DOF and at most one locked joint per arm."""
    joint = [f for f in faults if f["kind"] in ("FSJF", "LJF")]
    locked_arms = [f["arm"] for f in joint if f["kind"] == "LJF"]
    return num_joints - len(joint) >= LOAD_DOF and len(locked_arms) == len(set(locked_arms))


def safe_stopped(record: dict) -> bool:
    return any(r.get("controller") == "stopped" or r.get("event") == "stopped" for r in record.get("reconfigurations") or [])


def _rate(n: int, d: int):
    return n / d if d else None


def multi_table(records: list) -> dict:
    """The ``multi`` block of one set's table: per rank detection, isolation (the first declaration's and
    the confirmed one) and MTD; spurious declarations and reconfigurations after the first
    reconfiguration; divergences, safe stops and task completion (feasible runs) or safe stop (infeasible
    ones); the same per pair category."""
    faulty = [r for r in records if len(r.get("faults") or []) >= 2]
    out = {"runs": len(faulty), "by_rank": {}}
    for k, rank in enumerate(RANKS):
        outcomes = [rank_outcome(r, k) for r in faulty]
        delays = [o["delay"] for o in outcomes if o["delay"] is not None]
        confirmed_delays = [o["confirmed_delay"] for o in outcomes if o["confirmed_delay"] is not None]
        out["by_rank"][rank] = {
            "detected": sum(o["detected"] for o in outcomes),
            "isolated": sum(o["isolated"] for o in outcomes),
            "isolated_confirmed": sum(o["confirmed"] for o in outcomes),
            "detection_rate": _rate(sum(o["detected"] for o in outcomes), len(faulty)),
            "isolation_rate": _rate(sum(o["isolated"] for o in outcomes), len(faulty)),
            "isolation_rate_confirmed": _rate(sum(o["confirmed"] for o in outcomes), len(faulty)),
            "mtd": math.fsum(delays) / len(delays) if delays else None,
            "mean_time_to_confirmed_isolation": math.fsum(confirmed_delays) / len(confirmed_delays)
            if confirmed_delays
            else None,
        }
    spurious = [spurious_after_first_reconfiguration(r) for r in faulty]
    spurious_reconf = [spurious_reconfigurations(r) for r in faulty]
    feasible = [r for r in faulty if task_feasible(r["faults"])]
    infeasible = [r for r in faulty if not task_feasible(r["faults"])]
    out |= {
        "spurious_runs": sum(s > 0 for s in spurious),
        "spurious_rate": _rate(sum(s > 0 for s in spurious), len(faulty)),
        "spurious_declarations": sum(spurious),
        "spurious_reconfiguration_runs": sum(s > 0 for s in spurious_reconf),
        "spurious_reconfiguration_rate": _rate(sum(s > 0 for s in spurious_reconf), len(faulty)),
        "diverged_runs": sum(bool(r.get("diverged")) for r in faulty),
        "safe_stops": sum(safe_stopped(r) for r in faulty),
        "feasible_runs": len(feasible),
        "completed_feasible": sum(at_goal(r) for r in feasible),
        "completed_feasible_rate": _rate(sum(at_goal(r) for r in feasible), len(feasible)),
        "infeasible_runs": len(infeasible),
        "safe_stop_infeasible": sum(safe_stopped(r) for r in infeasible),
    }
    return out


def pair_category(record: dict) -> str:
    """joint+joint, joint+sensor or sensor+sensor (unordered) of a two-fault record."""
    classes = sorted("joint" if f["kind"] in ("FSJF", "LJF") else "sensor" for f in record["faults"][:2])
    return "+".join(classes)


def multi_set_table(records: list) -> dict:
    """One set's ``multi`` block, overall and per pair category."""
    faulty = [r for r in records if len(r.get("faults") or []) >= 2]
    cats = sorted({pair_category(r) for r in faulty})
    return {**multi_table(records), "by_pair": {c: multi_table([r for r in faulty if pair_category(r) == c]) for c in cats}}
