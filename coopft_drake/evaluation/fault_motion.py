"""How observable each campaign fault was: the motion its joint would have made without the fault.

For every FSJF or LJF run of a finished campaign, the run is simulated again without its fault, and the
peak-to-peak true angle of the faulty joint over [onset, onset + window] is binned against whether the
campaign detected and isolated the fault. A locked joint that the plan would barely have moved changes
nothing the sensors can see. ``JVF``: the runs whose velocity reading freezes (mode ``frozen``; the
other modes' error is their magnitude), binned by the largest change of the joint's true velocity from
its value at the onset over the window: the largest error the frozen reading makes; ``JPF`` the same
for a frozen angle reading, by the largest change of the joint's true angle. ``--torque``
(FSJF only): each FSJF binned instead by the largest torque the fault-free law commanded its joint over
the window, the torque the free joint fails to transmit; a free joint whose command stays below the
joint's own friction and the actuator's errors behaves as the working one did. ``--reaction`` (LJF
only): the run simulated again as it was, faults and all, and each LJF binned by the torque its lock
holds, the shift of the joint's static balance tau_j - (J_i^T h_i)_j (commanded torque against the
wrist wrench's share, world axes) from its mean over the window before the onset to its mean over the
window after: a lock whose joint neither moves nor holds torque (the law's torques already balance the
wrench there) changes no reading. Protocol
``multi``: the fault of the given rank (``--rank second``) is the one left out; the earlier fault
stays, with the run's detectors and supervisor (its reconfiguration is part of the motion), and
detection and isolation are counted per rank (:func:`coopft_drake.evaluation.multi_counting.rank_outcome`).
Run: ``.venv/bin/python -m coopft_drake.evaluation.fault_motion DIR KIND [--sets 1,2,3] [--rank second]
[--window S] [--torque | --reaction] [--list]`` (DIR: a `coopft evaluate` output; KIND: FSJF, LJF, JPF or JVF; ``--list``:
one line per run too).
"""

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from coopft_drake.evaluation import table1 as T
from coopft_drake.evaluation.counting import first_after_onset, is_isolated
from coopft_drake.plant.cooperative import default_geometry

WINDOW = 1.0
"""[s] after the onset over which the joint's fault-free motion is measured."""
BINS = (0.0, 0.005, 0.02, 0.05, float("inf"))
"""[rad] bin edges of that motion."""
VELOCITY_BINS = (0.0, 0.01, 0.03, 0.1, 0.3, float("inf"))
"""[rad/s] bin edges of a frozen JVF's largest error (0.01: about the velocity increment test's bound,
fdi.velocity_increment d / T; 0.03: about k_detect sigma_v of the shipped calibration, the closure
tests')."""
POSITION_BINS = (0.0, 0.001, 0.005, 0.02, float("inf"))
"""[rad] bin edges of a frozen JPF's largest error (0.001: about k_detect sigma_q of the shipped
calibration, the eq 6 closure test's)."""
TORQUE_BINS = (0.0, 0.02, 0.05, 0.1, 0.2, 1.0, float("inf"))
"""[N m] bin edges of an FSJF's largest commanded torque (``--torque``; the realistic profile's static
friction is 0.0375 N m at the wrists and 0.075 N m at the other joints, each +-30 %)."""
REACTION_BINS = (0.0, 0.02, 0.05, 0.1, 0.2, float("inf"))
"""[N m] bin edges of a lock's reaction (``--reaction``)."""
UNITS = {"FSJF": "rad", "LJF": "rad", "JPF": "rad", "JVF": "rad/s", "torque": "N m", "reaction": "N m"}
MEASURES = ("motion", "torque", "reaction")


def fault_motion(
    campaign_dir, kind: str, set_id: int = 1, rank: int = 0, window: float = WINDOW, measure: str = "motion"
) -> list:
    """[(detected, isolated, motion)] for the runs of set ``set_id`` of a campaign whose fault of rank
    ``rank`` (0: the first or only one) is of ``kind`` (JPF, JVF: mode frozen only, the motion in rad or rad/s;
    ``measure`` "torque", FSJF only: the largest |commanded torque| of the joint in N m; "reaction", LJF
    only: the torque its lock holds in N m, :func:`lock_reaction`)."""
    return [row[1:] for row in fault_motion_by_run(campaign_dir, kind, set_id, rank, window, measure)]


def fault_motion_by_run(
    campaign_dir, kind: str, set_id: int = 1, rank: int = 0, window: float = WINDOW, measure: str = "motion"
) -> list:
    """:func:`fault_motion` with each row's run number first: [(run, detected, isolated, motion)]."""
    from coopft_drake.evaluation.multi_counting import rank_outcome
    from coopft_drake.simulation.run import simulate

    if measure not in MEASURES:
        raise ValueError(f"measure {measure!r}: expected one of {MEASURES}")
    if measure == "torque" and kind != "FSJF":
        raise ValueError(f"measure 'torque' is for FSJF, not {kind}")
    if measure == "reaction" and kind != "LJF":
        raise ValueError(f"measure 'reaction' is for LJF, not {kind}")
    d = Path(campaign_dir)
    p = json.loads((d / "campaign.json").read_text())
    runs = T.campaign_runs_of(p, [set_id])
    T.check_campaign_model(p, runs)  # the runs are simulated again: with the campaign's own model
    rows = []
    for job in runs:
        spec = job.spec
        faults = [] if spec.fault is None else [spec.fault, *spec.more_faults]
        if len(faults) <= rank or faults[rank][0] != kind:
            continue
        if kind in ("JPF", "JVF") and _mode(spec, rank) != "frozen":
            continue
        record = json.loads((d / "runs" / f"set{job.set_id}" / f"run{job.run:04d}.json").read_text())["record"]
        if rank == 0:
            scenario = spec.scenario(detector="none")
            kept = []
            outcome = (first_after_onset(record) is not None, is_isolated(record))
        else:  # the earlier faults and their handling stay
            scenario = spec.scenario(detector="auto")
            kept = [f for f in scenario.faults if (f.kind, f.onset) != (kind, faults[rank][2])]
            o = rank_outcome(record, rank)
            outcome = (o["detected"], o["isolated"])
        onset, idx = faults[rank][2], faults[rank][1]
        if measure == "reaction":  # the run as it was: the lock in place
            scenario = spec.scenario(detector="auto")
            log = simulate(scenario, progress=False).log
            rows.append((job.run, *outcome, lock_reaction(log, default_geometry(scenario.plant), idx, onset, window)))
            continue
        log = simulate(dataclasses.replace(scenario, faults=kept), progress=False).log
        t = log["true_time"]
        sel = (t >= onset) & (t <= onset + window)
        if measure == "torque":
            tc, tau = log["joint_torque_commanded_time"], log["joint_torque_commanded"][:, idx]
            rows.append((job.run, *outcome, float(np.max(np.abs(tau[(tc >= onset) & (tc <= onset + window)])))))
        elif kind in ("JPF", "JVF"):
            x = log["v_true" if kind == "JVF" else "q_true"][:, idx]
            rows.append((job.run, *outcome, float(np.max(np.abs(x[sel] - x[np.argmax(t >= onset)])))))
        else:
            rows.append((job.run, *outcome, float(np.ptp(log["q_true"][sel, idx]))))
    return rows


def static_balance(q: np.ndarray, tau: np.ndarray, h_world: np.ndarray, geometry) -> np.ndarray:
    """(N, 3m) tau - J_i(q_i)^T h_i per arm and sample: the torque each joint holds beyond what the wrist
    wrench takes (a static arm's tau_i = J_i^T h_i, kinematics/planar.py; the tau + tau_ext of the
    momentum residual without its C^T q̇ term, fdi/momentum.py). Zero at a working joint at rest on the
    ideal plant, the lock's reaction at a locked one."""
    from coopft_drake.kinematics.planar import arm_jacobian

    out = np.array(tau, dtype=float)
    for i in range(geometry.num_arms):
        s = slice(3 * i, 3 * i + 3)
        for k in range(len(q)):
            out[k, s] -= arm_jacobian(q[k, s], geometry.bases[i], geometry.link_lengths).T @ h_world[k, s]
    return out


def lock_reaction(log: dict, geometry, idx: int, onset: float, window: float) -> float:
    """|mean over (onset, onset + window] - mean over (onset - window, onset]| of joint ``idx``'s
    :func:`static_balance` in a run's log [N m] (the readings and the commanded torque of each tick)."""
    t = log["time"]
    tc = log["joint_torque_commanded_time"]
    tau = log["joint_torque_commanded"][np.clip(np.searchsorted(tc, t), 0, len(tc) - 1)]
    b = static_balance(log["joint_position_measured"], tau, log["wrist_wrench_world"], geometry)[:, idx]
    before, after = (t > onset - window) & (t <= onset), (t > onset) & (t <= onset + window)
    if not before.any() or not after.any():
        return float("nan")
    return float(abs(b[after].mean() - b[before].mean()))


def _mode(spec, rank: int) -> str:
    """The sensor fault mode of the spec's fault of ``rank``."""
    return spec.fault_mode if rank == 0 else spec.more_faults[rank - 1][3]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaign_dir")
    ap.add_argument("kind", choices=("FSJF", "LJF", "JPF", "JVF"), help="JPF, JVF: the frozen ones")
    ap.add_argument("--sets", default="1", help="comma-separated set numbers (default 1)")
    ap.add_argument("--rank", choices=("first", "second"), default="first", help="the fault's rank (protocol multi)")
    ap.add_argument("--window", type=float, default=WINDOW, help=f"[s] after the onset (default {WINDOW:g})")
    how = ap.add_mutually_exclusive_group()
    how.add_argument("--torque", action="store_true", help="FSJF: bin by the largest commanded torque instead")
    how.add_argument("--reaction", action="store_true", help="LJF: bin by the torque the lock holds instead")
    ap.add_argument("--list", action="store_true", help="also one line per run: set, run, detected, isolated, motion")
    args = ap.parse_args(argv)
    try:
        sets = [int(x) for x in args.sets.split(",")]
    except ValueError:
        ap.error(f"--sets {args.sets!r}: comma-separated set numbers (e.g. 1,2,3)")
    if not args.window > 0.0:
        ap.error(f"--window {args.window}: a positive number of seconds")
    if args.torque and args.kind != "FSJF":
        ap.error(f"--torque: for FSJF only, not {args.kind}")
    if args.reaction and args.kind != "LJF":
        ap.error(f"--reaction: for LJF only, not {args.kind}")
    rank = ("first", "second").index(args.rank)
    measure = "torque" if args.torque else "reaction" if args.reaction else "motion"
    from coopft_drake.fdi.neural import ModelError

    try:
        by_run = [
            (s, *r) for s in sets for r in fault_motion_by_run(args.campaign_dir, args.kind, s, rank, args.window, measure)
        ]
    except ModelError as e:
        ap.exit(2, f"fault_motion: {e}\n")
    rows = np.array([r[2:] for r in by_run], dtype=float).reshape(-1, 3)
    print(f"{args.kind} ({args.rank} fault): {len(rows)} runs of sets {args.sets}")
    kind_bins = {"JVF": VELOCITY_BINS, "JPF": POSITION_BINS}.get(args.kind, BINS)
    bins = {"torque": TORQUE_BINS, "reaction": REACTION_BINS}.get(measure, kind_bins)
    unit = UNITS[args.kind if measure == "motion" else measure]
    what = {"torque": "largest commanded torque", "reaction": "lock's reaction"}.get(measure, "fault-free motion")
    if args.list:
        for set_id, run, det, iso, motion in by_run:
            print(f"  set {set_id} run {run}: detected {int(det)}, isolated {int(iso)}, {measure} {motion:.4g} {unit}")
    for lo, hi in zip(bins[:-1], bins[1:], strict=True):
        m = (rows[:, 2] >= lo) & (rows[:, 2] < hi)
        if m.any():
            print(
                f"  {what} over {args.window:g} s after the onset in [{lo:g}, {hi:g}) {unit}: {int(m.sum())} "
                f"runs, detected {rows[m, 0].mean():.2f}, isolated {rows[m, 1].mean():.2f}"
            )


if __name__ == "__main__":
    main()
