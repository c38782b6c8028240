"""The fault schedule of a scenario as plain data (pure functions, no Drake).

Joint indices here are 0-based stacked indices ``3 * (arm - 1) + (joint - 1)``; the scenario and the
summary use 1-based arm and joint numbers.
"""

from dataclasses import dataclass

import numpy as np

UPDATE_TOLERANCE = 1e-9
"""[s] times closer than this count as the same instant (a plant step at k h and an onset of the same
decimal value differ by rounding only)."""


@dataclass(frozen=True)
class ScheduledFault:
    """One fault of the schedule. ``index`` is the stacked joint index; ``clear`` None = permanent."""

    kind: str
    index: int
    onset: float
    clear: float | None = None
    mode: str = "bias"
    magnitude: float = 0.0

    @property
    def arm(self) -> int:
        return self.index // 3 + 1

    @property
    def joint(self) -> int:
        return self.index % 3 + 1

    def active(self, t: float) -> bool:
        """True while the fault acts: onset <= t < clear."""
        return t >= self.onset - 1e-12 and (self.clear is None or t < self.clear - 1e-12)

    def acted_before(self, t: float, from_start: bool = False) -> bool:
        """True if the fault acts just before t: onset < t <= clear (to UPDATE_TOLERANCE). What a
        discrete update at t sees of a fault whose onset and clear were events of their own (an update
        at the same instant as another event reads the state before it). ``from_start``: an onset at or
        before 0 acts from the start (a fault present in the initial state)."""
        begun = self.onset < t - UPDATE_TOLERANCE or (from_start and self.onset <= 0.0)
        return begun and (self.clear is None or self.clear >= t - UPDATE_TOLERANCE)


def schedule_from_scenario(faults) -> tuple:
    """ScheduledFaults from the scenario's ``faults`` list (already validated)."""
    return tuple(
        ScheduledFault(
            kind=f.kind,
            index=3 * (f.arm - 1) + (f.joint - 1),
            onset=float(f.onset),
            clear=None if f.clear is None else float(f.clear),
            mode=f.mode,
            magnitude=float(f.magnitude),
        )
        for f in faults
    )


def active_mask(schedule, kinds, t: float, n: int) -> np.ndarray:
    """(n,) bool: joints with an active fault of one of ``kinds`` at time t."""
    mask = np.zeros(n, dtype=bool)
    for f in schedule:
        if f.kind in kinds and f.active(t):
            mask[f.index] = True
    return mask


def acting_mask(schedule, kinds, t: float, n: int) -> np.ndarray:
    """(n,) float: 1.0 at joints with a fault of one of ``kinds`` acting just before t
    (:meth:`ScheduledFault.acted_before`)."""
    mask = np.zeros(n)
    for f in schedule:
        if f.kind in kinds and f.acted_before(t):
            mask[f.index] = 1.0
    return mask


def changes_within(schedule, kinds, t: float, step: float) -> bool:
    """True if what a plant step sees of the faults of ``kinds`` (:meth:`ScheduledFault.acted_before`)
    differs between the steps at t and at t + step: an onset or a clear in [t, t + step) (to
    UPDATE_TOLERANCE)."""
    lo, hi = t - UPDATE_TOLERANCE, t + step - UPDATE_TOLERANCE
    for f in schedule:
        if f.kind in kinds and (lo <= f.onset < hi or (f.clear is not None and lo <= f.clear < hi)):
            return True
    return False


def event_times(schedule) -> list:
    """Sorted onset and clear times (where the plant-side state of the faults changes)."""
    times = {f.onset for f in schedule} | {f.clear for f in schedule if f.clear is not None}
    return sorted(times)
