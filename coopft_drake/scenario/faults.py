"""Injected faults (paper §3): one FaultConfig per fault, and the rule that two faults of one joint must
not contradict each other."""

import typing
from dataclasses import dataclass

from coopft_drake.scenario.checks import ScenarioError, allowed_values, check_choices, choice, finite, join
from coopft_drake.scenario.plant import JOINTS_PER_ARM


@dataclass
class FaultConfig:
    """One injected fault (paper §3). Arms and joints are 1-based."""

    kind: str = choice("FSJF", ("FSJF", "LJF", "JPF", "JVF"), "fault kind")
    """FSJF (free-swinging), LJF (locked), JPF (position reading), JVF (velocity reading)."""

    arm: int = 1
    """Faulty arm, 1..plant.arms."""

    joint: int = 1
    """Faulty joint of that arm, 1..3 (1 at the base)."""

    onset: float = 1.0
    """Onset time [s], 0 <= onset < duration."""

    clear: typing.Optional[float] = None
    """Time [s] the fault disappears (intermittent faults), > onset; null = permanent."""

    mode: str = choice("bias", ("bias", "frozen", "drift", "noise", "nonfinite"), "mode")
    """JPF/JVF only: bias (adds magnitude), frozen (holds the onset reading), drift (adds magnitude per
    second since the onset), noise (adds magnitude times a standard normal sample per tick), nonfinite
    (reads NaN)."""

    magnitude: float = 0.2
    """JPF/JVF only: bias [rad or rad/s], drift rate [rad/s or rad/s^2], or noise std."""

    def validate(self, path: str, scenario) -> None:
        """Raises ScenarioError naming the first bad field under ``path`` (``scenario``: the arm count and
        the run's duration)."""
        check_choices(self, path)
        arms = scenario.plant.arms
        if not 1 <= self.arm <= arms:
            raise ScenarioError(join(path, "arm"), f"arm {self.arm!r} out of range", f"1..{arms}")
        if not 1 <= self.joint <= JOINTS_PER_ARM:
            raise ScenarioError(join(path, "joint"), f"joint {self.joint!r} out of range", f"1..{JOINTS_PER_ARM}")
        check_onset_clear(self, path)
        if self.onset >= scenario.duration:
            raise ScenarioError(
                join(path, "onset"),
                f"onset {self.onset} is not before the end of the run",
                f"0 <= onset < duration ({scenario.duration})",
            )
        finite(join(path, "magnitude"), self.magnitude)


FAULT_KINDS = allowed_values(FaultConfig, "kind")
SENSOR_FAULT_MODES = allowed_values(FaultConfig, "mode")


def check_onset_clear(config, path: str) -> None:
    """``config.onset`` >= 0 and ``config.clear`` null or after it (faults of the arms and of the link)."""
    finite(join(path, "onset"), config.onset, nonnegative=True)
    if config.clear is not None:
        finite(join(path, "clear"), config.clear)
        if config.clear <= config.onset:
            raise ScenarioError(
                join(path, "clear"), f"clear {config.clear} is not after onset {config.onset}", "> onset, or null"
            )


def check_fault_overlaps(faults: typing.Sequence[FaultConfig], path: str = "faults") -> None:
    """Refuses two faults of one kind on one joint, and a free-swinging and a locked fault of one joint
    that overlap in time (a joint cannot be both)."""

    def interval(f):
        return f.onset, float("inf") if f.clear is None else f.clear

    for j, b in enumerate(faults):
        for i, a in enumerate(faults[:j]):
            if (a.arm, a.joint) != (b.arm, b.joint):
                continue
            if a.kind == b.kind:
                raise ScenarioError(
                    f"{path}[{j}]",
                    f"a second {b.kind} on arm {b.arm} joint {b.joint} ({path}[{i}] is one)",
                    "one fault of a kind per joint",
                )
            (a0, a1), (b0, b1) = interval(a), interval(b)
            if {a.kind, b.kind} == {"FSJF", "LJF"} and a0 < b1 and b0 < a1:
                raise ScenarioError(
                    f"{path}[{j}]",
                    f"{b.kind} on arm {b.arm} joint {b.joint} overlaps the {a.kind} of {path}[{i}] in time",
                    "a joint is either free-swinging or locked at a time",
                )
