"""The neural FDI's decision on each sample, without Drake: the accumulated residual, the RBFN's
single-sample evaluation and the fault criteria (the paper's per-class one and the per-joint one)."""

import numpy as np
from pydrake.common.containers import namedview

from coopft_drake.fdi.networks import RbfnWeights

FaultAlarm = namedview("FaultAlarm", ["active", "joint", "votes"])
"""The FSJF/LJF detector's ``fault_alarm``: [1.0 while its current run of samples votes for a fault that
could still be declared (from the first anomalous residual, before the criterion's d samples), else 0.0;
the stacked index of the joint voted for (-1: none); the samples in a row that voted for it (0: none)]."""
FAULT_ALARM_SIZE = len(FaultAlarm.get_fields())


def accumulate_residual(r: np.ndarray, previous: np.ndarray, leak: float) -> np.ndarray:
    """r_acc,k = r_k + lambda r_acc,k-1: the residual the RBFN classifies when the model was trained with
    a leak (beyond the paper, which classifies r_k). A fault's residual persists over samples while the
    fault-free one is mostly noise, so accumulating raises the fault's signal: a steady residual grows by
    1 / (1 - lambda), the std of white noise by 1 / sqrt(1 - lambda^2)."""
    return r + leak * previous


RUN_ROWS = 2
"""Rows of :func:`joint_criterion`'s run buffer before the angle readings: zeta, the LJF-class vote."""


def joint_criterion(
    k: int,
    zeta: np.ndarray,
    last: int,
    count: int,
    run: np.ndarray,
    faults: np.ndarray,
    d: int,
    t: float,
    max_faults: int = 1,
    readings: np.ndarray | None = None,
    lock_span: float | None = None,
    lock_arm: bool = False,
):
    """The fault criterion by joint (beyond the paper's per-class one, :func:`fault_criterion`).

    Joint j is declared faulty when one of its two classes (FSJF j or LJF j) wins ``d`` consecutive
    samples; its kind is LJF if the joint was at rest over them (:func:`run_at_rest`), else FSJF. The
    RBFN often alternates between the two kinds of the right joint while it is certain of the joint,
    which resets the per-class count; a locked joint's encoder stops, a free-swinging one moves with the
    chain. With ``lock_arm`` (and ``lock_span``), ``d`` votes all for the LJF class of a joint that moved
    while exactly one other joint of its arm was at rest declare that other joint an LJF instead
    (:func:`locked_joint`). ``run`` (RUN_ROWS + n, size) holds, over the current run's samples, newest
    last, zeta of the run's joint (row 0), 1 where the vote was the LJF class (row 1) and the angle
    readings of every joint (rows RUN_ROWS.., from ``readings``; zeros without them); it may be longer
    than ``d`` (a detector whose d changes within a run), and the kind is judged on its last ``d``
    columns. Returns (last joint, count, run, faults or None); joint -1 = normal won.
    """
    n, size = len(faults) // 2, run.shape[1]
    if size < d:
        raise ValueError(f"a run buffer of {size} samples cannot judge d = {d}")
    if run.shape[0] != RUN_ROWS + n:
        raise ValueError(f"a run buffer of {run.shape[0]} rows for {n} joints ({RUN_ROWS} + n: zeta, kind, readings)")
    if lock_span is not None and readings is None:
        raise ValueError("lock_span judges the angle readings: pass them (readings)")
    if lock_arm and lock_span is None:
        raise ValueError("lock_arm judges the arm's joints by lock_span: pass it")
    if k >= 2 * n:
        return -1, 0, np.zeros_like(run), None
    j = k % n
    sample = np.concatenate([[zeta[j], float(k >= n)], np.zeros(n) if readings is None else readings])
    if j == last:
        count += 1
        run = np.column_stack([run[:, 1:], sample])
    else:
        count = 1
        run = np.column_stack([np.zeros((RUN_ROWS + n, size - 1)), sample])
    full = np.sum(np.isfinite(faults)) >= max_faults
    if count >= d and not full and j not in faulty_joints_arms(faults):
        f = faults.copy()
        locked = locked_joint(run, j, d, lock_span, lock_arm)
        if locked is None:
            f[j] = t
        else:
            f[n + locked] = t
        return j, count, run, f
    return j, count, run, None


def run_at_rest(run: np.ndarray, joint: int, d: int, lock_span: float | None = None) -> bool:
    """Whether ``joint`` was at rest over the last ``d`` samples of a run of votes (``run`` of
    :func:`joint_criterion`): with ``lock_span`` [rad], its angle readings span at most that much (a
    locked joint's readings scatter by the encoder's noise and quantization alone, from the first sample
    after the lock); without, zeta of the run's joint held in most of them. The velocity readings behind
    zeta lag a joint that has just stopped (the encoder filter's window), so zeta often still reads
    motion in the samples right after a lock, and a free joint starting from rest reads at rest while its
    angle already moves."""
    if lock_span is not None:
        return bool(np.ptp(run[RUN_ROWS + joint, -d:]) <= lock_span)
    return bool(run[0, -d:].mean() > 0.5)


def locked_joint(run: np.ndarray, joint: int, d: int, lock_span: float | None = None, lock_arm: bool = False):
    """The joint a run of votes for ``joint`` declares locked (stacked index), or None (an FSJF of
    ``joint``): ``joint`` itself when it was at rest (:func:`run_at_rest`); else, with ``lock_arm`` and every
    vote for the LJF class, the one other joint of its arm (3 joints per arm) whose angle readings spanned
    at most ``lock_span`` while ``joint``'s moved. A lock stops its own encoder while the chain's other
    joints keep moving; the RBFN, which sees the arm's residuals, can name a neighbour of the locked joint
    while right about the kind (most often under a reconfigured law, whose chain it learned less of). Votes
    for the FSJF class keep their joint: a free joint swings while a neighbour can be still. Two or more
    other joints at rest say nothing of which one is locked, and the vote stands."""
    if run_at_rest(run, joint, d, lock_span):
        return joint
    if not lock_arm or not run[1, -d:].all():
        return None
    arm = joint // 3
    still = [i for i in range(3 * arm, 3 * arm + 3) if i != joint and run_at_rest(run, i, d, lock_span)]
    return still[0] if len(still) == 1 else None


def confident_vote(out: np.ndarray, k: int, n: int) -> float:
    """How clearly the RBFN's output ``out`` (2n + 1: FSJF per joint, LJF per joint, normal) votes for
    the joint of its winning class ``k``: the larger of that joint's two outputs minus the largest output
    of any other class, normal included (-inf for a normal vote)."""
    if k >= 2 * n:
        return float("-inf")
    j = k % n
    own = max(out[j], out[j + n])
    rest = np.delete(out, [j, j + n])
    return float(own - rest.max())


CRITERIA = ("joint", "paper")


class RbfnInference:
    """Allocation-free single-sample RBFN evaluation (scratch buffers only, no state)."""

    def __init__(self, w: RbfnWeights):
        self._w = w
        k, dim = w.centres.shape
        self._u = np.zeros(dim)
        self._diff = np.zeros((k, dim))
        self._d2 = np.zeros(k)
        self._phi = np.ones(k + 1)
        self._out = np.zeros(w.W.shape[1])
        self._scale = -0.5 / w.widths**2
        self._n = dim // 2

    def __call__(self, r: np.ndarray, zeta: np.ndarray) -> np.ndarray:
        w, n = self._w, self._n
        np.divide(r, w.r_std, out=self._u[:n])
        np.multiply(zeta, w.zeta_scale, out=self._u[n:])
        np.subtract(w.centres, self._u, out=self._diff)
        np.square(self._diff, out=self._diff)
        np.sum(self._diff, axis=1, out=self._d2)
        np.multiply(self._d2, self._scale, out=self._d2)
        np.exp(self._d2, out=self._phi[:-1])
        np.dot(self._phi, w.W, out=self._out)
        return self._out


def fault_criterion(k: int, last: int, count: int, faults: np.ndarray, d: int, t: float, max_faults: int = 1):
    """The paper's fault criterion for one sample: class k won; returns (count, faults or None).

    Fault k (k < 2n; the last class is normal operation) is declared when it wins ``d`` consecutive
    samples, unless ``max_faults`` are declared already or its arm carries one (faults one at a time, at
    most one per arm: the arm's residuals stop meaning anything once it is faulty)."""
    count = count + 1 if k == last else 1
    n = len(faults) // 2
    full = np.sum(np.isfinite(faults)) >= max_faults
    if k < len(faults) and count >= d and not full and k % n not in faulty_joints_arms(faults):
        f = faults.copy()
        f[k] = t
        return count, f
    return count, None


def in_force(faults: np.ndarray, cancelled) -> np.ndarray:
    """The declarations (``joint_faults`` layout: time per FSJF/LJF column, NaN none) still in force: a
    column declared no later than its time in ``cancelled`` (the supervisor's active test found every
    joint healthy after it; NaN: never) is withdrawn (NaN). ``cancelled`` None: every one stands."""
    faults = np.asarray(faults, dtype=float)
    if cancelled is None:
        return faults
    gone = np.isfinite(faults) & (faults <= np.asarray(cancelled, dtype=float) + 1e-9)  # (NaN compares False)
    return np.where(gone, np.nan, faults) if gone.any() else faults


def faulty_joints_arms(faults: np.ndarray) -> set:
    """Stacked indices of every joint on an arm that already has a declared fault (FSJF or LJF)."""
    n = len(faults) // 2
    declared = np.isfinite(faults[:n]) | np.isfinite(faults[n:])
    return {3 * a + j for a in range(n // 3) if declared[3 * a : 3 * a + 3].any() for j in range(3)}
