"""The structure key of a scenario: what fixes its built diagram (the values a run writes into the
context are blanked; what each part holds and why: coopft_drake.simulation.reuse)."""

import dataclasses
import hashlib

import numpy as np

from coopft_drake.faults.schedule import schedule_from_scenario
from coopft_drake.plant.realism import resolve_realism
from coopft_drake.plant.station import fault_updates
from coopft_drake.scenario import ControlConfig, PlantConfig, Scenario, TrajectoryConfig
from coopft_drake.simulation.controller_side import neural_detector


def structure_key(scenario: Scenario) -> str:
    """A digest of what fixes the diagram of ``scenario``: two scenarios with the same key differ only in
    values :meth:`~coopft_drake.simulation.diagram.CoopftDiagram.set_run` writes (the module text of
    coopft_drake.simulation.reuse)."""
    plant, control = dataclasses.replace(scenario.plant, load_mass=PlantConfig().load_mass), scenario.control
    if plant.base_poses:  # the start pose is per run (it places the bases otherwise)
        plant = dataclasses.replace(plant, load_initial_pose=PlantConfig().load_initial_pose)
    if neural_detector(scenario) != "momentum":
        control = dataclasses.replace(control, model_error=ControlConfig().model_error)
    per_run_free = dataclasses.replace(
        scenario,
        seed=0,
        duration=1.0,
        faults=[],
        trajectory=TrajectoryConfig(),
        replay=False,
        plant=plant,
        control=control,
    )
    updates = fault_updates(schedule_from_scenario(scenario.faults))
    text = repr(per_run_free) + repr(_realism_structure(scenario)) + repr(updates)  # dataclass reprs: every field
    return hashlib.sha256(text.encode()).hexdigest()


def _realism_structure(scenario: Scenario) -> tuple:
    """What of the plant profile the built diagram holds: which parts it has and the profile's constants
    built into them (the per-run draws go into the context: coopft_drake.simulation.reuse)."""
    r = resolve_realism(scenario)

    def values(a):
        return None if a is None else np.asarray(a, dtype=float).tolist()

    actuator = (values(r.ripple), r.ripple_cycles, values(r.torque_noise), r.latency) if r.has_actuator_model else None
    return (
        r.viscous is not None,
        (r.static > 0).tolist(),
        bool(np.any(r.static - r.coulomb > 0)),
        r.stribeck_velocity,
        values(r.holding_torque),
        r.brake_delay,
        values(r.link_inertia),
        values(r.link_com),
        actuator,
        r.has_wrench_offsets,
    )
