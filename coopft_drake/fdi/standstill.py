"""Standstill test of the velocity readings (beyond the paper): a joint its brake holds does not move.

The closure tests of eq 9 compare arms. With a reading already substituted, two joints of an arm can
explain the same disagreement equally well (at rest the chain's columns leave them apart by nothing), and
a JVF stays undeclared. A joint that the supervisor has commanded braked for more than
``STANDSTILL_SETTLE_TICKS`` ticks is held (the brake grips within a control period, and two samples of a
still encoder bring the adaptive filter's slope to zero): its velocity reading must read zero within the
reading's noise. A held joint whose reading exceeds ``threshold`` in ``STANDSTILL_CONSECUTIVE`` ticks in a
row has a faulty velocity reading. The test uses the supervisor's own brake command and the readings, no
plant state.
"""

import numpy as np

STANDSTILL_SETTLE_TICKS = 3
"""Ticks a brake must have been commanded before its joint counts as held (this tick excluded)."""

STANDSTILL_CONSECUTIVE = 2
"""Held ticks in a row with the reading above the threshold that declare the JVF."""


def held_joints(brake_ticks) -> np.ndarray:
    """(n,) bool: the joints commanded braked in this tick and in the STANDSTILL_SETTLE_TICKS before.

    ``brake_ticks``: per joint, ticks in a row the brake has been commanded, this tick included."""
    return np.asarray(brake_ticks, dtype=float) > STANDSTILL_SETTLE_TICKS


def standstill_exceedances(theta_dot, held, excluded, threshold: float, counts) -> tuple:
    """(new counts (n,), joints whose velocity reading failed the standstill test in this tick).

    Args:
        theta_dot: (n,) velocity readings.
        held: (n,) bool, :func:`held_joints`.
        excluded: (n,) bool, joints not tested (a declared reading: JPF or JVF).
        threshold: largest magnitude a held joint's reading may have [rad/s].
        counts: (n,) held ticks in a row above the threshold before this one.

    A joint not held, excluded, or within the threshold restarts its count; a count reaching
    STANDSTILL_CONSECUTIVE declares the joint (a non-finite reading is left to the channel check)."""
    v = np.asarray(theta_dot, dtype=float)
    over = np.asarray(held, dtype=bool) & ~np.asarray(excluded, dtype=bool) & (np.abs(v) > threshold)
    new_counts = np.where(over, np.asarray(counts, dtype=float) + 1.0, 0.0)
    return new_counts, [int(j) for j in np.flatnonzero(new_counts >= STANDSTILL_CONSECUTIVE)]
