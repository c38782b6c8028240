"""Fault detection and isolation settings (paper §4) and the method presets a run resolves them with."""

import dataclasses
import typing
from dataclasses import dataclass

from coopft_drake.scenario.checks import ScenarioError, allowed_values, check_choices, choice, finite, integer_in, join


@dataclass
class KnownJointFault:
    """A joint fault the controller side knows of before the run (e.g. a broken joint not yet repaired):
    the supervisor reconfigures for it at its first tick and the FSJF/LJF detector counts it as declared
    at t = 0. Arms and joints are 1-based. It describes what the controller side is told, not the plant:
    the plant's fault is a ``faults`` entry."""

    kind: str = choice("FSJF", ("FSJF", "LJF"), "kind")
    """FSJF (the joint swings free: §5.2 law) or LJF (the joint is locked: §5.3 law)."""

    arm: int = 1
    """Arm, 1..plant.arms."""

    joint: int = 1
    """Joint of that arm, 1..3."""

    def validate(self, path: str, scenario) -> None:
        """Raises ScenarioError naming the first bad field under ``path`` (``scenario``: the arm count)."""
        check_choices(self, path)
        arms = scenario.plant.arms
        integer_in(join(path, "arm"), self.arm, 1, arms, f"1..{arms}")
        integer_in(join(path, "joint"), self.joint, 1, 3, "1..3")


@dataclass
class FdiConfig:
    """Fault detection and isolation (paper §4). See coopft_drake/fdi/kinematic.py for the tests.

    ``method`` is a preset: it fills every field below that the scenario leaves at its default (null, or
    ``detector: auto``) with the method's value (FDI_METHOD_PRESETS); a value the scenario sets wins. A run
    uses :func:`resolve_fdi` of this config."""

    method: str = choice("default", ("default", "paper"), "method")
    """default (this project's detectors) or paper (the paper's §4 method as published, §6 parameters).
    paper fills in: detector mlp_rbfn (for auto), criterion paper (one class wins d samples), d = 4,
    delta = 4e-3, gamma_p1 = gamma_p2 = 0.05 and gamma_v1 = gamma_v2 = 1.5 (the Euclidean JPF/JVF tests),
    and it classifies the raw residual: it needs a model trained with residual_leak 0 (`coopft train
    --method paper`; the model used when ``model`` is null is the shipped paper_m{arms}.npz) and refuses
    any other. default fills in criterion joint and keeps the noise-based kinematic tests; it takes any
    model, with the leak the model was trained with. The scenario's method decides, never the model's."""

    detector: str = choice("auto", ("auto", "mlp_rbfn", "momentum", "none"), "detector")
    """FSJF/LJF detector: mlp_rbfn (the paper's per-arm MLPs + RBFN), momentum (the model-based baseline:
    generalised-momentum residuals into an RBFN), none, or auto (method paper: mlp_rbfn; default: mlp_rbfn
    when a model is given or one is shipped for the arm count, which is the case for 2 and 3 arms; else
    none, with a warning)."""

    model: typing.Optional[str] = None
    """Neural FDI model file (made by `coopft train`); null = the model shipped with the package for the
    arm count and method."""

    consecutive: int = 4
    """d of the fault criterion, an integer >= 1: a fault is declared when d consecutive samples agree
    (paper: d = 4; both methods)."""

    consecutive_after_fault: typing.Optional[int] = None
    """d of the fault criterion once a joint fault is declared (own declaration, active-test finding or
    known fault), an integer >= 1; null = ``consecutive``. Only matters with ``max_joint_faults`` >= 2: a
    working arm under a reconfigured law has a wider residual spread than the fault-free data the
    classifier learned, so a later fault needs more samples in a row to be declared."""

    confident_margin: typing.Optional[float] = 0.3
    """Beyond the paper, for the mlp_rbfn detector with the joint criterion, before any joint fault is
    declared: a joint is declared after ``consecutive`` - 1 samples in a row when the last one's RBFN
    vote is clear, its joint's output (FSJF or LJF) above every other class's, normal included, by at
    least this much (> 0); null = always d samples (paper: null; the momentum baseline keeps d). Chosen on
    the validation split (docs/results.md, a clear vote): 0.3 takes the MTD from 0.31 to 0.25 s."""

    confident_margin_after_fault: typing.Optional[float] = 0.3
    """Beyond the paper, for the mlp_rbfn detector once a joint fault is declared: a declaration (after
    ``consecutive_after_fault`` samples) also needs its last RBFN vote to lead every other class by at
    least this much (> 0); until one does, the run of votes goes on. The healthy arm's residual under a
    reconfigured law carries offsets the classifier reads as a fault with a small lead. null = any d
    votes (paper: null). Chosen on the validation split (docs/results.md, a clear vote)."""

    sensor_check: int = 2
    """Beyond the paper: the samples the kinematic FDI's velocity alarm (eq 9) must stay open without
    isolating a joint before, under the fault-free law, the supervisor brakes every joint for a sensor
    check (the standstill test's ticks: a held joint reads zero, so a reading that does not is the JVF),
    then replans the load from rest; the next check waits until that alarm has closed. An integer >= 0,
    0 = never (paper: 0). A declaration during the check is acted on at once. With the paper's Euclidean
    velocity tests (``gamma_v1`` or ``gamma_v2`` set) no standstill test runs and no alarm stays open
    unisolated, so no check starts. Measured in docs/results.md (the sensor check)."""

    criterion: typing.Optional[str] = choice(None, ("joint", "paper"), "value", null="the method's")
    """What the d samples must agree on; null = the method's (default: joint; paper: paper). joint: one
    joint's FSJF or LJF output wins d samples in a row, and the kind is LJF if the joint was at rest (zeta)
    in most of them, else FSJF (beyond the paper: the RBFN often alternates between the two kinds of the
    right joint); paper: one class wins d samples in a row. Measured side by side in docs/results.md."""

    max_joint_faults: typing.Optional[int] = None
    """How many FSJF/LJF the neural FDI declares in a run, an integer from 1 to plant.arms, at most one
    per arm; null = plant.arms (one per arm) when the model carries per-mode residual models (a mode MLP,
    or the fault-free MLP with the mode's residual scale), as the shipped default two-arm models do
    (``coopft train --mode-runs N`` / ``--modes-for MODEL`` add them), else 1 (the
    shipped three-arm model, the momentum baseline, a model trained without them; method paper: 1, the
    paper's one fault at a time). An arm with a declared fault is shown to the classifier as normal so
    that a later fault of another arm can be isolated, and each other arm is predicted by the model's MLP
    of the mode it works in. A spurious later declaration is tested and cancelled, which costs a pause of
    about 1.5 s, not the task, and the detector withdraws it and watches that arm again (measured in
    docs/results.md, "Several faults per run by default"). After an LJF the other arm's joints are tested
    in pair configurations; a joint no configuration can move is taken as declared. 1 restores one
    fault per run."""

    known_joint_faults: list[KnownJointFault] = dataclasses.field(default_factory=list)
    """Joint faults known before the run (:class:`KnownJointFault`); empty = none. At most one per joint."""

    zeta_threshold: float = 4.0e-3
    """delta_i [rad/s] > 0 of the RBFN's joint-at-rest indicators zeta_i = |q̇_i| < delta_i (paper: 4e-3;
    both methods)."""

    k_detect: float = 6.0
    """Kinematic FDI detection threshold > 0: Mahalanobis distance of the arms' disagreement under the
    reading noise (6: below 1e-7 false alarms per test for Gaussian noise). Used by a test whose gamma is
    null."""

    k_isolate: float = 3.0
    """Kinematic FDI isolation threshold > 0: Mahalanobis distance of the residual's position part after
    the re-estimate (eq 8, 9). A fault is isolated when exactly one joint passes; 3 keeps the right joint
    (1 % chance per sample to wait one more) while telling apart joints whose effects differ by little.
    Used by a test whose gamma is null."""

    velocity_lag: float = 0.1
    """Beyond the paper, >= 0: how much of the chain's acceleration the velocity readings' lag (the
    encoder's adaptive filter) puts into the arms' twist disagreement (eq 9), in periods. While the chain
    accelerates fast (an FSJF's swing: 8-15 rad/s^2), readings that are right make the twists disagree,
    and the noise-based velocity test widens its reading noise by velocity_lag x period x the acceleration
    above ``velocity_lag_acceleration``, so that swing is not taken for a JVF
    (coopft_drake.fdi.kinematic_statistics.lagged_velocity_sigma). 0 = the calibrated noise alone (paper:
    0). Used by a test whose gamma is null. Chosen on the validation split (docs/results.md, the velocity
    readings' lag)."""

    velocity_lag_acceleration: float = 5.0
    """[rad/s^2] >= 0: the chain's largest joint acceleration (from the angle readings) below which
    velocity_lag widens nothing (nor below the angle readings' noise). A wrong velocity reading jerks the
    chain through the controller (2-4 rad/s^2 measured); below this the test keeps its full sensitivity
    to it (paper: 0, unused)."""

    velocity_increment: float = 1.1
    """Beyond the paper: 0 (off) or >= 1, the velocity increment test's bound in units of the encoder
    filter's uncertainty band d (``sensors``: half a count plus 3 position_noise_std). The board derives
    each velocity reading v_k from its joint's encoder samples y by the end-fit adaptive filter, whose line
    passes within d of y_{k-1}: |y_k - y_{k-1} - T v_k| <= d for every reading it made, at any acceleration.
    A reading beyond velocity_increment x d in 2 ticks in a row is a JVF of that joint
    (coopft_drake.fdi.increment). 1.1 leaves a margin for rounding; below 1 it would declare readings the
    filter made. 0 for velocity sensors of their own (tachometers), which this bound does not hold for
    (paper: 0)."""

    alarm_jump: float = 20.0
    """Beyond the paper: 0 (off) or >= 1, in units of the position test's detection threshold (eq 6). In a
    tick where the arms' pose estimates disagree by at least this much and no joint is isolated yet (eq 8),
    among the alarm's first ISOLATION_SETTLED - 1 = 2 samples (from the third a single joint that passes
    is declared; coopft_drake.fdi.kinematic_fit), the kinematic FDI's corrected readings are the last
    tick's carried on (angles advanced at their velocities, velocities
    held: coopft_drake.fdi.substitution.carried_readings) instead of this tick's. A wrong angle reading
    moves both arms' estimate of the load pose, and a controller acting on it for one tick commands large
    torques at every joint, whose jolt then reads as a joint fault. A chain stretched by its own forces
    (the closure's compliance under a free joint's swing) opens an alarm near the threshold that grows
    over ticks (1-6 at its first sample, up to 10 measured); a wrong reading opens it at once (a 0.05 rad
    error: 40-60; paper: 0)."""

    lock_span: float = 2.0
    """Beyond the paper, for the joint criterion: 0 (off) or > 0, the kind of a declared joint by its
    angle readings, in units of the encoder filter's uncertainty band d (``sensors``: half a count plus 3
    position_noise_std): LJF when its readings over the samples that voted for it span at most lock_span
    x d, else FSJF. Two readings of one locked angle differ by at most 2 d (each is within d of it), from
    the first sample after the lock. 0 = LJF when zeta (|q̇| < zeta_threshold, from the velocity
    readings) held in most of those samples, which the encoder filter's lag misreads right after a lock
    (paper: 0; the paper's per-class criterion does not use it)."""

    lock_arm: bool = True
    """Beyond the paper, with lock_span > 0, once a joint fault is in force (declared, found by a test or
    known; the detector then masks its arm and looks for a later fault on another): when every vote was for
    the LJF class of a joint that moved over them (an FSJF by lock_span) while exactly one other joint of
    its arm was at rest by the same rule, that joint is declared an LJF instead. A lock stops its own
    encoder while the chain's other joints keep moving; under a reconfigured law the classifier, which sees
    the arm's residuals, can name a neighbour of the locked joint while right about the kind. Votes for the
    FSJF class keep their joint (a free joint swings while a neighbour can be still), and so do first
    faults: under the fault-free law the classifier names the locked joint, and a still neighbour of a free
    joint it calls locked is a coincidence. A lock a test has cancelled is not declared this way again, and
    the clear vote a declaration needs after a fault (confident_margin_after_fault) is the vote's own. No
    effect with lock_span 0 (paper: false)."""

    gamma_p1: typing.Optional[float] = None
    """The paper's Euclidean JPF detection threshold (eq 6), > 0; null = the method's (default: the
    noise-based test, k_detect; paper: 0.05)."""

    gamma_p2: typing.Optional[float] = None
    """The paper's JPF isolation threshold (eq 8), > 0; null = the method's (default: noise-based,
    k_isolate; paper: 0.05)."""

    gamma_v1: typing.Optional[float] = None
    """The paper's JVF detection threshold (eq 9), > 0; null = the method's (default: noise-based,
    k_detect; paper: 1.5)."""

    gamma_v2: typing.Optional[float] = None
    """The paper's JVF isolation threshold (eq 9), > 0; null = the method's (default: noise-based,
    k_isolate; paper: 1.5)."""

    def validate(self, path: str, scenario) -> None:
        """Raises ScenarioError naming the first bad field under ``path`` (``scenario``: the arm count)."""
        check_choices(self, path)
        integer_in(join(path, "consecutive"), self.consecutive, 1)
        integer_in(join(path, "sensor_check"), self.sensor_check, 0)
        if self.consecutive_after_fault is not None:
            integer_in(join(path, "consecutive_after_fault"), self.consecutive_after_fault, 1)
        arms = scenario.plant.arms
        if self.max_joint_faults is not None:
            integer_in(
                join(path, "max_joint_faults"), self.max_joint_faults, 1, arms, f"an integer from 1 to plant.arms ({arms})"
            )
        seen = set()
        for i, k in enumerate(self.known_joint_faults):
            kp = f"{join(path, 'known_joint_faults')}[{i}]"
            k.validate(kp, scenario)
            if (k.arm, k.joint) in seen:
                raise ScenarioError(kp, f"a second known fault of arm {k.arm} joint {k.joint}", "at most one per joint")
            seen.add((k.arm, k.joint))
        for name in ("confident_margin", "confident_margin_after_fault"):
            if getattr(self, name) is not None:
                finite(join(path, name), getattr(self, name), positive=True)
        finite(join(path, "velocity_lag"), self.velocity_lag, nonnegative=True)
        finite(join(path, "velocity_lag_acceleration"), self.velocity_lag_acceleration, nonnegative=True)
        finite(join(path, "velocity_increment"), self.velocity_increment, nonnegative=True)
        finite(join(path, "lock_span"), self.lock_span, nonnegative=True)
        finite(join(path, "alarm_jump"), self.alarm_jump, nonnegative=True)
        if 0.0 < self.alarm_jump < 1.0:
            raise ScenarioError(join(path, "alarm_jump"), f"{self.alarm_jump} is below 1", "0 (off) or a number >= 1")
        if 0.0 < self.velocity_increment < 1.0:
            problem = f"{self.velocity_increment} is below 1"
            raise ScenarioError(join(path, "velocity_increment"), problem, "0 (off) or a number >= 1")
        for name in ("zeta_threshold", "k_detect", "k_isolate", "gamma_p1", "gamma_p2", "gamma_v1", "gamma_v2"):
            value = getattr(self, name)
            if value is not None:
                finite(join(path, name), value, positive=True)


FDI_METHODS = allowed_values(FdiConfig, "method")
DETECTORS = allowed_values(FdiConfig, "detector")

FDI_METHOD_PRESETS = {
    "default": {"criterion": "joint"},
    "paper": {
        "detector": "mlp_rbfn",
        "criterion": "paper",
        "max_joint_faults": 1,
        "sensor_check": 0,
        "velocity_lag": 0.0,
        "velocity_lag_acceleration": 0.0,
        "velocity_increment": 0.0,
        "alarm_jump": 0.0,
        "lock_span": 0.0,
        "lock_arm": False,
        "confident_margin": None,
        "confident_margin_after_fault": None,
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


def joint_fault_limit(config: FdiConfig, arms: int, model_modes: bool = False) -> int:
    """The number of FSJF/LJF a run's detector may declare: ``max_joint_faults`` of the resolved config
    (the paper method's preset: 1), at most ``arms`` (the caller's arm count: one per arm); null meaning
    ``arms`` when the detector's model carries per-mode residual models (``model_modes``: mode MLPs or
    scaled fault-free ones), else 1."""
    value = resolve_fdi(config).max_joint_faults
    if value is None:
        return int(arms) if model_modes else 1
    return min(int(value), int(arms))


def resolve_fdi(config: FdiConfig) -> FdiConfig:
    """The FDI settings a run uses: a copy of ``config`` with its method's preset
    (FDI_METHOD_PRESETS) in every field left at its default; fields the scenario set are kept.
    Idempotent. The one place the method is applied (the diagram's FDI systems are built from it)."""
    defaults = FdiConfig()
    preset = FDI_METHOD_PRESETS[config.method]
    return dataclasses.replace(config, **{k: v for k, v in preset.items() if getattr(config, k) == getattr(defaults, k)})
