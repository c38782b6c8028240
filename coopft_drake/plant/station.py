"""The station: the cooperative plant and the servo board's sensors, behind named ports.

The controller side (FDI, supervisor, controllers) talks to the station only through these ports, so an
LCM hardware interface exposing the same names can replace it:

.. pydrake_system::

    name: station
    input_ports:
    - joint_torque_commanded
    - joint_brake_commanded (optional)
    output_ports:
    - joint_position_measured
    - joint_velocity_estimated
    - wrist_wrench_measured
    - plant_state
    - query_object

The measured outputs are what the servo board reads when it samples: direct functions of the plant's
current state with a noise sample drawn every control period (seeded by ``scenario.seed``). The
controller side reads them in its periodic updates (every ``control.period``), as the board does. At a
tick t_k the plant's own step is applied first, so the sample is the state at t_k + h (h =
``plant.time_step``) and the torque computed from it acts from t_k + h for one period
(tests/test_timing.py pins this down).

All vectors are stacked arm-major (arm 1 joints 1-3, arm 2 joints 1-3, ...). ``joint_torque_commanded``
passes the actuator model (``actuators``: gain error, bias, cogging, current noise, latency; realistic
profile only), the actuator fault injector (FSJF) and the SDF effort limits (``torque_limits``) before
it reaches the plant. ``joint_brake_commanded`` (1.0 = brake on, per joint) drives the joints' brakes
(``brakes``, coopft_drake/plant/brakes.py), which also grip at an LJF's onset: everything the plant does
happens inside this diagram, so a plain Simulator around the station gets it. Joint friction (stiction,
Stribeck drop, viscous) is part of the plant (``plant.friction``). The sensor fault channels sit after
the encoders (JPF, so a position fault also corrupts the derived velocity, as on the real board) and
after the velocity filter (JVF). The fault schedule comes from the scenario and is known only to this side.
``plant_state`` (true [q; v]) and ``query_object`` exist for logging and visualization only: nothing on
the controller side may read them (tests/test_wiring.py checks it).
"""

import dataclasses
from dataclasses import dataclass

import numpy as np
from pydrake.common import RandomDistribution
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    AffineSystem,
    ConstantVectorSource,
    LinearTransformDensity,
    MatrixGain,
    PassThrough,
    Saturation,
)

from coopft_drake.faults.channels import SensorFaultChannel
from coopft_drake.faults.injector import FaultInjector
from coopft_drake.faults.schedule import schedule_from_scenario
from coopft_drake.plant.actuator import ActuatorModel
from coopft_drake.plant.brakes import RELEASED_VELOCITY, JointBrakes
from coopft_drake.plant.cooperative import (
    CooperativePlant,
    actuation_order,
    add_cooperative_plant,
    set_plant_run,
    start_configuration,
)
from coopft_drake.plant.meshcat import add_meshcat_visualizer, set_top_down
from coopft_drake.plant.realism import resolve_realism
from coopft_drake.scenario import Scenario
from coopft_drake.sensors.encoders import JointEncoders
from coopft_drake.sensors.velocity_filter import AdaptiveVelocityFilter, default_band
from coopft_drake.sensors.wrist_ft import WristForceTorqueSensors

STATION_INPUTS = ("joint_torque_commanded", "joint_brake_commanded")
STATION_OUTPUTS = ("joint_position_measured", "joint_velocity_estimated", "wrist_wrench_measured")
"""The port names the controller side may use (identical on the hardware interface)."""


@dataclass
class Station:
    """The station diagram and the handles the run loop needs.

    Attributes:
        diagram: the station, a Diagram named ``station`` with the ports of :data:`STATION_OUTPUTS`,
            ``joint_torque_commanded``, ``joint_brake_commanded`` (optional), ``plant_state`` and
            ``query_object``.
        cooperative: the plant and its geometry (:class:`CooperativePlant`).
        system: the station as added to the caller's builder (``make_station(builder=...)``), else None.
        visualizer: the MeshcatVisualizer added for ``make_station(meshcat=...)``, else None.
    """

    diagram: Diagram
    cooperative: CooperativePlant
    system: object = None
    visualizer: object = None

    @property
    def plant(self):
        return self.cooperative.plant


def encoder_resolution(counts_per_rev: int) -> float:
    """Angle of one encoder count [rad]."""
    return 2.0 * np.pi / counts_per_rev


def velocity_filter_band(sensors) -> float:
    """[rad] the uncertainty band d of the board's velocity filter for ``sensors`` (a scenario's
    ``sensors``): half an encoder count plus 3 sigma of the position noise."""
    return default_band(encoder_resolution(sensors.encoder_counts_per_rev), sensors.position_noise_std)


def make_station(scenario: Scenario, builder: DiagramBuilder | None = None, meshcat=None) -> Station:
    """Builds the simulated station diagram (named ``station``) from the scenario.

    With ``builder`` the station is also added to it (``Station.system``), for a user's own diagram;
    with ``meshcat`` (a pydrake Meshcat) a top-down MeshcatVisualizer of its scene graph is added: to
    ``builder`` when given, else inside the station diagram (coopft_drake.plant.meshcat)."""
    outer = builder
    builder = DiagramBuilder()
    realism = resolve_realism(scenario)
    cp = add_cooperative_plant(builder, scenario.plant, realism)
    plant = cp.plant
    n = 3 * cp.num_arms
    period = scenario.control.period
    h = scenario.plant.time_step
    se = scenario.sensors
    res = encoder_resolution(se.encoder_counts_per_rev)

    schedule = schedule_from_scenario(scenario.faults)
    command = builder.AddNamedSystem("command_input", PassThrough(n))
    builder.ExportInput(command.get_input_port(), "joint_torque_commanded")
    torque = command.get_output_port()
    if realism.has_actuator_model:
        actuator = builder.AddNamedSystem(
            "actuators",
            ActuatorModel(
                dataclasses.replace(realism, latency=_on_step(realism.latency, h)),
                cp.position_indices,
                plant.num_multibody_states(),
                period,
                scenario.seed,
            ),
        )
        builder.Connect(torque, actuator.GetInputPort("joint_torque_commanded"))
        builder.Connect(plant.get_state_output_port(), actuator.GetInputPort("plant_state"))
        torque = actuator.GetOutputPort("joint_torque_actuated")
    injector = builder.AddNamedSystem("fault_injector", FaultInjector(schedule, n, step=_if_any(schedule, "FSJF", h)))
    builder.Connect(torque, injector.GetInputPort("joint_torque_commanded"))
    limits = builder.AddNamedSystem("torque_limits", Saturation(-cp.effort_limit, cp.effort_limit))
    builder.Connect(injector.GetOutputPort("joint_torque_applied"), limits.get_input_port())
    order = actuation_order(cp)
    permutation = np.zeros((plant.num_actuated_dofs(), n))
    permutation[order, np.arange(n)] = 1.0
    to_actuation = builder.AddNamedSystem("actuation_order", MatrixGain(permutation))
    builder.Connect(limits.get_output_port(), to_actuation.get_input_port())
    builder.Connect(to_actuation.get_output_port(), plant.get_actuation_input_port())
    _add_brakes_and_friction(builder, cp, schedule, period, _on_step(realism.brake_delay, h))

    encoders = builder.AddNamedSystem(
        "encoders",
        JointEncoders(cp.position_indices, plant.num_multibody_states(), res, se.position_noise_std, period, scenario.seed),
    )
    builder.Connect(plant.get_state_output_port(), encoders.GetInputPort("plant_state"))
    # JPF channel before the velocity filter: the board derives velocities from the (faulty) positions.
    position_faults = builder.AddNamedSystem(
        "position_fault_channel", SensorFaultChannel(schedule, "JPF", n, period, scenario.seed, _if_any(schedule, "JPF", h))
    )
    builder.Connect(encoders.GetOutputPort("position_measured"), position_faults.GetInputPort("reading"))

    velocity = builder.AddNamedSystem(
        "velocity_filter",
        AdaptiveVelocityFilter(n, period, velocity_filter_band(se), se.velocity_filter_window),
    )
    builder.Connect(position_faults.GetOutputPort("reading_out"), velocity.GetInputPort("position_measured"))
    velocity_faults = builder.AddNamedSystem(
        "velocity_fault_channel", SensorFaultChannel(schedule, "JVF", n, period, scenario.seed, _if_any(schedule, "JVF", h))
    )
    builder.Connect(velocity.GetOutputPort("velocity_estimated"), velocity_faults.GetInputPort("reading"))

    ft = builder.AddNamedSystem(
        "wrist_ft_sensors",
        WristForceTorqueSensors(
            [j.index() for j in cp.ft_joints],
            se.wrench_noise_std,
            period,
            scenario.seed,
            bias=realism.wrench_bias if realism.has_wrench_offsets else None,
            drift=realism.wrench_drift if realism.has_wrench_offsets else None,
        ),
    )
    builder.Connect(plant.get_reaction_forces_output_port(), ft.GetInputPort("reaction_forces"))

    builder.ExportOutput(position_faults.GetOutputPort("reading_out"), "joint_position_measured")
    builder.ExportOutput(velocity_faults.GetOutputPort("reading_out"), "joint_velocity_estimated")
    builder.ExportOutput(ft.GetOutputPort("wrench_measured"), "wrist_wrench_measured")
    builder.ExportOutput(plant.get_state_output_port(), "plant_state")
    builder.ExportOutput(cp.scene_graph.get_query_output_port(), "query_object")
    visualizer = None
    if meshcat is not None:
        set_top_down(meshcat, cp.geometry)
        if outer is None:
            visualizer = add_meshcat_visualizer(builder, cp.scene_graph.get_query_output_port(), meshcat)
    diagram = builder.Build()
    diagram.set_name("station")
    station = Station(diagram=diagram, cooperative=cp, visualizer=visualizer)
    if outer is not None:
        station.system = outer.AddNamedSystem("station", diagram)
        if meshcat is not None:
            station.visualizer = add_meshcat_visualizer(outer, station.system.GetOutputPort("query_object"), meshcat)
    return station


def set_station_run(station: Station, root_context, scenario: Scenario) -> None:
    """Writes ``scenario``'s per-run values into the station's part of ``root_context`` (a context of
    the station diagram or of a diagram holding it): the fault schedule (FSJF injector, LJF brakes,
    JPF/JVF channels), the noise seeds (encoders, wrist F/T sensors, fault-channel noise, actuator
    current noise), the plant profile's per-run draws (link masses and inertias, joint damping, static
    friction and its Stribeck drop, actuator gain / bias / cogging phase, wrist F/T bias and drift) and
    the start configuration. :func:`make_station` builds the structure; this sets a run on it, for a
    fresh build and a reused one alike. What stays structure: see
    :func:`coopft_drake.simulation.reuse.structure_key`."""
    schedule = schedule_from_scenario(scenario.faults)
    diagram = station.diagram
    cp = station.cooperative
    realism = resolve_realism(scenario)

    def sub(name):
        system = diagram.GetSubsystemByName(name)
        return system, system.GetMyMutableContextFromRoot(root_context)

    injector, ctx = sub("fault_injector")
    injector.set_schedule(ctx, schedule)
    brakes, ctx = sub("brakes")
    brakes.set_locks(ctx, schedule)
    for name in ("position_fault_channel", "velocity_fault_channel"):
        channel, ctx = sub(name)
        channel.set_run(ctx, schedule, scenario.seed)
    for name in ("encoders", "wrist_ft_sensors", "actuators"):
        if diagram.HasSubsystemNamed(name):
            system, ctx = sub(name)
            system.set_seed(ctx, scenario.seed)
    q0 = start_configuration(scenario.plant, cp.geometry)
    set_plant_run(cp, cp.plant.GetMyMutableContextFromRoot(root_context), realism, q0, scenario.plant.load_mass)
    if diagram.HasSubsystemNamed("actuators"):
        actuators, ctx = sub("actuators")
        actuators.set_draws(ctx, realism.torque_gain, realism.torque_bias, realism.ripple_phase)
    ft, ctx = sub("wrist_ft_sensors")
    if ft.has_offsets:
        ft.set_offsets(ctx, realism.wrench_bias, realism.wrench_drift)
    if diagram.HasSubsystemNamed("stribeck_size"):
        size, ctx = sub("stribeck_size")
        size.get_mutable_source_value(ctx).SetFromVector(_stribeck_matrix(cp, realism))


def fault_updates(schedule) -> tuple:
    """Which of the station's fault systems need updates at every plant step for ``schedule``: (any
    FSJF, any LJF with an onset after 0 or a clear, any frozen JPF, any frozen JVF). Part of the station's
    structure: a station built for a schedule serves any other with the same flags."""
    return (
        any(f.kind == "FSJF" for f in schedule),
        any(f.kind == "LJF" and (f.onset > 0.0 or f.clear is not None) for f in schedule),
        any(f.kind == "JPF" and f.mode == "frozen" for f in schedule),
        any(f.kind == "JVF" and f.mode == "frozen" for f in schedule),
    )


def _if_any(schedule, kind: str, step: float):
    """``step`` if the fault system of ``kind`` needs its per-step update for ``schedule``
    (:func:`fault_updates`), else None."""
    return step if fault_updates(schedule)[("FSJF", "LJF", "JPF", "JVF").index(kind)] else None


def _on_step(duration: float, time_step: float) -> float:
    """``duration`` rounded to a whole number of plant steps (what a discrete plant can resolve)."""
    return round(duration / time_step) * time_step


def _add_brakes_and_friction(builder: DiagramBuilder, cp: CooperativePlant, schedule, period: float, delay: float) -> None:
    """The brakes (coopft_drake/plant/brakes.py) and the sliding part of the Stribeck friction.

    Brakes: ``JointBrakes`` -> per arm, an affine map to the desired state of the arm's PD actuators
    (each brake pair: desired velocity 0 engaged, +-RELEASED_VELOCITY released; stiction actuators: 0).
    Friction: the stiction actuator (effort limit = static friction) holds a joint at rest and slides
    with the static friction; the Stribeck drop (static - coulomb) * clamp(v / v_s, -1, 1) is added
    back explicitly (bounded, so it cannot destabilise the step), leaving coulomb once |v| > v_s.
    """
    plant, r = cp.plant, cp.realism
    n = 3 * cp.num_arms
    brakes = builder.AddNamedSystem(
        "brakes",
        JointBrakes(schedule, n, period, delay, step=_if_any(schedule, "LJF", cp.plant.time_step())),
    )
    builder.ExportInput(brakes.GetInputPort("joint_brake_commanded"), "joint_brake_commanded")
    engaged = brakes.GetOutputPort("brake_engaged")
    brake_of = {
        a.index(): (k, side) for k, pair in enumerate(cp.brake_actuators) for side, a in zip((1.0, -1.0), pair, strict=True)
    }
    for i, arm in enumerate(cp.arm_instances):
        indices = sorted(plant.GetJointActuatorIndices(arm))
        na = len(indices)
        D, y0 = np.zeros((2 * na, n)), np.zeros(2 * na)
        for slot, index in enumerate(indices):
            if index in brake_of:
                k, side = brake_of[index]
                D[na + slot, k] = -side * RELEASED_VELOCITY
                y0[na + slot] = side * RELEASED_VELOCITY
        desired = builder.AddNamedSystem(f"arm{i + 1}_brake_desired_state", _affine(D, y0))
        builder.Connect(engaged, desired.get_input_port())
        builder.Connect(desired.get_output_port(), plant.get_desired_state_input_port(arm))
    if not np.any(r.static - r.coulomb > 0):
        return
    # The drop a clamp(v / v_s, -1, 1) per joint (a = static - coulomb, v_s = stribeck_velocity), in
    # drake's C++ systems: the clamp of the profile's v_s (structure), then y = A w with A = diag(a) put
    # at the joints' velocities, from a ConstantVectorSource, whose value is a context parameter (a run's
    # friction draws; its default this scenario's).
    n, nv, nq = len(cp.velocity_indices), plant.num_velocities(), plant.num_positions()
    select = np.zeros((n, plant.num_multibody_states()))
    select[np.arange(n), nq + cp.velocity_indices] = 1.0 / r.stribeck_velocity
    slope = builder.AddNamedSystem("stribeck_slope", MatrixGain(select))
    builder.Connect(plant.get_state_output_port(), slope.get_input_port())
    clamp = builder.AddNamedSystem("stribeck_clamp", Saturation(-np.ones(n), np.ones(n)))
    builder.Connect(slope.get_output_port(), clamp.get_input_port())
    drop = builder.AddNamedSystem("stribeck_drop", LinearTransformDensity(RandomDistribution.kUniform, n, nv))
    size = builder.AddNamedSystem("stribeck_size", ConstantVectorSource(_stribeck_matrix(cp, r)))
    builder.Connect(clamp.get_output_port(), drop.get_input_port_w_in())
    builder.Connect(size.get_output_port(), drop.get_input_port_A())
    builder.Connect(drop.get_output_port_w_out(), plant.get_applied_generalized_force_input_port())


def _stribeck_matrix(cp: CooperativePlant, r) -> np.ndarray:
    """A of the Stribeck drop of ``r`` (realism), column-major: (nv, 3m), a_k at (velocity of joint k, k)."""
    n, nv = len(cp.velocity_indices), cp.plant.num_velocities()
    A = np.zeros((nv, n))
    A[cp.velocity_indices, np.arange(n)] = np.maximum(r.static - r.coulomb, 0.0)
    return A.flatten(order="F")


def _affine(D: np.ndarray, y0: np.ndarray):
    """A stateless y = D u + y0 (drake's AffineSystem)."""
    ny, nu = D.shape
    return AffineSystem(np.zeros((0, 0)), np.zeros((0, nu)), np.zeros(0), np.zeros((ny, 0)), D, y0)
