"""The fault schedule of a scenario as plain data (pure functions, no Drake).

Joint indices here are 0-based stacked indices ``3 * (arm - 1) + (joint - 1)``; the scenario and the
summary use 1-based arm and joint numbers.
"""

from dataclasses import dataclass

import numpy as np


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


def event_times(schedule) -> list:
    """Sorted onset and clear times (where the plant-side state of the faults changes)."""
    times = {f.onset for f in schedule} | {f.clear for f in schedule if f.clear is not None}
    return sorted(times)
