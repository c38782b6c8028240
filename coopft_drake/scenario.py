"""The scenario: one dataclass tree describing a whole run, loaded with ``yaml_load_typed``.

Every key is optional; the defaults below are the project's documented choices (SPEC §2 leaves them to
us). Load a file, then apply override text on top (as drake's ``hardware_sim`` does)::

    scenario = load_scenario(filename="my.yaml", overrides=["plant: {arms: 3}"])

Bad input raises :class:`ScenarioError`, which names the offending field and the allowed values; the
CLI turns it into exit code 2 and one line on stderr.

YAML is read with YAML 1.2 number rules: ``1e-3`` and ``5E-1`` are numbers (YAML 1.1 would read them as
strings), ``0x10`` is 16, and sexagesimal forms such as ``1:30`` are strings, so a number field refuses
them by name instead of reading 90. Limits (each refused with the field named): a text of at most
MAX_YAML_BYTES, at most MAX_YAML_NODES nodes once aliases are expanded, ``duration`` up to MAX_DURATION,
``plant.arms`` up to MAX_ARMS, ``seed`` below MAX_SEED.
"""

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

FAULT_KINDS = ("FSJF", "LJF", "JPF", "JVF")
SENSOR_FAULT_MODES = ("bias", "frozen", "drift", "noise", "nonfinite")
RECONFIGURATION_STRATEGIES = ("auto", "brake", "current_velocity", "none")
CONTROLLERS = ("hybrid", "joint_hold")
DETECTORS = ("auto", "mlp_rbfn", "momentum", "none")
PLANT_PROFILES = ("ideal", "realistic")
FDI_METHODS = ("default", "paper")
LINK_MODES = ("lockstep", "realtime")
LINK_FAULT_KINDS = ("missing", "late", "out_of_order", "nonfinite")
LCM_URL_FORMS = "udpm://GROUP:PORT?ttl=0 with a multicast GROUP (224.0.0.0-239.255.255.255), memq://"
JOINTS_PER_ARM = 3
MAX_DURATION = 3600.0
"""[s] the longest run a scenario may ask for (one hour simulated, about 2.5 min of wall time at the full
diagram's 25x realtime); longer runs are split by the user."""
MAX_ARMS = 8
"""The most arms a scenario may have (the closed-form kinematics and the FDIs scale with m; 8 already
takes minutes per simulated second)."""
MAX_SEED = 2**53
"""Seeds must stay below this: the sensors keep their seed as a double, which holds every integer up to
2^53 exactly (larger seeds would round onto each other and two runs would share their noise)."""
MAX_YAML_BYTES = 1_000_000
"""Largest scenario file or override text [bytes] (a scenario is a few kB)."""
MAX_YAML_NODES = 200_000
"""Most nodes a scenario document may expand to once YAML aliases are followed (a billion-laughs alias
bomb of under 1 kB expands to millions)."""
MAX_MESSAGE_VALUE = 80
"""Characters of an offending value an error message shows (the rest is cut)."""


class ScenarioError(ValueError):
    """Invalid scenario input. ``field`` is the dotted key path, ``allowed`` what would be accepted."""

    def __init__(self, field_name: str, problem: str, allowed: typing.Optional[str] = None):
        self.field = field_name
        self.problem = problem
        self.allowed = allowed
        msg = f"scenario field '{field_name}': {problem}"
        if allowed:
            msg += f" (allowed: {allowed})"
        super().__init__(msg)

    def __reduce__(self):  # picklable, so an error raised in a campaign worker process reaches the parent
        return (ScenarioError, (self.field, self.problem, self.allowed))


# The realistic profile's values, one place (issue: a plant as hard as the real UARM II). Each is a
# documented assumption where ../REALISM.md found no measurement; the field docstrings below give the
# reason. Per joint of every arm: [joint 1, joint 2, joint 3].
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


@dataclass
class FrictionConfig:
    """Joint friction: viscous + Coulomb + stiction with a Stribeck drop (per joint of each arm, N m).
    At rest a joint holds until the external torque exceeds ``static``; sliding, the friction falls from
    ``static`` to ``coulomb`` over ``stribeck_velocity`` (linear drop, then flat), plus ``viscous`` x v.
    null = the profile's value."""

    viscous: typing.Optional[list[float]] = None
    """[N m s/rad] ideal: the SDF's 0.02 (bearing and eddy-current losses of a direct drive); realistic:
    the same 0.02, spread per run by ``spread.damping``."""

    coulomb: typing.Optional[list[float]] = None
    """Kinetic friction [N m]. ideal 0; realistic [0.05, 0.05, 0.025]: 1 % of the motors' peak torque, the
    order direct-drive motors show (assumption; the paper says only "significantly reduced")."""

    static: typing.Optional[list[float]] = None
    """Breakaway (static) friction [N m], >= coulomb. ideal 0; realistic 1.5 x coulomb (assumption: the
    usual ratio for lubricated bearings and brush-less motors with cogging)."""

    stribeck_velocity: typing.Optional[float] = None
    """[rad/s] over which friction falls from static to coulomb. 0.01 (assumption: a few encoder counts
    per sample at 20 Hz)."""


@dataclass
class BrakeConfig:
    """The pneumatic brake of every joint (paper §5-6: used to stop the arms before replanning and to
    produce locked-joint faults). It serves the supervisor's ``joint_brake_commanded`` and the LJF."""

    holding_torque: typing.Optional[list[float]] = None
    """[N m] the torque an engaged brake holds before it slips (per joint). ideal 1000 (a perfect lock);
    realistic 1.5 x the motor's peak torque [7.5, 7.5, 3.75] (assumption: sized so the motor cannot
    back-drive it)."""

    delay: typing.Optional[float] = None
    """[s] from the command to the brake gripping (and releasing), rounded to the plant step; must be
    below control.period. ideal 0; realistic 0.03 (pneumatic brakes engage in tens of ms: an order of
    magnitude, REALISM.md). An LJF grips at its onset (the fault is the grip itself)."""


@dataclass
class ActuatorConfig:
    """The direct-drive motor and its amplifier between the commanded and the applied torque."""

    bias: typing.Optional[list[float]] = None
    """[N m] largest constant torque offset per joint, drawn per run in +-bias (amplifier offset).
    ideal 0; realistic [0.02, 0.02, 0.01] (0.4 % of peak: assumption)."""

    gain_error: typing.Optional[float] = None
    """Largest relative error of the torque constant, drawn per joint and run in +-gain_error. ideal 0;
    realistic 0.05 (typical motor-constant tolerance)."""

    ripple: typing.Optional[list[float]] = None
    """[N m] amplitude of the cogging torque A sin(cycles q + phase) per joint (phase drawn per run).
    ideal 0; realistic [0.025, 0.025, 0.0125] (0.5 % of peak: direct-drive motors cog at about 1 %)."""

    ripple_cycles: typing.Optional[int] = None
    """Cogging periods per revolution (the motor's pole-slot pattern): 16 (assumption)."""

    noise: typing.Optional[list[float]] = None
    """[N m] std of the amplifier's current noise, a new sample every control period. ideal 0;
    realistic [0.005, 0.005, 0.0025] (0.1 % of peak: assumption)."""

    latency: typing.Optional[float] = None
    """[s] from the sample to the torque reaching the joint (computation and output), a multiple of the
    plant step, below control.period. ideal 0; realistic 0.005 (assumption: the paper's loop ran Matlab
    with mex drivers on a PC, some ms below one period; 10 ms already costs the shipped model 3/15 false
    alarms, REALISM.md)."""


@dataclass
class PlantSpreadConfig:
    """Per-run plant randomization: each value is the largest relative deviation, drawn uniformly per
    link or joint and per run from the run seed, so the plant differs from the model the controller and
    the FDIs assume."""

    mass: typing.Optional[float] = None
    """Link masses. ideal 0; realistic 0.05 (machined parts and motor tolerance)."""

    inertia: typing.Optional[float] = None
    """Link rotational inertias about their centres of mass. ideal 0; realistic 0.1 (the published values
    are themselves estimates)."""

    damping: typing.Optional[float] = None
    """Joint viscous friction. ideal 0; realistic 0.3 (bearings differ)."""

    friction: typing.Optional[float] = None
    """Coulomb and static friction (both by one factor per joint). ideal 0; realistic 0.3."""


@dataclass
class LinkInertiaConfig:
    """Nominal link inertial parameters (what the plant is built from before the spread, and what the
    controller and the FDIs assume). null = the profile's."""

    inertia: typing.Optional[list[float]] = None
    """[kg m^2] izz of links 1-3 about their centres of mass. ideal: the SDF's uniform bars (0.0031,
    0.0031, 0.0022); realistic: the published UARM II values [0.0075, 0.0075, 0.0060] (REALISM.md:
    Siqueira et al. 2009, read as about the centre of mass)."""

    com: typing.Optional[list[float]] = None
    """[m] centre of mass of links 1-3 from their proximal joint. ideal: the SDF's 0.1015 (mid-length);
    realistic: the published [0.096, 0.096, 0.077]."""


@dataclass
class PlantConfig:
    """The physical system (paper §2, §6)."""

    arms: int = 2
    """Number of arms m >= 2 holding the load (the paper's system has 2)."""

    profile: str = "ideal"
    """ideal (no joint friction, perfect locks and brakes, torque applied as commanded, every run the same
    plant) or realistic (the UARM II as far as it is known: friction with stiction, pneumatic brakes with a
    delay and a finite holding torque, actuator bias, ripple and latency, per-run spread of the plant's
    parameters, wrist F/T bias and drift). The profile fills in every realism key left unset (null)."""

    load_mass: float = 0.45
    """Load mass [kg]: 0.45 in the paper's sets 1 and 3, 0.025 in set 2."""

    time_step: float = 0.005
    """Discrete plant step [s]. 5 ms: 64-75x realtime for the bare chain (1 ms: 13-15x), loop closure
    below 1.2e-5 m in our runs, and load trajectories within 0.5 mm / 2.1 mrad of a 1 ms step
    (tests/test_plant.py checks 1 mm / 5 mrad); 1 ms is the accurate choice."""

    load_initial_pose: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Initial load pose [x, y, theta] in the table frame [m, m, rad]."""

    grasp_radius: float = 0.1
    """Distance [m] from the load's centre to each grasp point (half of the 0.2 m bar)."""

    base_radius: float = 0.55
    """Distance [m] from the initial load centre to each arm base in the default layout: arm i's base
    lies on the ray through its grasp point, 0.247 m from its wrist, elbows at 105 deg (well
    conditioned, far from joint limits)."""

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
    """[dx m, dy m, dtheta rad] campaign and training runs draw their start load pose uniformly within
    +-start_spread around ``load_initial_pose`` (the arm bases stay where the nominal pose puts them), so
    runs start from different configurations over the reachable workspace. ideal [0, 0, 0]; realistic
    [0.03, 0.03, 0.15]. A single scenario run starts at ``load_initial_pose`` as given."""


@dataclass
class SensorConfig:
    """The servo board's sensors, sampled at ``control.period`` (paper §6)."""

    encoder_counts_per_rev: int = 65536
    """Encoder resolution [counts/rev]: 2^16, 9.6e-5 rad per count."""

    position_noise_std: float = 1.0e-4
    """Additive Gaussian noise on each joint angle before quantization [rad] (about one count)."""

    velocity_filter_window: int = 8
    """Longest window [samples] of the adaptive-windowing velocity filter."""

    wrench_noise_std: list[float] = field(default_factory=lambda: [0.05, 0.05, 0.005])
    """Additive Gaussian noise on the wrist wrench [fx N, fy N, mz N m] (a small 6-axis F/T sensor)."""

    wrench_bias: typing.Optional[list[float]] = None
    """Largest constant offset of each wrist wrench component [fx N, fy N, mz N m], drawn per arm and run
    (strain gauges after taring). null = the plant profile's: ideal 0; realistic [0.2, 0.2, 0.02] (4 % of
    the 5 N squeeze: assumption)."""

    wrench_drift: typing.Optional[list[float]] = None
    """Largest slow drift rate of each component [N/s, N/s, N m/s], drawn per arm and run (thermal drift
    of the bridge). null = the profile's: ideal 0; realistic [0.02, 0.02, 0.002] (assumption)."""


@dataclass
class ControlConfig:
    """Controller settings."""

    period: float = 0.05
    """Control and sampling period [s] (paper §6: 0.05 s)."""

    controller: str = "hybrid"
    """hybrid (the paper's fault-free hybrid motion/squeeze control) or joint_hold (PD on joints, bring-up)."""

    motion_omega: float = 10.0
    """Natural frequency [rad/s] the load-space motion gains are designed for (on the model's load-space
    inertia). About 10 rad/s is stable at 20 Hz with backward-difference velocities; above ~15 it is not."""

    motion_zeta: float = 0.7
    """Damping ratio of the load-space motion loop."""

    squeeze_force: float = 5.0
    """Desired compression [N] each arm applies toward the load centre."""

    squeeze_kf: float = 10.0
    """Squeeze integral gain [1/s]. The force loop is a one-tick delay: stable for kf * period < 2."""

    squeeze_anti_windup: bool = True
    """Clamp each component of the squeeze integral to 2 squeeze_force + 5 [N or N m]. After an FSJF the
    lost torque is mostly squeeze torque: without the clamp the integral winds up until the fault is
    reconfigured (docs/results.md measures the stray with and without it)."""

    model_error: float = 0.0
    """Relative error of every inertia the controller assumes (links and load): model = true * (1 + e)."""

    hold_kp: list[float] = field(default_factory=lambda: [2.0, 2.0, 1.0])
    """Joint-space hold: proportional gains per joint of each arm [N m/rad] (about 10 rad/s on the
    ~0.01-0.02 kg m^2 joint inertias of the closed chain)."""

    hold_kd: list[float] = field(default_factory=lambda: [0.1, 0.1, 0.05])
    """Joint-space hold: derivative gains per joint of each arm [N m s/rad]. Kd T / I must stay well
    below 2 for the 20 Hz sampled derivative to be stable (10x these values diverge)."""

    hold_bias_torque: list[float] = field(default_factory=list)
    """Joint-space hold: constant extra torque on every joint (3m values) [N m]; empty = none."""


@dataclass
class FdiConfig:
    """Fault detection and isolation (paper §4). See coopft_drake/fdi/kinematic.py for the tests.

    ``method`` is a preset: it fills every field below that the scenario leaves at its default (null, or
    ``detector: auto``) with the method's value (FDI_METHOD_PRESETS); a value the scenario sets wins. A run
    uses :func:`resolve_fdi` of this config."""

    method: str = "default"
    """default (this project's detectors) or paper (the paper's §4 method as published, §6 parameters).
    paper fills in: detector mlp_rbfn (for auto), criterion paper (one class wins d samples), d = 4,
    delta = 4e-3, gamma_p1 = gamma_p2 = 0.05 and gamma_v1 = gamma_v2 = 1.5 (the Euclidean JPF/JVF tests),
    and it classifies the raw residual: it needs a model trained with residual_leak 0 (`coopft train
    --method paper`; the model used when ``model`` is null is the shipped paper_m{arms}.npz) and refuses
    any other. default fills in criterion joint and keeps the noise-based kinematic tests; it takes any
    model, with the leak the model was trained with. The scenario's method decides, never the model's."""

    detector: str = "auto"
    """FSJF/LJF detector: mlp_rbfn (the paper's per-arm MLPs + RBFN), momentum (the model-based baseline:
    generalised-momentum residuals into an RBFN), none, or auto (method paper: mlp_rbfn; default: mlp_rbfn
    when a model is given or one is shipped for the arm count, which is the case for 2 and 3 arms; else
    none, with a warning)."""

    model: typing.Optional[str] = None
    """Neural FDI model file (made by `coopft train`); null = the model shipped with the package for the
    arm count and method."""

    consecutive: int = 4
    """d of the fault criterion: a fault is declared when d consecutive samples agree (paper: d = 4; both
    methods)."""

    criterion: typing.Optional[str] = None
    """What the d samples must agree on; null = the method's (default: joint; paper: paper). joint: one
    joint's FSJF or LJF output wins d samples in a row, and the kind is LJF if the joint was at rest (zeta)
    in most of them, else FSJF (beyond the paper: the RBFN often alternates between the two kinds of the
    right joint); paper: one class wins d samples in a row. Measured side by side in docs/results.md."""

    max_joint_faults: int = 1
    """How many FSJF/LJF the neural FDI declares in a run, at most one per arm (paper: one fault at a time;
    1). With more, an arm with a declared fault is shown to the classifier as normal so a later fault of
    another arm can be isolated; but under the reconfigured law the other arm runs outside the MLPs'
    fault-free training data, and on the Fig 3 case a working joint of arm 2 is declared 0.25 s after the
    first switch (docs/results.md), so this stays opt-in."""

    zeta_threshold: float = 4.0e-3
    """delta_i [rad/s] of the RBFN's joint-at-rest indicators zeta_i = |q̇_i| < delta_i (paper: 4e-3; both
    methods)."""

    k_detect: float = 6.0
    """Kinematic FDI detection threshold: Mahalanobis distance of the arms' disagreement under the
    reading noise (6: below 1e-7 false alarms per test for Gaussian noise). Used by a test whose gamma is
    null."""

    k_isolate: float = 3.0
    """Kinematic FDI isolation threshold: Mahalanobis distance of the residual's position part after the
    re-estimate (eq 8, 9). A fault is isolated when exactly one joint passes; 3 keeps the right joint
    (1 % chance per sample to wait one more) while telling apart joints whose effects differ by little.
    Used by a test whose gamma is null."""

    gamma_p1: typing.Optional[float] = None
    """The paper's Euclidean JPF detection threshold (eq 6); null = the method's (default: the noise-based
    test, k_detect; paper: 0.05)."""

    gamma_p2: typing.Optional[float] = None
    """The paper's JPF isolation threshold (eq 8); null = the method's (default: noise-based, k_isolate;
    paper: 0.05)."""

    gamma_v1: typing.Optional[float] = None
    """The paper's JVF detection threshold (eq 9); null = the method's (default: noise-based, k_detect;
    paper: 1.5)."""

    gamma_v2: typing.Optional[float] = None
    """The paper's JVF isolation threshold (eq 9); null = the method's (default: noise-based, k_isolate;
    paper: 1.5)."""


FDI_METHOD_PRESETS = {
    "default": {"criterion": "joint"},
    "paper": {
        "detector": "mlp_rbfn",
        "criterion": "paper",
        "consecutive": 4,
        "zeta_threshold": 4.0e-3,
        "gamma_p1": 0.05,
        "gamma_p2": 0.05,
        "gamma_v1": 1.5,
        "gamma_v2": 1.5,
    },
}
"""What each ``fdi.method`` fills into the FdiConfig fields a scenario leaves at their defaults (paper:
§4.2 criterion, §6 parameters d = 4, gamma_p1 = gamma_p2 = 0.05, gamma_v1 = gamma_v2 = 1.5, delta =
4e-3). The paper method's raw residual is a property of the model (residual_leak 0), checked when the
model is loaded (coopft_drake.fdi.neural.check_model_method)."""


def resolve_fdi(config: FdiConfig) -> FdiConfig:
    """The FDI settings a run uses: a copy of ``config`` with its method's preset
    (FDI_METHOD_PRESETS) in every field left at its default; fields the scenario set are kept.
    Idempotent. The one place the method is applied (the diagram's FDI systems are built from it)."""
    defaults = FdiConfig()
    preset = FDI_METHOD_PRESETS[config.method]
    return dataclasses.replace(config, **{k: v for k, v in preset.items() if getattr(config, k) == getattr(defaults, k)})


@dataclass
class TrajectoryConfig:
    """Desired load motion."""

    goal: list[float] = field(default_factory=lambda: [0.03, 0.02, 0.1])
    """Load displacement from its initial pose [dx m, dy m, dtheta rad]."""

    duration: float = 3.0
    """Time to reach the goal [s]."""


@dataclass
class FaultConfig:
    """One injected fault (paper §3). Arms and joints are 1-based."""

    kind: str = "FSJF"
    """FSJF (free-swinging), LJF (locked), JPF (position reading), JVF (velocity reading)."""

    arm: int = 1
    """Faulty arm, 1..plant.arms."""

    joint: int = 1
    """Faulty joint of that arm, 1..3 (1 at the base)."""

    onset: float = 1.0
    """Onset time [s]."""

    clear: typing.Optional[float] = None
    """Time [s] the fault disappears (intermittent faults); null = permanent."""

    mode: str = "bias"
    """JPF/JVF only: bias (adds magnitude), frozen (holds the onset reading), drift (adds magnitude per
    second since the onset), noise (adds magnitude times a standard normal sample per tick), nonfinite
    (reads NaN)."""

    magnitude: float = 0.2
    """JPF/JVF only: bias [rad or rad/s], drift rate [rad/s or rad/s^2], or noise std."""


@dataclass
class LinkFaultConfig:
    """A fault of the LCM link itself, injected by the servo board into the statuses it publishes from
    ``onset`` on (``coopft servo``'s scenario only: it tests how the controller side reacts)."""

    kind: str = "missing"
    """missing (not sent), late (held back ``delay`` periods: sent in order, with its old sample time),
    out_of_order (the status of two periods ago is sent again, so its sequence number goes back), nonfinite
    (a NaN joint reading)."""

    onset: float = 1.0
    """Time [s] on the board's clock from which the statuses are affected."""

    clear: typing.Optional[float] = None
    """Time [s] the link recovers; null = never."""

    delay: int = 3
    """late only: periods each status is held back (3 x 0.05 s is older than the default max_status_age).
    No status at all arrives during the first ``delay`` periods, so a controller side whose
    ``link.max_missed_periods`` is below ``delay`` reports ``missing`` before the first late status."""


@dataclass
class LinkConfig:
    """The LCM link between the controller side and the servo board (``hardware: true`` / ``coopft servo``).
    Both processes must agree on the mode, the channels and the control period."""

    mode: str = "lockstep"
    """lockstep: the board advances one control period per command and the controller waits for each
    status (deterministic: same results as the in-process simulation); realtime: both sides run on the
    wall clock, the board applies a command when it arrives."""

    command_channel: str = "COOPFT_SERVO_COMMAND"
    """LCM channel of servo_command_t (controller side -> board)."""

    status_channel: str = "COOPFT_SERVO_STATUS"
    """LCM channel of servo_status_t (board -> controller side)."""

    max_missed_periods: int = 3
    """Link fault "missing" when no new status arrives for more than this many control periods in a row
    (0.15 s at 20 Hz: about the motion loop's time constant, 1/omega = 0.1 s)."""

    max_status_age: float = 0.1
    """Link fault "late" when a new status was sampled more than this [s] before the tick that reads it
    (two periods; lock-step statuses have age 0, real-time ones about the round-trip latency)."""

    status_timeout: float = 0.5
    """Lock-step: wall time [s] the controller waits for each status before it counts the period as missed
    (the board needs a few ms per period)."""

    command_timeout: float = 5.0
    """Wall time [s] the board waits for a command before it engages every brake and stops."""

    connect_timeout: float = 30.0
    """Wall time [s] each side waits for the other's first message (process start-up included)."""

    resend_interval: float = 0.2
    """Wall time [s] after which a side that got no answer sends its last message again (UDP may drop)."""

    faults: list[LinkFaultConfig] = field(default_factory=list)
    """Link faults the board injects (servo side only; the controller side ignores them)."""


@dataclass
class Scenario:
    """A whole run."""

    duration: float = 5.0
    """Simulated time [s]."""

    seed: int = 0
    """Seed of every random source in the run (sensor noise)."""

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
    """Injected faults; empty = fault-free."""

    reconfiguration: str = "auto"
    """auto, brake, current_velocity, none."""

    active_isolation: bool = False
    """Beyond the paper (its §7 future work): before switching after an FSJF, test which joint of the
    declared arm lost its actuator. The other arms brake, the declared arm's joints are released (with
    the load held by the braked arms the arm cannot move), a small test torque is pulsed on each of its
    joints, and the joint whose torque does not reach the wrist F/T sensor (J_f^T dh_f) is the free one;
    then the load is replanned from rest. Adds 0.2 s of braking to every FSJF (coopft_drake/supervisor)."""

    hardware: bool = False
    """true: the controller side talks over LCM (``lcm_url``) to a servo board (``coopft servo`` or the
    real board) instead of simulating the station in-process. The plant, sensors and ``faults`` then
    belong to the board's process; this side ignores ``faults``."""

    lcm_url: str = "udpm://239.255.76.67:7667?ttl=0"
    """LCM bus of the servo-board link: UDP multicast (ttl=0 keeps it on this machine; LCM's default
    group and port), or memq:// for one process (tests)."""

    link: LinkConfig = field(default_factory=LinkConfig)
    """The servo-board link's mode, channels and fault thresholds."""


def _schema_keys(schema) -> str:
    return ", ".join(f.name for f in dataclasses.fields(schema))


def shipped_scenario_text(name: str) -> str:
    """The text of the scenario shipped with the package as ``scenarios/NAME.yaml``."""
    import importlib.resources

    return (importlib.resources.files("coopft_drake.scenarios") / f"{name}.yaml").read_text()


DEFAULT_SCENARIO_YAML = shipped_scenario_text("fig3_fsjf")
"""The embedded default of `coopft simulate` and `coopft diagram` (SPEC §4): the paper's Figs 3-5 case, a
free-swinging joint fault at joint 1 of arm 1 from t = 1 s with the 0.45 kg load (scenarios/fig3_fsjf.yaml,
read from the package: one copy)."""


def default_scenario() -> Scenario:
    """The embedded default scenario (DEFAULT_SCENARIO_YAML). ``Scenario()`` itself is fault-free: an
    absent ``faults`` key means no faults."""
    return load_scenario(overrides=[DEFAULT_SCENARIO_YAML])


def load_scenario(filename: typing.Union[str, Path, None] = None, overrides: typing.Sequence[str] = ()) -> Scenario:
    """Loads the default scenario, then ``filename``, then each override YAML text, and validates.

    Raises:
        ScenarioError: unreadable file, unknown key, wrong type, or a value out of range.
    """
    scenario = Scenario()
    if filename is not None:
        path = Path(filename)
        if not path.is_file():
            raise ScenarioError("--scenario", f"cannot read file {str(path)!r}", "a readable YAML file")
        scenario = _load_checked(scenario, filename=str(path), source=str(path))
    for text in overrides:
        scenario = _load_checked(scenario, data=text, source="override")
    validate(scenario)
    return scenario


def _short(value) -> str:
    """repr(value) cut to MAX_MESSAGE_VALUE characters (error messages stay one readable line)."""
    text = repr(value)
    return text if len(text) <= MAX_MESSAGE_VALUE else text[: MAX_MESSAGE_VALUE - 3] + "..."


def _yaml_loader():
    """pyyaml's SafeLoader with numbers as a user means them (YAML 1.2): ``1e-3`` is a float (YAML 1.1
    reads it as a string), and sexagesimal ``1:30`` is not the integer 90 but a string, so a number field
    rejects it by name."""
    import re

    import yaml as pyyaml

    class Loader(pyyaml.SafeLoader):
        pass

    Loader.yaml_implicit_resolvers = {k: list(v) for k, v in pyyaml.SafeLoader.yaml_implicit_resolvers.items()}
    for first, resolvers in Loader.yaml_implicit_resolvers.items():
        Loader.yaml_implicit_resolvers[first] = [
            (tag, regexp) for tag, regexp in resolvers if tag not in ("tag:yaml.org,2002:float", "tag:yaml.org,2002:int")
        ]
    float_re = re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    )
    int_re = re.compile(r"^(?:[-+]?0b[0-1_]+|[-+]?0o?[0-7_]+|[-+]?(?:0|[1-9][0-9_]*)|[-+]?0x[0-9a-fA-F_]+)$")
    Loader.add_implicit_resolver("tag:yaml.org,2002:float", float_re, list("-+0123456789."))
    Loader.add_implicit_resolver("tag:yaml.org,2002:int", int_re, list("-+0123456789"))
    return Loader


def _expanded_size(node, memo: dict, budget: int) -> int:
    """Nodes of a composed YAML document with aliases followed (memoized, so a shared node costs one
    visit here however often it is referenced); stops counting past ``budget``."""
    key = id(node)
    if key in memo:
        return memo[key]
    memo[key] = 1  # a recursive alias counts once
    if isinstance(node.value, list):
        total = 1
        for item in node.value:
            for sub in item if isinstance(item, tuple) else (item,):
                total += _expanded_size(sub, memo, budget)
                if total > budget:
                    break
    else:
        total = 1
    memo[key] = total
    return total


def _parse_yaml(text: str, source: str):
    """The document of ``text`` (size- and alias-bounded), or ScenarioError naming ``source``."""
    import yaml as pyyaml

    if len(text.encode("utf-8", "replace")) > MAX_YAML_BYTES:
        raise ScenarioError(source, f"is larger than {MAX_YAML_BYTES} bytes", "a scenario of a few kB")
    loader = _yaml_loader()(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        if _expanded_size(node, {}, MAX_YAML_NODES) > MAX_YAML_NODES:
            raise ScenarioError(source, f"expands to more than {MAX_YAML_NODES} YAML nodes (aliases)", "a plain scenario")
        return loader.construct_document(node)
    except pyyaml.YAMLError as e:
        raise ScenarioError(source, f"not valid YAML: {str(e).splitlines()[0]}") from None
    except RecursionError:
        raise ScenarioError(source, "nests too deeply", "a plain scenario") from None
    finally:
        loader.dispose()


def _read_text(filename: str) -> str:
    """A scenario file's text, or ScenarioError naming ``--scenario``."""
    path = Path(filename)
    try:
        if path.stat().st_size > MAX_YAML_BYTES:
            raise ScenarioError("--scenario", f"{str(path)!r} is larger than {MAX_YAML_BYTES} bytes", "a scenario of a few kB")
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise ScenarioError("--scenario", f"{str(path)!r} is not UTF-8 text ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise ScenarioError(
            "--scenario", f"cannot read file {str(path)!r} ({e.strerror or e})", "a readable YAML file"
        ) from None


def _load_checked(defaults: Scenario, *, source: str, filename=None, data=None) -> Scenario:
    text = _read_text(filename) if filename else data
    raw = _parse_yaml(text, source)
    if raw is None:
        return defaults
    if not isinstance(raw, dict):
        raise ScenarioError(source, "the document must be a mapping of scenario keys", _schema_keys(Scenario))
    _check_keys(raw, Scenario, "")
    import yaml as pyyaml

    try:  # the checked document, re-emitted by pyyaml (unambiguous numbers): drake reads what was checked
        return yaml_load_typed(data=pyyaml.safe_dump(raw, sort_keys=False), defaults=defaults)
    except Exception as e:  # yaml_load_typed raises RuntimeError/TypeError/ValueError with C++-style text
        raise ScenarioError(source, str(e).splitlines()[0][: 2 * MAX_MESSAGE_VALUE]) from None


def _check_keys(raw, schema, prefix: str) -> None:
    """Rejects unknown keys with the dotted path and the allowed names (before yaml_load_typed)."""
    fields = {f.name: f for f in dataclasses.fields(schema)}
    for key, value in raw.items():
        path = f"{prefix}{key}"
        if key not in fields:
            raise ScenarioError(path, "unknown key", _schema_keys(schema))
        sub = _dataclass_of(fields[key].type)
        if sub is None:
            _check_type(path, value, fields[key].type)
            continue
        if typing.get_origin(fields[key].type) is list:
            if not isinstance(value, list):
                raise ScenarioError(path, f"must be a list of mappings ([] for none), got {_short(value)}", _schema_keys(sub))
            for i, item in enumerate(value):
                if not isinstance(item, dict):
                    raise ScenarioError(f"{path}[{i}]", f"must be a mapping, got {_short(item)}", _schema_keys(sub))
                _check_keys(item, sub, f"{path}[{i}].")
        elif isinstance(value, dict):
            _check_keys(value, sub, f"{path}.")
        else:
            raise ScenarioError(path, f"must be a mapping ({{}} for the defaults), got {_short(value)}", _schema_keys(sub))


def _type_name(tp) -> str:
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}.get(tp, str(tp))


def _check_type(path: str, value, tp) -> None:
    """Scalar and list-of-scalar type check with the field's path in the message."""
    if typing.get_origin(tp) is typing.Union:  # Optional[X]
        if value is None:
            return
        tp = [a for a in typing.get_args(tp) if a is not type(None)][0]
    if typing.get_origin(tp) is list:
        if not isinstance(value, list):
            raise ScenarioError(path, f"must be a list, got {_short(value)}")
        for i, item in enumerate(value):
            _check_type(f"{path}[{i}]", item, typing.get_args(tp)[0])
        return
    ok = {
        float: lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
        int: lambda v: isinstance(v, int) and not isinstance(v, bool),
        str: lambda v: isinstance(v, str),
        bool: lambda v: isinstance(v, bool),
    }.get(tp)
    if ok is not None and not ok(value):
        raise ScenarioError(path, f"must be {_type_name(tp)}, got {_short(value)}")


def _dataclass_of(tp) -> typing.Optional[type]:
    """The dataclass a field holds (directly or as list items), else None."""
    if typing.get_origin(tp) is list:
        tp = typing.get_args(tp)[0]
    return tp if dataclasses.is_dataclass(tp) else None


def _finite(path: str, value, *, positive=False, nonnegative=False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(path, f"must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ScenarioError(path, f"must be > 0, got {value!r}", "> 0")
    if nonnegative and value < 0:
        raise ScenarioError(path, f"must be >= 0, got {value!r}", ">= 0")


def _vector(path: str, values, length: typing.Optional[int]) -> None:
    if length is not None and len(values) != length:
        raise ScenarioError(path, f"needs {length} values, got {len(values)}")
    for i, v in enumerate(values):
        _finite(f"{path}[{i}]", v)


def validate(s: Scenario) -> None:
    """Checks ranges and consistency; raises ScenarioError naming the first bad field."""
    _finite("duration", s.duration, positive=True)
    if s.duration > MAX_DURATION:
        raise ScenarioError(
            "duration", f"{s.duration:g} s is longer than {MAX_DURATION:g} s", f"0 < duration <= {MAX_DURATION:g}"
        )
    if isinstance(s.seed, bool) or not isinstance(s.seed, int) or not 0 <= s.seed < MAX_SEED:
        raise ScenarioError("seed", f"got {_short(s.seed)}", "an integer 0 <= seed < 2**53 (seeds stay distinct as doubles)")
    p = s.plant
    if isinstance(p.arms, bool) or not isinstance(p.arms, int) or not 2 <= p.arms <= MAX_ARMS:
        raise ScenarioError("plant.arms", f"got {_short(p.arms)}", f"an integer from 2 to {MAX_ARMS}")
    _finite("plant.load_mass", p.load_mass, positive=True)
    _finite("plant.time_step", p.time_step, positive=True)
    _vector("plant.load_initial_pose", p.load_initial_pose, 3)
    _finite("plant.grasp_radius", p.grasp_radius, positive=True)
    _finite("plant.base_radius", p.base_radius, positive=True)
    reach = 3 * 0.203  # three UARM II links
    if not p.base_poses and not 0.0 < p.base_radius - p.grasp_radius < reach:
        raise ScenarioError(
            "plant.grasp_radius" if p.grasp_radius >= p.base_radius else "plant.base_radius",
            f"plant.grasp_radius {p.grasp_radius:g} m and plant.base_radius {p.base_radius:g} m put the grasps "
            f"{p.base_radius - p.grasp_radius:g} m from the bases",
            f"0 < base_radius - grasp_radius < {reach:.3f} m (an arm's reach)",
        )
    if p.base_poses:
        if len(p.base_poses) != p.arms:
            raise ScenarioError("plant.base_poses", f"needs one [x, y, yaw] per arm ({p.arms}), got {len(p.base_poses)}")
        for i, b in enumerate(p.base_poses):
            _vector(f"plant.base_poses[{i}]", b, 3)
    if p.elbows:
        if len(p.elbows) != p.arms:
            raise ScenarioError("plant.elbows", f"needs one value per arm ({p.arms}), got {len(p.elbows)}", "+1 or -1 each")
        for i, e in enumerate(p.elbows):
            if e not in (1, -1):
                raise ScenarioError(f"plant.elbows[{i}]", f"got {e!r}", "1 or -1")
    c = s.control
    _finite("control.period", c.period, positive=True)
    if c.controller not in CONTROLLERS:
        raise ScenarioError("control.controller", f"unknown controller {c.controller!r}", ", ".join(CONTROLLERS))
    _finite("control.motion_omega", c.motion_omega, positive=True)
    _finite("control.motion_zeta", c.motion_zeta, positive=True)
    _finite("control.squeeze_force", c.squeeze_force, nonnegative=True)
    _finite("control.squeeze_kf", c.squeeze_kf, nonnegative=True)
    if c.squeeze_kf * c.period >= 2.0:
        raise ScenarioError(
            "control.squeeze_kf", f"kf * period = {c.squeeze_kf * c.period:.3g} is unstable", f"< {2.0 / c.period:.4g}"
        )
    _finite("control.model_error", c.model_error)
    if not -0.9 < c.model_error < 10.0:
        raise ScenarioError("control.model_error", f"got {c.model_error}", "-0.9 < model_error < 10")
    if c.period + 1e-12 < p.time_step:
        raise ScenarioError(
            "control.period", f"{c.period} is shorter than plant.time_step {p.time_step}", ">= plant.time_step"
        )
    _vector("control.hold_kp", c.hold_kp, 3)
    _vector("control.hold_kd", c.hold_kd, 3)
    if c.hold_bias_torque:
        _vector("control.hold_bias_torque", c.hold_bias_torque, JOINTS_PER_ARM * p.arms)
    se = s.sensors
    if not isinstance(se.encoder_counts_per_rev, int) or se.encoder_counts_per_rev < 4:
        raise ScenarioError("sensors.encoder_counts_per_rev", f"got {se.encoder_counts_per_rev!r}", "an integer >= 4")
    _finite("sensors.position_noise_std", se.position_noise_std, nonnegative=True)
    if not isinstance(se.velocity_filter_window, int) or se.velocity_filter_window < 1:
        raise ScenarioError("sensors.velocity_filter_window", f"got {se.velocity_filter_window!r}", "an integer >= 1")
    _vector("sensors.wrench_noise_std", se.wrench_noise_std, 3)
    if min(se.wrench_noise_std) < 0:
        raise ScenarioError("sensors.wrench_noise_std", "values must be >= 0")
    if p.profile not in PLANT_PROFILES:
        raise ScenarioError("plant.profile", f"unknown profile {p.profile!r}", ", ".join(PLANT_PROFILES))
    validate_realism(s)
    if s.fdi.method not in FDI_METHODS:
        raise ScenarioError("fdi.method", f"unknown method {s.fdi.method!r}", ", ".join(FDI_METHODS))
    if s.fdi.detector not in DETECTORS:
        raise ScenarioError("fdi.detector", f"unknown detector {s.fdi.detector!r}", ", ".join(DETECTORS))
    if isinstance(s.fdi.consecutive, bool) or not isinstance(s.fdi.consecutive, int) or s.fdi.consecutive < 1:
        raise ScenarioError("fdi.consecutive", f"got {s.fdi.consecutive!r}", "an integer >= 1")
    if s.fdi.criterion is not None and s.fdi.criterion not in ("joint", "paper"):
        raise ScenarioError("fdi.criterion", f"unknown value {s.fdi.criterion!r}", "joint, paper, or null (the method's)")
    mj = s.fdi.max_joint_faults
    if isinstance(mj, bool) or not isinstance(mj, int) or not 1 <= mj <= s.plant.arms:
        raise ScenarioError("fdi.max_joint_faults", f"got {mj!r}", f"an integer from 1 to plant.arms ({s.plant.arms})")
    _finite("fdi.zeta_threshold", s.fdi.zeta_threshold, positive=True)
    _finite("fdi.k_detect", s.fdi.k_detect, positive=True)
    _finite("fdi.k_isolate", s.fdi.k_isolate, positive=True)
    for name in ("gamma_p1", "gamma_p2", "gamma_v1", "gamma_v2"):
        value = getattr(s.fdi, name)
        if value is not None:
            _finite(f"fdi.{name}", value, positive=True)
    _vector("trajectory.goal", s.trajectory.goal, 3)
    _finite("trajectory.duration", s.trajectory.duration, positive=True)
    if s.reconfiguration not in RECONFIGURATION_STRATEGIES:
        raise ScenarioError(
            "reconfiguration", f"unknown strategy {s.reconfiguration!r}", ", ".join(RECONFIGURATION_STRATEGIES)
        )
    for i, f in enumerate(s.faults):
        path = f"faults[{i}]"
        if f.kind not in FAULT_KINDS:
            raise ScenarioError(f"{path}.kind", f"unknown fault kind {f.kind!r}", ", ".join(FAULT_KINDS))
        if isinstance(f.arm, bool) or not isinstance(f.arm, int) or not 1 <= f.arm <= p.arms:
            raise ScenarioError(f"{path}.arm", f"arm {f.arm!r} out of range", f"1..{p.arms}")
        if isinstance(f.joint, bool) or not isinstance(f.joint, int) or not 1 <= f.joint <= JOINTS_PER_ARM:
            raise ScenarioError(f"{path}.joint", f"joint {f.joint!r} out of range", f"1..{JOINTS_PER_ARM}")
        _finite(f"{path}.onset", f.onset, nonnegative=True)
        if f.onset >= s.duration:
            raise ScenarioError(
                f"{path}.onset", f"onset {f.onset} is not before the end of the run", f"0 <= onset < duration ({s.duration})"
            )
        if f.clear is not None:
            _finite(f"{path}.clear", f.clear)
            if f.clear <= f.onset:
                raise ScenarioError(f"{path}.clear", f"clear {f.clear} is not after onset {f.onset}", "> onset, or null")
        if f.mode not in SENSOR_FAULT_MODES:
            raise ScenarioError(f"{path}.mode", f"unknown mode {f.mode!r}", ", ".join(SENSOR_FAULT_MODES))
        _finite(f"{path}.magnitude", f.magnitude)
    _check_fault_overlaps(s.faults)
    validate_link(s)


def _check_fault_overlaps(faults) -> None:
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
                    f"faults[{j}]",
                    f"a second {b.kind} on arm {b.arm} joint {b.joint} (faults[{i}] is one)",
                    "one fault of a kind per joint",
                )
            (a0, a1), (b0, b1) = interval(a), interval(b)
            if {a.kind, b.kind} == {"FSJF", "LJF"} and a0 < b1 and b0 < a1:
                raise ScenarioError(
                    f"faults[{j}]",
                    f"{b.kind} on arm {b.arm} joint {b.joint} overlaps the {a.kind} of faults[{i}] in time",
                    "a joint is either free-swinging or locked at a time",
                )


def profile_value(scenario: Scenario, key: str):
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


def _nonnegative_vector(path: str, values, length: int) -> None:
    _vector(path, values, length)
    for i, v in enumerate(values):
        if v < 0:
            raise ScenarioError(f"{path}[{i}]", f"must be >= 0, got {v!r}", ">= 0")


def validate_realism(s: Scenario) -> None:
    """The plant-profile keys: finite, non-negative, the right lengths, delays below one period."""
    p, c = s.plant, s.control
    per_joint = {
        "plant.friction.viscous": p.friction.viscous,
        "plant.friction.coulomb": p.friction.coulomb,
        "plant.friction.static": p.friction.static,
        "plant.brakes.holding_torque": p.brakes.holding_torque,
        "plant.actuator.bias": p.actuator.bias,
        "plant.actuator.ripple": p.actuator.ripple,
        "plant.actuator.noise": p.actuator.noise,
        "plant.links.inertia": p.links.inertia,
        "plant.links.com": p.links.com,
        "plant.start_spread": p.start_spread,
        "sensors.wrench_bias": s.sensors.wrench_bias,
        "sensors.wrench_drift": s.sensors.wrench_drift,
    }
    for path, values in per_joint.items():
        if values is not None:
            _nonnegative_vector(path, values, JOINTS_PER_ARM)
    scalars = {
        "plant.friction.stribeck_velocity": p.friction.stribeck_velocity,
        "plant.brakes.delay": p.brakes.delay,
        "plant.actuator.gain_error": p.actuator.gain_error,
        "plant.actuator.latency": p.actuator.latency,
        "plant.spread.mass": p.spread.mass,
        "plant.spread.inertia": p.spread.inertia,
        "plant.spread.damping": p.spread.damping,
        "plant.spread.friction": p.spread.friction,
    }
    for path, value in scalars.items():
        if value is not None:
            _finite(path, value, nonnegative=True)
    if p.friction.stribeck_velocity is not None and p.friction.stribeck_velocity <= 0:
        raise ScenarioError("plant.friction.stribeck_velocity", f"must be > 0, got {p.friction.stribeck_velocity!r}", "> 0")
    for path, value in (("plant.brakes.delay", p.brakes.delay), ("plant.actuator.latency", p.actuator.latency)):
        if value is not None and value >= c.period - 1e-12:
            raise ScenarioError(path, f"{value} s is not below control.period ({c.period} s)", f"0 <= value < {c.period}")
    for path, value in (("plant.spread.mass", p.spread.mass), ("plant.spread.inertia", p.spread.inertia)):
        if value is not None and value >= 0.9:
            raise ScenarioError(path, f"got {value}", "0 <= spread < 0.9 (a relative deviation)")
    for path, value in (("plant.spread.damping", p.spread.damping), ("plant.spread.friction", p.spread.friction)):
        if value is not None and value > 1.0:
            raise ScenarioError(path, f"got {value}", "0 <= spread <= 1 (a relative deviation)")
    if p.actuator.gain_error is not None and p.actuator.gain_error >= 0.5:
        raise ScenarioError("plant.actuator.gain_error", f"got {p.actuator.gain_error}", "0 <= gain_error < 0.5")
    rc = p.actuator.ripple_cycles
    if rc is not None and (isinstance(rc, bool) or not isinstance(rc, int) or rc < 1):
        raise ScenarioError("plant.actuator.ripple_cycles", f"got {rc!r}", "an integer >= 1")
    if p.links.inertia is not None and min(p.links.inertia) <= 0:
        raise ScenarioError("plant.links.inertia", "every value must be > 0", "> 0")
    if p.links.com is not None and not all(0 < v < 0.203 for v in p.links.com):
        raise ScenarioError("plant.links.com", f"got {p.links.com}", "0 < com < 0.203 (on the link)")
    coulomb, static = profile_value(s, "friction.coulomb"), profile_value(s, "friction.static")
    for k, (fc, fs) in enumerate(zip(coulomb, static, strict=True)):
        if fs < fc:
            raise ScenarioError(
                f"plant.friction.static[{k}]", f"{fs} is below the Coulomb friction {fc}", ">= plant.friction.coulomb"
            )


def check_lcm_url(url) -> None:
    """Raises ScenarioError naming ``lcm_url`` unless it is a UDP-multicast or memq LCM URL."""
    import re

    if not isinstance(url, str):
        raise ScenarioError("lcm_url", f"must be a string, got {url!r}", LCM_URL_FORMS)
    if url == "memq://" or re.fullmatch(r"memq://[A-Za-z0-9_.-]*", url):
        return
    m = re.fullmatch(r"udpm://(\d{1,3})\.(\d{1,3})\.(\d{1,3})\.(\d{1,3}):(\d{1,5})(\?[A-Za-z0-9_=&.]*)?", url)
    if m is None:
        raise ScenarioError("lcm_url", f"not an LCM URL: {url!r}", LCM_URL_FORMS)
    octets = [int(x) for x in m.groups()[:4]]
    if any(o > 255 for o in octets) or not 224 <= octets[0] <= 239:
        raise ScenarioError("lcm_url", f"{url!r} is not a multicast group address", LCM_URL_FORMS)
    if not 1 <= int(m.group(5)) <= 65535:
        raise ScenarioError("lcm_url", f"port {m.group(5)} out of range", "1..65535")
    for option in (m.group(6) or "?").lstrip("?").split("&"):
        if option and not re.fullmatch(r"(ttl|recv_buf_size)=\d+", option):
            raise ScenarioError("lcm_url", f"unknown option {option!r} in {url!r}", "ttl=N, recv_buf_size=N")


def validate_link(s: Scenario) -> None:
    """The hardware-link part of :func:`validate`."""
    check_lcm_url(s.lcm_url)
    k = s.link
    if k.mode not in LINK_MODES:
        raise ScenarioError("link.mode", f"unknown mode {k.mode!r}", ", ".join(LINK_MODES))
    for name in ("command_channel", "status_channel"):
        value = getattr(k, name)
        if not value or not all(c.isalnum() or c in "_-./" for c in value):
            raise ScenarioError(f"link.{name}", f"bad channel name {value!r}", "letters, digits, _ - . /")
    if k.command_channel == k.status_channel:
        raise ScenarioError("link.status_channel", "must differ from link.command_channel")
    if isinstance(k.max_missed_periods, bool) or not isinstance(k.max_missed_periods, int) or k.max_missed_periods < 0:
        raise ScenarioError("link.max_missed_periods", f"got {k.max_missed_periods!r}", "an integer >= 0")
    _finite("link.max_status_age", k.max_status_age, nonnegative=True)
    for name in ("status_timeout", "command_timeout", "connect_timeout", "resend_interval"):
        _finite(f"link.{name}", getattr(k, name), positive=True)
    for i, f in enumerate(k.faults):
        path = f"link.faults[{i}]"
        if f.kind not in LINK_FAULT_KINDS:
            raise ScenarioError(f"{path}.kind", f"unknown link fault {f.kind!r}", ", ".join(LINK_FAULT_KINDS))
        _finite(f"{path}.onset", f.onset, nonnegative=True)
        if f.clear is not None:
            _finite(f"{path}.clear", f.clear)
            if f.clear <= f.onset:
                raise ScenarioError(f"{path}.clear", f"clear {f.clear} is not after onset {f.onset}", "> onset, or null")
        if isinstance(f.delay, bool) or not isinstance(f.delay, int) or f.delay < 1:
            raise ScenarioError(f"{path}.delay", f"got {f.delay!r}", "an integer >= 1")


def dump_scenario(s: Scenario) -> str:
    """The scenario as YAML (every field, defaults included), e.g. to record next to a run's outputs."""
    return yaml_dump_typed(s)
