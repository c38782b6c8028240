"""The Scenario: the root of the config tree, and the one validation pass over it."""

from dataclasses import dataclass, field

from coopft_drake.scenario.checks import (
    ScenarioError,
    allowed_values,
    check_choices,
    choice,
    finite,
    integer_in,
    join,
    short,
)
from coopft_drake.scenario.control import ControlConfig, SensorConfig, TrajectoryConfig
from coopft_drake.scenario.faults import FaultConfig, check_fault_overlaps
from coopft_drake.scenario.fdi import FdiConfig, resolve_fdi
from coopft_drake.scenario.link import LinkConfig, check_lcm_url
from coopft_drake.scenario.plant import PlantConfig

MAX_DURATION = 3600.0
"""[s] the longest run a scenario may ask for (one hour simulated); longer runs are split by the user."""
MAX_SEED = 2**53
"""Seeds must stay below this: the sensors keep their seed as a double, which holds every integer up to
2^53 exactly (larger seeds would round onto each other and two runs would share their noise)."""


@dataclass
class Scenario:
    """A whole run."""

    duration: float = 5.0
    """Simulated time [s], 0 < duration <= MAX_DURATION (3600)."""

    seed: int = 0
    """Seed of every random source in the run (sensor noise), an integer 0 <= seed < MAX_SEED (2**53)."""

    plant: PlantConfig = field(default_factory=PlantConfig)
    """The physical system."""

    sensors: SensorConfig = field(default_factory=SensorConfig)
    """The servo board's sensors."""

    control: ControlConfig = field(default_factory=ControlConfig)
    """The controller."""

    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    """The desired load motion."""

    fdi: FdiConfig = field(default_factory=FdiConfig)
    """Fault detection and isolation."""

    faults: list[FaultConfig] = field(default_factory=list)
    """Injected faults; empty = fault-free. At most one fault of a kind per joint, and a joint is never
    free-swinging and locked at the same time."""

    reconfiguration: str = choice("auto", ("auto", "brake", "current_velocity", "none"), "strategy")
    """What the supervisor does after a declared joint fault: auto, brake, current_velocity, none."""

    active_isolation: bool = True
    """Beyond the paper (its §7 future work): before switching after an FSJF or LJF declaration, test the
    joints (coopft_drake/supervisor/active_test.py). Braked except one joint, the chain is driven by the
    other arms (a locked joint does not move) and by the joint's own torque (a free-swinging one does
    nothing); the declaration is confirmed, corrected (kind, arm, joint) or cancelled as a false alarm,
    then the load is replanned from rest (0.15-0.3 s for the declared joint). false: switch at once on the
    FDI's declaration (the paper's supervisor)."""

    hedge: bool = False
    """Beyond the paper, a cautious first reaction: on the FSJF/LJF detector's first anomalous vote
    (its ``fault_alarm``, before the d samples of a declaration) every brake grips in the same tick and
    the active test (``active_isolation``, needed) starts at the voted joint; the fault it finds is
    declared, and when every joint is healthy the load is replanned from rest (the hedge undone; no new
    hedge for 1 s). It bounds how far the load strays before the switch; a false alarm costs a stop
    and a test (0.3 s per joint tested). It acts under the fault-free law only: once a joint fault has
    reconfigured the law, a later fault is met by its declaration (or by the search on lost tracking),
    not by an alarm, since the healthy arm's residuals are noisier there (measured in docs/results.md,
    the hedge); an alarm at a joint the test cannot drive (an arm whose configuration a known locked
    joint of another arm leaves without a free motion) starts no hedge. false: the chain keeps moving
    until the declaration."""

    hedge_votes: int = 1
    """With ``hedge``: the samples in a row the detector's classifier must vote for one joint before the
    hedge brakes, from 1 (its first vote) to ``fdi.consecutive`` - 1 (a declaration comes at
    ``fdi.consecutive``, and at ``fdi.consecutive_after_fault`` after a joint fault: the smaller of the
    two bounds it; a clear vote, ``fdi.confident_margin``, is declared one sample sooner, so with
    ``fdi.consecutive`` - 1 the hedge then brakes in the declaration's own tick). Each more costs the load
    another control period of stray and saves the false alarms of a noisier plant (docs/results.md, the
    hedge)."""

    replay: bool = False
    """true: ``coopft simulate`` also writes ``replay.html`` (a self-contained Meshcat recording of the
    run, seen from above: arms, load, desired load pose, wrist forces, declared faults, supervisor phase)
    and ``figures/animation.gif``, both made from the logs after the run (the same as ``--replay``);
    false: neither (the default; visualization then costs nothing)."""

    hardware: bool = False
    """true: the controller side talks over LCM (``lcm_url``) to a servo board (``coopft servo`` or the
    real board) instead of simulating the station in-process. The plant, sensors and ``faults`` then
    belong to the board's process; this side ignores ``faults``."""

    lcm_url: str = "udpm://239.255.76.67:7667?ttl=0"
    """LCM bus of the servo-board link: UDP multicast (udpm://GROUP:PORT with a multicast GROUP, options
    ttl and recv_buf_size; ttl=0 keeps it on this machine; LCM's default group and port), or memq:// for
    one process (tests)."""

    link: LinkConfig = field(default_factory=LinkConfig)
    """The servo-board link's mode, channels and fault thresholds."""

    def validate(self, path: str = "", scenario=None) -> None:
        """Checks ranges and consistency; raises ScenarioError naming the first bad field. Each section
        checks its own fields (its ``validate``), given this scenario for the bounds that come from other
        sections (the arm count, the plant step, the control period, the duration)."""
        finite(join(path, "duration"), self.duration, positive=True)
        if self.duration > MAX_DURATION:
            raise ScenarioError(
                join(path, "duration"),
                f"{self.duration:g} s is longer than {MAX_DURATION:g} s",
                f"0 < duration <= {MAX_DURATION:g}",
            )
        if not 0 <= self.seed < MAX_SEED:
            raise ScenarioError(
                join(path, "seed"), f"got {short(self.seed)}", "an integer 0 <= seed < 2**53 (seeds stay distinct as doubles)"
            )
        for name in ("plant", "control", "sensors", "trajectory", "fdi"):
            getattr(self, name).validate(join(path, name), self)
        check_choices(self, path)
        for i, f in enumerate(self.faults):
            f.validate(f"{join(path, 'faults')}[{i}]", self)
        check_fault_overlaps(self.faults, join(path, "faults"))
        f = resolve_fdi(self.fdi)
        d = f.consecutive if f.consecutive_after_fault is None else min(f.consecutive, f.consecutive_after_fault)
        integer_in(
            join(path, "hedge_votes"),
            self.hedge_votes,
            1,
            max(1, d - 1),
            f"an integer from 1 to min(fdi.consecutive, fdi.consecutive_after_fault) - 1 = {max(1, d - 1)}",
        )
        if self.hedge and not self.active_isolation:
            raise ScenarioError(
                join(path, "hedge"),
                "true needs active_isolation: true (the hedge's test)",
                "false, or true with active_isolation: true",
            )
        check_lcm_url(self.lcm_url)
        self.link.validate(join(path, "link"), self)


RECONFIGURATION_STRATEGIES = allowed_values(Scenario, "reconfiguration")


def validate(s: Scenario) -> None:
    """Checks ranges and consistency of ``s``; raises ScenarioError naming the first bad field."""
    s.validate()
