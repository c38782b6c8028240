"""The control loop's configs: the servo board's sensors, the controller and the desired load motion."""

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
from coopft_drake.scenario.plant import JOINTS_PER_ARM


@dataclass
class SensorConfig:
    """The servo board's sensors, sampled at ``control.period`` (paper §6)."""

    encoder_counts_per_rev: int = 65536
    """Encoder resolution [counts/rev], an integer >= 4: 2^16, 9.6e-5 rad per count."""

    position_noise_std: float = 1.0e-4
    """Additive Gaussian noise on each joint angle before quantization [rad] >= 0 (about one count)."""

    velocity_filter_window: int = 8
    """Longest window [samples] of the adaptive-windowing velocity filter, an integer >= 1."""

    wrench_noise_std: list[float] = field(default_factory=lambda: [0.05, 0.05, 0.005])
    """Additive Gaussian noise on the wrist wrench [fx N, fy N, mz N m], each >= 0 (a small 6-axis F/T
    sensor)."""

    wrench_bias: typing.Optional[list[float]] = None
    """Largest constant offset of each wrist wrench component [fx N, fy N, mz N m] >= 0, drawn per arm and
    run (strain gauges after taring). null = the plant profile's: ideal 0; realistic [0.2, 0.2, 0.02] (4 %
    of the 5 N squeeze: assumption)."""

    wrench_drift: typing.Optional[list[float]] = None
    """Largest slow drift rate of each component [N/s, N/s, N m/s] >= 0, drawn per arm and run (thermal
    drift of the bridge). null = the profile's: ideal 0; realistic [0.02, 0.02, 0.002] (assumption)."""

    def validate(self, path: str, scenario=None) -> None:
        """Raises ScenarioError naming the first bad field under ``path``."""
        integer_in(join(path, "encoder_counts_per_rev"), self.encoder_counts_per_rev, 4)
        finite(join(path, "position_noise_std"), self.position_noise_std, nonnegative=True)
        integer_in(join(path, "velocity_filter_window"), self.velocity_filter_window, 1)
        vector(join(path, "wrench_noise_std"), self.wrench_noise_std, 3)
        if min(self.wrench_noise_std) < 0:
            raise ScenarioError(join(path, "wrench_noise_std"), "values must be >= 0", ">= 0")
        for name in ("wrench_bias", "wrench_drift"):
            if getattr(self, name) is not None:
                nonnegative_vector(join(path, name), getattr(self, name), 3)


@dataclass
class ControlConfig:
    """Controller settings."""

    period: float = 0.05
    """Control and sampling period [s] > 0, at least plant.time_step (paper §6: 0.05 s)."""

    controller: str = choice("hybrid", ("hybrid", "joint_hold"), "controller")
    """hybrid (the paper's fault-free hybrid motion/squeeze control) or joint_hold (PD on joints, bring-up)."""

    motion_omega: float = 10.0
    """Natural frequency [rad/s] > 0 the load-space motion gains are designed for (on the model's
    load-space inertia). About 10 rad/s is stable at 20 Hz with backward-difference velocities; above ~15
    it is not."""

    motion_zeta: float = 0.7
    """Damping ratio > 0 of the load-space motion loop."""

    squeeze_force: float = 5.0
    """Desired compression [N] >= 0 each arm applies toward the load centre."""

    squeeze_kf: float = 10.0
    """Squeeze integral gain [1/s] >= 0. The force loop is a one-tick delay: stable for kf * period < 2."""

    squeeze_anti_windup: bool = True
    """Clamp each component of the squeeze integral to 2 squeeze_force + 5 [N or N m]. After an FSJF the
    lost torque is mostly squeeze torque: without the clamp the integral winds up until the fault is
    reconfigured (docs/results.md measures the stray with and without it)."""

    motion_integral: float = 2.0
    """Beyond the paper (its §2 law is PD): rate [1/s] >= 0 of the load-pose error integral added to the
    desired load wrench, in units of the motion stiffness (each tick adds period x motion_integral x K_p
    times the error; coopft_drake.control.hybrid.motion_integral). Static friction holds a PD-controlled
    load short of its goal (a few mm and up to 0.02 rad on the realistic plant); the integral pushes
    through it, and against a locked joint the FDI did not declare yet. Frozen while the brakes hold.
    0 = the paper's PD law. 2 against 0 measured on the validation split (docs/results.md, the load's
    pose error integrated)."""

    motion_integral_limit: list[float] = field(default_factory=lambda: [1.0, 1.0, 0.1])
    """Bound on each component of that integral wrench [N, N, N m], each >= 0 (anti-windup: a few
    times the load-space force the joints' static friction takes)."""

    model_error: float = 0.0
    """Relative error of every inertia the controller assumes (links and load), -0.9 < e < 10:
    model = true * (1 + e)."""

    hold_kp: list[float] = field(default_factory=lambda: [2.0, 2.0, 1.0])
    """Joint-space hold: proportional gains per joint of each arm [N m/rad] (about 10 rad/s on the
    ~0.01-0.02 kg m^2 joint inertias of the closed chain)."""

    hold_kd: list[float] = field(default_factory=lambda: [0.1, 0.1, 0.05])
    """Joint-space hold: derivative gains per joint of each arm [N m s/rad]. Kd T / I must stay well
    below 2 for the 20 Hz sampled derivative to be stable."""

    hold_bias_torque: list[float] = field(default_factory=list)
    """Joint-space hold: constant extra torque on every joint (3m values) [N m]; empty = none."""

    def validate(self, path: str, scenario) -> None:
        """Raises ScenarioError naming the first bad field under ``path`` (``scenario``: the plant step
        and arm count)."""
        finite(join(path, "period"), self.period, positive=True)
        check_choices(self, path)
        finite(join(path, "motion_omega"), self.motion_omega, positive=True)
        finite(join(path, "motion_zeta"), self.motion_zeta, positive=True)
        finite(join(path, "squeeze_force"), self.squeeze_force, nonnegative=True)
        finite(join(path, "squeeze_kf"), self.squeeze_kf, nonnegative=True)
        if self.squeeze_kf * self.period >= 2.0:
            raise ScenarioError(
                join(path, "squeeze_kf"),
                f"kf * period = {self.squeeze_kf * self.period:.3g} is unstable",
                f"< {2.0 / self.period:.4g}",
            )
        finite(join(path, "motion_integral"), self.motion_integral, nonnegative=True)
        nonnegative_vector(join(path, "motion_integral_limit"), self.motion_integral_limit, 3)
        finite(join(path, "model_error"), self.model_error)
        if not -0.9 < self.model_error < 10.0:
            raise ScenarioError(join(path, "model_error"), f"got {self.model_error}", "-0.9 < model_error < 10")
        time_step = scenario.plant.time_step
        if self.period + 1e-12 < time_step:
            raise ScenarioError(
                join(path, "period"), f"{self.period} is shorter than plant.time_step {time_step}", ">= plant.time_step"
            )
        vector(join(path, "hold_kp"), self.hold_kp, 3)
        vector(join(path, "hold_kd"), self.hold_kd, 3)
        if self.hold_bias_torque:
            vector(join(path, "hold_bias_torque"), self.hold_bias_torque, JOINTS_PER_ARM * scenario.plant.arms)


CONTROLLERS = allowed_values(ControlConfig, "controller")


@dataclass
class TrajectoryConfig:
    """Desired load motion."""

    goal: list[float] = field(default_factory=lambda: [0.03, 0.02, 0.1])
    """Load displacement from its initial pose [dx m, dy m, dtheta rad]."""

    duration: float = 3.0
    """Time to reach the goal [s] > 0."""

    def validate(self, path: str, scenario=None) -> None:
        """Raises ScenarioError naming the first bad field under ``path``."""
        vector(join(path, "goal"), self.goal, 3)
        finite(join(path, "duration"), self.duration, positive=True)
