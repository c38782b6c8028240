"""The plant profile resolved for one run: the profile's values for every realism key left null, and the
per-run draws (plant spread, actuator offsets, sensor bias) from the run seed.

Pure numpy: the station and the plant builder read a :class:`PlantRealism`; nothing on the controller
side may (it is plant truth).
"""

from dataclasses import dataclass

import numpy as np

from coopft_drake.scenario import JOINTS_PER_ARM, Scenario, profile_value

STREAM_PLANT = 11
"""numpy seed-sequence stream of the per-run plant draws (distinct from the sensor-noise streams)."""


@dataclass(frozen=True)
class PlantRealism:
    """Everything physical that differs from the ideal plant, resolved for one run. Arrays are stacked
    arm-major per joint (3m,), or per arm and link (m, 3), or per arm and wrench component (m, 3).

    Attributes:
        viscous: joint damping [N m s/rad] (None: keep the SDF's).
        coulomb, static: kinetic and breakaway friction [N m].
        stribeck_velocity: [rad/s].
        holding_torque: brake capacity [N m]; brake_delay [s].
        torque_gain, torque_bias: applied = gain * command + bias + ripple + noise.
        ripple, ripple_cycles, ripple_phase: cogging amplitude [N m], periods per rev, phase [rad].
        torque_noise: std [N m] per control period; latency [s].
        link_inertia, link_com: nominal izz [kg m^2] / centre [m] of links 1-3 (None: the SDF's).
        mass_scale, inertia_scale: (m, 3) per-run factors on each arm's link masses and inertias.
        wrench_bias: (m, 3) constant offsets; wrench_drift: (m, 3) drift rates per second.
        start_spread: (3,) [m, m, rad].
    """

    profile: str
    viscous: np.ndarray | None
    coulomb: np.ndarray
    static: np.ndarray
    stribeck_velocity: float
    holding_torque: np.ndarray
    brake_delay: float
    torque_gain: np.ndarray
    torque_bias: np.ndarray
    ripple: np.ndarray
    ripple_cycles: int
    ripple_phase: np.ndarray
    torque_noise: np.ndarray
    latency: float
    link_inertia: np.ndarray | None
    link_com: np.ndarray | None
    mass_scale: np.ndarray
    inertia_scale: np.ndarray
    wrench_bias: np.ndarray
    wrench_drift: np.ndarray
    start_spread: np.ndarray

    @property
    def has_friction(self) -> bool:
        return bool(np.any(self.static > 0) or np.any(self.coulomb > 0))

    @property
    def has_actuator_model(self) -> bool:
        """False when the torque is applied exactly as commanded (no actuator system is needed)."""
        return bool(
            self.latency > 0
            or np.any(self.torque_gain != 1.0)
            or np.any(self.torque_bias != 0)
            or np.any(self.ripple > 0)
            or np.any(self.torque_noise > 0)
        )

    @property
    def has_wrench_offsets(self) -> bool:
        return bool(np.any(self.wrench_bias != 0) or np.any(self.wrench_drift != 0))


def resolve_realism(scenario: Scenario) -> PlantRealism:
    """The run's :class:`PlantRealism`: profile values for null keys, then the per-run draws from
    ``scenario.seed`` (the same seed gives the same plant)."""
    m = scenario.plant.arms
    n = JOINTS_PER_ARM * m
    rng = np.random.default_rng([int(scenario.seed), STREAM_PLANT])

    def per_joint(key):
        return np.tile(np.asarray(profile_value(scenario, key), dtype=float), m)

    def uniform(scale, size):
        return rng.uniform(-1.0, 1.0, size) * float(scale)

    # One draw order, fixed, so adding a key later appends draws instead of shifting these.
    mass_scale = 1.0 + uniform(profile_value(scenario, "spread.mass"), (m, 3))
    inertia_scale = 1.0 + uniform(profile_value(scenario, "spread.inertia"), (m, 3))
    damping_scale = 1.0 + uniform(profile_value(scenario, "spread.damping"), n)
    friction_scale = 1.0 + uniform(profile_value(scenario, "spread.friction"), n)
    gain = 1.0 + uniform(profile_value(scenario, "actuator.gain_error"), n)
    bias = uniform(1.0, n) * per_joint("actuator.bias")
    phase = rng.uniform(0.0, 2.0 * np.pi, n)
    wrench_bias = uniform(1.0, (m, 3)) * np.asarray(profile_value(scenario, "sensors.wrench_bias"), dtype=float)
    wrench_drift = uniform(1.0, (m, 3)) * np.asarray(profile_value(scenario, "sensors.wrench_drift"), dtype=float)

    viscous = profile_value(scenario, "friction.viscous")
    viscous = None if viscous is None else np.tile(np.asarray(viscous, dtype=float), m) * damping_scale
    inertia, com = profile_value(scenario, "links.inertia"), profile_value(scenario, "links.com")
    return PlantRealism(
        profile=scenario.plant.profile,
        viscous=viscous,
        coulomb=per_joint("friction.coulomb") * friction_scale,
        static=per_joint("friction.static") * friction_scale,
        stribeck_velocity=float(profile_value(scenario, "friction.stribeck_velocity")),
        holding_torque=per_joint("brakes.holding_torque"),
        brake_delay=float(profile_value(scenario, "brakes.delay")),
        torque_gain=gain,
        torque_bias=bias,
        ripple=per_joint("actuator.ripple"),
        ripple_cycles=int(profile_value(scenario, "actuator.ripple_cycles")),
        ripple_phase=phase,
        torque_noise=per_joint("actuator.noise"),
        latency=float(profile_value(scenario, "actuator.latency")),
        link_inertia=None if inertia is None else np.asarray(inertia, dtype=float),
        link_com=None if com is None else np.asarray(com, dtype=float),
        mass_scale=mass_scale,
        inertia_scale=inertia_scale,
        wrench_bias=wrench_bias,
        wrench_drift=wrench_drift,
        start_spread=np.asarray(profile_value(scenario, "start_spread"), dtype=float),
    )
