"""The physical system: the plant config, its realism keys (friction, brakes, actuator, spread, link
inertias) and the two plant profiles that fill in every realism key a scenario leaves null."""

import typing
from dataclasses import dataclass, field

from coopft_drake.scenario.checks import (
    ScenarioError,
    allowed_values,
    check_choices,
    choice,
    finite,
    integer_in,
    join,
    nonnegative_vector,
    vector,
)

JOINTS_PER_ARM = 3
MAX_ARMS = 8
"""The most arms a scenario may have (the closed-form kinematics and the FDIs' cost grows with m)."""
LINK_LENGTH = 0.203
"""[m] length of each UARM II link (the SDF's)."""

# The realistic profile's values. Each is a documented assumption where ../REALISM.md found no
# measurement; the field docstrings below give the reason. Per joint of every arm: [joint 1, 2, 3].
REALISTIC = {
    "friction.viscous": [0.02, 0.02, 0.02],
    "friction.coulomb": [0.05, 0.05, 0.025],
    "friction.static": [0.075, 0.075, 0.0375],
    "friction.stribeck_velocity": 0.01,
    "brakes.holding_torque": [7.5, 7.5, 3.75],
    "brakes.delay": 0.03,
    "actuator.bias": [0.02, 0.02, 0.01],
    "actuator.gain_error": 0.05,
    "actuator.ripple": [0.025, 0.025, 0.0125],
    "actuator.ripple_cycles": 16,
    "actuator.noise": [0.005, 0.005, 0.0025],
    "actuator.latency": 0.005,
    "spread.mass": 0.05,
    "spread.inertia": 0.1,
    "spread.damping": 0.3,
    "spread.friction": 0.3,
    "links.inertia": [0.0075, 0.0075, 0.0060],
    "links.com": [0.096, 0.096, 0.077],
    "start_spread": [0.03, 0.03, 0.15],
    "sensors.wrench_bias": [0.2, 0.2, 0.02],
    "sensors.wrench_drift": [0.02, 0.02, 0.002],
}
IDEAL = {
    "friction.viscous": None,  # the SDF's 0.02 N m s/rad
    "friction.coulomb": [0.0, 0.0, 0.0],
    "friction.static": [0.0, 0.0, 0.0],
    "friction.stribeck_velocity": 0.01,
    "brakes.holding_torque": [1000.0, 1000.0, 1000.0],
    "brakes.delay": 0.0,
    "actuator.bias": [0.0, 0.0, 0.0],
    "actuator.gain_error": 0.0,
    "actuator.ripple": [0.0, 0.0, 0.0],
    "actuator.ripple_cycles": 16,
    "actuator.noise": [0.0, 0.0, 0.0],
    "actuator.latency": 0.0,
    "spread.mass": 0.0,
    "spread.inertia": 0.0,
    "spread.damping": 0.0,
    "spread.friction": 0.0,
    "links.inertia": None,  # the SDF's uniform bars
    "links.com": None,
    "start_spread": [0.0, 0.0, 0.0],
    "sensors.wrench_bias": [0.0, 0.0, 0.0],
    "sensors.wrench_drift": [0.0, 0.0, 0.0],
}
PROFILE_VALUES = {"ideal": IDEAL, "realistic": REALISTIC}


def profile_value(scenario, key: str):
    """The value of realism key ``key`` (dotted, e.g. ``friction.coulomb`` under ``plant``, or
    ``sensors.wrench_bias``): the scenario's own when set, else the plant profile's."""
    section, _, name = key.rpartition(".")
    if section == "sensors":
        own = getattr(scenario.sensors, name)
    elif section:
        own = getattr(getattr(scenario.plant, section), name)
    else:
        own = getattr(scenario.plant, name)
    return own if own is not None else PROFILE_VALUES[scenario.plant.profile][key]


def _nonnegative_vectors(config, path: str, names) -> None:
    for name in names:
        values = getattr(config, name)
        if values is not None:
            nonnegative_vector(join(path, name), values, JOINTS_PER_ARM)


def _below_period(path: str, value, scenario) -> None:
    """A delay of the plant: finite, >= 0 and below one control period."""
    finite(path, value, nonnegative=True)
    period = scenario.control.period
    if value >= period - 1e-12:
        raise ScenarioError(path, f"{value} s is not below control.period ({period} s)", f"0 <= value < {period}")


@dataclass
class FrictionConfig:
    """Joint friction: viscous + Coulomb + stiction with a Stribeck drop (per joint of each arm, N m).
    At rest a joint holds until the external torque exceeds ``static``; sliding, the friction falls from
    ``static`` to ``coulomb`` over ``stribeck_velocity`` (linear drop, then flat), plus ``viscous`` x v.
    null = the profile's value."""

    viscous: typing.Optional[list[float]] = None
    """[N m s/rad] >= 0 per joint. ideal: the SDF's 0.02 (bearing and eddy-current losses of a direct
    drive); realistic: the same 0.02, spread per run by ``spread.damping``."""

    coulomb: typing.Optional[list[float]] = None
    """Kinetic friction [N m] >= 0 per joint. ideal 0; realistic [0.05, 0.05, 0.025]: 1 % of the motors'
    peak torque, the order direct-drive motors show (assumption; the paper says only "significantly
    reduced")."""

    static: typing.Optional[list[float]] = None
    """Breakaway (static) friction [N m] per joint, >= coulomb. ideal 0; realistic 1.5 x coulomb
    (assumption: the usual ratio for lubricated bearings and brush-less motors with cogging)."""

    stribeck_velocity: typing.Optional[float] = None
    """[rad/s] > 0 over which friction falls from static to coulomb. 0.01 (assumption: a few encoder
    counts per sample at 20 Hz)."""

    def validate(self, path: str, scenario) -> None:
        """Raises ScenarioError naming the first bad field under ``path``; ``scenario`` gives the profile
        whose Coulomb friction a ``static`` must not be below."""
        _nonnegative_vectors(self, path, ("viscous", "coulomb", "static"))
        if self.stribeck_velocity is not None:
            finite(join(path, "stribeck_velocity"), self.stribeck_velocity, positive=True)
        profile = PROFILE_VALUES[scenario.plant.profile]
        coulomb = self.coulomb if self.coulomb is not None else profile["friction.coulomb"]
        static = self.static if self.static is not None else profile["friction.static"]
        for k, (fc, fs) in enumerate(zip(coulomb, static, strict=True)):
            if fs < fc:
                raise ScenarioError(
                    f"{join(path, 'static')}[{k}]", f"{fs} is below the Coulomb friction {fc}", f">= {join(path, 'coulomb')}"
                )


@dataclass
class BrakeConfig:
    """The pneumatic brake of every joint (paper §5-6: used to stop the arms before replanning and to
    produce locked-joint faults). It serves the supervisor's ``joint_brake_commanded`` and the LJF."""

    holding_torque: typing.Optional[list[float]] = None
    """[N m] >= 0, the torque an engaged brake holds before it slips (per joint). ideal 1000 (a perfect
    lock); realistic 1.5 x the motor's peak torque [7.5, 7.5, 3.75] (assumption: sized so the motor
    cannot back-drive it)."""

    delay: typing.Optional[float] = None
    """[s] from the command to the brake gripping (and releasing), rounded to the plant step;
    0 <= delay < control.period. ideal 0; realistic 0.03 (pneumatic brakes engage in tens of ms: an order
    of magnitude, REALISM.md). An LJF grips at its onset (the fault is the grip itself)."""

    def validate(self, path: str, scenario) -> None:
        """Raises ScenarioError naming the first bad field under ``path`` (``scenario``: the control period)."""
        _nonnegative_vectors(self, path, ("holding_torque",))
        if self.delay is not None:
            _below_period(join(path, "delay"), self.delay, scenario)


@dataclass
class ActuatorConfig:
    """The direct-drive motor and its amplifier between the commanded and the applied torque."""

    bias: typing.Optional[list[float]] = None
    """[N m] >= 0, largest constant torque offset per joint, drawn per run in +-bias (amplifier offset).
    ideal 0; realistic [0.02, 0.02, 0.01] (0.4 % of peak: assumption)."""

    gain_error: typing.Optional[float] = None
    """Largest relative error of the torque constant, 0 <= gain_error < 0.5, drawn per joint and run in
    +-gain_error. ideal 0; realistic 0.05 (typical motor-constant tolerance)."""

    ripple: typing.Optional[list[float]] = None
    """[N m] >= 0, amplitude of the cogging torque A sin(cycles q + phase) per joint (phase drawn per run).
    ideal 0; realistic [0.025, 0.025, 0.0125] (0.5 % of peak: direct-drive motors cog at about 1 %)."""

    ripple_cycles: typing.Optional[int] = None
    """Cogging periods per revolution (the motor's pole-slot pattern), an integer >= 1: 16 (assumption)."""

    noise: typing.Optional[list[float]] = None
    """[N m] >= 0, std of the amplifier's current noise, a new sample every control period. ideal 0;
    realistic [0.005, 0.005, 0.0025] (0.1 % of peak: assumption)."""

    latency: typing.Optional[float] = None
    """[s] from the sample to the torque reaching the joint (computation and output), a multiple of the
    plant step, 0 <= latency < control.period. ideal 0; realistic 0.005 (assumption: the paper's loop ran
    Matlab with mex drivers on a PC, some ms below one period)."""

    def validate(self, path: str, scenario) -> None:
        """Raises ScenarioError naming the first bad field under ``path`` (``scenario``: the control period)."""
        _nonnegative_vectors(self, path, ("bias", "ripple", "noise"))
        if self.gain_error is not None:
            finite(join(path, "gain_error"), self.gain_error, nonnegative=True)
            if self.gain_error >= 0.5:
                raise ScenarioError(join(path, "gain_error"), f"got {self.gain_error}", "0 <= gain_error < 0.5")
        if self.ripple_cycles is not None:
            integer_in(join(path, "ripple_cycles"), self.ripple_cycles, 1)
        if self.latency is not None:
            _below_period(join(path, "latency"), self.latency, scenario)


@dataclass
class PlantSpreadConfig:
    """Per-run plant randomization: each value is the largest relative deviation, drawn uniformly per
    link or joint and per run from the run seed, so the plant differs from the model the controller and
    the FDIs assume."""

    mass: typing.Optional[float] = None
    """Link masses, 0 <= mass < 0.9. ideal 0; realistic 0.05 (machined parts and motor tolerance)."""

    inertia: typing.Optional[float] = None
    """Link rotational inertias about their centres of mass, 0 <= inertia < 0.9. ideal 0; realistic 0.1
    (the published values are themselves estimates)."""

    damping: typing.Optional[float] = None
    """Joint viscous friction, 0 <= damping <= 1. ideal 0; realistic 0.3 (bearings differ)."""

    friction: typing.Optional[float] = None
    """Coulomb and static friction (both by one factor per joint), 0 <= friction <= 1. ideal 0;
    realistic 0.3."""

    def validate(self, path: str, scenario=None) -> None:
        """Raises ScenarioError naming the first bad field under ``path``."""
        for name, below in (("mass", 0.9), ("inertia", 0.9), ("damping", None), ("friction", None)):
            value = getattr(self, name)
            if value is None:
                continue
            finite(join(path, name), value, nonnegative=True)
            if below is not None and value >= below:
                raise ScenarioError(join(path, name), f"got {value}", f"0 <= spread < {below} (a relative deviation)")
            if below is None and value > 1.0:
                raise ScenarioError(join(path, name), f"got {value}", "0 <= spread <= 1 (a relative deviation)")


@dataclass
class LinkInertiaConfig:
    """Nominal link inertial parameters (what the plant is built from before the spread, and what the
    controller and the FDIs assume). null = the profile's."""

    inertia: typing.Optional[list[float]] = None
    """[kg m^2] > 0, izz of links 1-3 about their centres of mass. ideal: the SDF's uniform bars (0.0031,
    0.0031, 0.0022); realistic: the published UARM II values [0.0075, 0.0075, 0.0060] (REALISM.md:
    Siqueira et al. 2009, read as about the centre of mass)."""

    com: typing.Optional[list[float]] = None
    """[m] centre of mass of links 1-3 from their proximal joint, on the link (0 < com < 0.203). ideal:
    the SDF's 0.1015 (mid-length); realistic: the published [0.096, 0.096, 0.077]."""

    def validate(self, path: str, scenario=None) -> None:
        """Raises ScenarioError naming the first bad field under ``path``."""
        _nonnegative_vectors(self, path, ("inertia", "com"))
        if self.inertia is not None and min(self.inertia) <= 0:
            raise ScenarioError(join(path, "inertia"), "every value must be > 0", "> 0")
        if self.com is not None and not all(0 < v < LINK_LENGTH for v in self.com):
            raise ScenarioError(join(path, "com"), f"got {self.com}", f"0 < com < {LINK_LENGTH} (on the link)")


@dataclass
class PlantConfig:
    """The physical system (paper §2, §6)."""

    arms: int = 2
    """Number of arms m holding the load, an integer from 2 to MAX_ARMS (8); the paper's system has 2."""

    profile: str = choice("ideal", ("ideal", "realistic"), "profile")
    """ideal (no joint friction, perfect locks and brakes, torque applied as commanded, every run the same
    plant) or realistic (the UARM II as far as it is known: friction with stiction, pneumatic brakes with a
    delay and a finite holding torque, actuator bias, ripple and latency, per-run spread of the plant's
    parameters, wrist F/T bias and drift). The profile fills in every realism key left unset (null)."""

    load_mass: float = 0.45
    """Load mass [kg] > 0: 0.45 in the paper's sets 1 and 3, 0.025 in set 2."""

    time_step: float = 0.005
    """Discrete plant step [s] > 0, at most control.period. 5 ms keeps the load trajectories within 1 mm
    / 5 mrad of a 1 ms step (tests/test_plant.py checks it); 1 ms is the accurate choice."""

    load_initial_pose: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Initial load pose [x, y, theta] in the table frame [m, m, rad]."""

    grasp_radius: float = 0.1
    """Distance [m] > 0 from the load's centre to each grasp point (half of the 0.2 m bar)."""

    base_radius: float = 0.55
    """Distance [m] from the initial load centre to each arm base in the default layout, with
    0 < base_radius - grasp_radius < an arm's reach (3 x 0.203 m): arm i's base lies on the ray through
    its grasp point, 0.247 m from its wrist, elbows at 105 deg (well conditioned, far from joint limits)."""

    base_poses: list[list[float]] = field(default_factory=list)
    """Explicit base poses [[x, y, yaw], ...], one per arm; empty = default layout (bases on a circle
    around the load, arm 1 on the -x side, the others every 360/m deg counter-clockwise)."""

    elbows: list[float] = field(default_factory=list)
    """Inverse-kinematics branch per arm (+1 or -1, the sign of q_2); empty = +1 for all."""

    friction: FrictionConfig = field(default_factory=FrictionConfig)
    """Joint friction (null fields: the profile's)."""

    brakes: BrakeConfig = field(default_factory=BrakeConfig)
    """The joints' pneumatic brakes (null fields: the profile's)."""

    actuator: ActuatorConfig = field(default_factory=ActuatorConfig)
    """Motor and amplifier (null fields: the profile's)."""

    spread: PlantSpreadConfig = field(default_factory=PlantSpreadConfig)
    """Per-run randomization of the plant (null fields: the profile's)."""

    links: LinkInertiaConfig = field(default_factory=LinkInertiaConfig)
    """Nominal link inertias (null fields: the profile's)."""

    start_spread: typing.Optional[list[float]] = None
    """[dx m, dy m, dtheta rad] >= 0: campaign and training runs draw their start load pose uniformly
    within +-start_spread around ``load_initial_pose`` (the arm bases stay where the nominal pose puts
    them), so runs start from different configurations over the reachable workspace. ideal [0, 0, 0];
    realistic [0.03, 0.03, 0.15]. A single scenario run starts at ``load_initial_pose`` as given."""

    def validate(self, path: str, scenario) -> None:
        """Raises ScenarioError naming the first bad field under ``path`` (``scenario``: the control period
        the brake and actuator delays must stay below)."""
        integer_in(join(path, "arms"), self.arms, 2, MAX_ARMS)
        finite(join(path, "load_mass"), self.load_mass, positive=True)
        finite(join(path, "time_step"), self.time_step, positive=True)
        vector(join(path, "load_initial_pose"), self.load_initial_pose, 3)
        finite(join(path, "grasp_radius"), self.grasp_radius, positive=True)
        finite(join(path, "base_radius"), self.base_radius, positive=True)
        reach = JOINTS_PER_ARM * LINK_LENGTH
        if not self.base_poses and not 0.0 < self.base_radius - self.grasp_radius < reach:
            grasp, base = join(path, "grasp_radius"), join(path, "base_radius")
            raise ScenarioError(
                grasp if self.grasp_radius >= self.base_radius else base,
                f"{grasp} {self.grasp_radius:g} m and {base} {self.base_radius:g} m put the grasps "
                f"{self.base_radius - self.grasp_radius:g} m from the bases",
                f"0 < base_radius - grasp_radius < {reach:.3f} m (an arm's reach)",
            )
        if self.base_poses:
            if len(self.base_poses) != self.arms:
                raise ScenarioError(
                    join(path, "base_poses"), f"needs one [x, y, yaw] per arm ({self.arms}), got {len(self.base_poses)}"
                )
            for i, b in enumerate(self.base_poses):
                vector(f"{join(path, 'base_poses')}[{i}]", b, 3)
        if self.elbows:
            if len(self.elbows) != self.arms:
                raise ScenarioError(
                    join(path, "elbows"), f"needs one value per arm ({self.arms}), got {len(self.elbows)}", "+1 or -1 each"
                )
            for i, e in enumerate(self.elbows):
                if e not in (1, -1):
                    raise ScenarioError(f"{join(path, 'elbows')}[{i}]", f"got {e!r}", "1 or -1")
        check_choices(self, path)
        for name in ("friction", "brakes", "actuator", "spread", "links"):
            getattr(self, name).validate(join(path, name), scenario)
        _nonnegative_vectors(self, path, ("start_spread",))


PLANT_PROFILES = allowed_values(PlantConfig, "profile")
