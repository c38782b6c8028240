"""Velocity increment test of the velocity readings (beyond the paper): a velocity the servo board derives
from a joint's encoder agrees with that encoder's own last increment.

The board's velocities come from the (possibly JPF-corrupted) encoder samples y by the end-fit adaptive
filter (:mod:`coopft_drake.sensors.velocity_filter`): its estimate v_k is the slope of a line through y_k
that passes within the filter's uncertainty band d of every sample of its window, y_{k-1} among them
(a one-sample window passes through it). So for every reading the filter made,

    |y_k - y_{k-1} - T v_k| <= d,

whatever the joint's acceleration or the plant, and a JPF corrupts both sides alike. A velocity reading
that breaks this bound did not come from the filter: a JVF of that very joint (a frozen reading once the
joint's speed has moved away from it, a bias, drift or noise above d / T). The closure tests of eq 9
compare arms and need a fault large enough to move the arm's load twist beyond the readings' noise; this
test isolates per joint and sees a frozen reading from about d / T (7 mrad/s with the default encoder).
It holds only where the velocity readings come from the encoders by that filter (the simulated station
and the servo board); a robot with velocity sensors of its own turns it off (``fdi.velocity_increment``).
"""

import numpy as np

INCREMENT_CONSECUTIVE = 2
"""Ticks in a row a reading must break the bound before its joint is declared (one stray sample of a
real board, e.g. a late encoder read, does not declare)."""


def increment_residual(theta, previous, theta_dot, period: float) -> np.ndarray:
    """(n,) y_k - y_{k-1} - T v_k: how far each velocity reading is from its joint's last encoder increment
    [rad] (NaN where a reading or the previous one is not finite)."""
    return np.asarray(theta, dtype=float) - np.asarray(previous, dtype=float) - period * np.asarray(theta_dot, dtype=float)


def increment_exceedances(residual, threshold: float, excluded, counts) -> tuple:
    """(new counts (n,), joints whose velocity reading failed the increment test in this tick).

    Args:
        residual: (n,) :func:`increment_residual`.
        threshold: the bound [rad] (the filter's band times ``fdi.velocity_increment``).
        excluded: (n,) bool, joints not tested (a declared JVF).
        counts: (n,) ticks in a row above the threshold before this one.

    A joint within the bound, excluded, or whose residual is not finite restarts its count; a count
    reaching INCREMENT_CONSECUTIVE declares the joint."""
    r = np.asarray(residual, dtype=float)
    over = ~np.asarray(excluded, dtype=bool) & (np.abs(r) > threshold)  # (NaN compares False)
    new_counts = np.where(over, np.asarray(counts, dtype=float) + 1.0, 0.0)
    return new_counts, [int(j) for j in np.flatnonzero(new_counts >= INCREMENT_CONSECUTIVE)]
