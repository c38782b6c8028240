"""The controller side of the framework, added to any builder around a station with our port names:
trajectory, kinematic FDI (JPF/JVF, §5.1 substitution), FSJF/LJF detector (neural or momentum), supervisor
(§3) and controller (§2, §5.2, §5.3), and the factories that build each part from a scenario.

:func:`add_controller_side` is what :func:`coopft_drake.simulation.diagram.build_diagram` uses, and what a
user's own Drake stack uses (notebooks/your_stack.ipynb, docs/guide.md): the station may be the simulated
one (coopft_drake.plant.station.make_station), the LCM hardware station, or a user's own system with the
ports ``joint_position_measured``, ``joint_velocity_estimated``, ``wrist_wrench_measured`` (outputs) and
``joint_torque_commanded``, ``joint_brake_commanded`` (inputs); the controller side reads nothing else.
"""

import logging
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from coopft_drake.control.controller import HybridController
from coopft_drake.control.hybrid import LoadModel, design_gains
from coopft_drake.control.joint_hold import JointHoldController
from coopft_drake.control.trajectory import LoadPlan, LoadTrajectorySource, quintic_plan
from coopft_drake.fdi.kinematic import KinematicFdiConfig, reading_noise
from coopft_drake.fdi.kinematic_system import KinematicFDI
from coopft_drake.fdi.momentum import MomentumFDI
from coopft_drake.fdi.neural import (
    ModelError,
    NeuralFDI,
    check_model_method,
    default_model_path,
    fdi_model_path,
    load_model,
)
from coopft_drake.kinematics.arm_dynamics import load_space_inertia
from coopft_drake.kinematics.planar import load_mass_matrix
from coopft_drake.plant.cooperative import add_cooperative_plant, arm_inertias, load_inertia, start_configuration
from coopft_drake.plant.station import encoder_resolution, velocity_filter_band
from coopft_drake.scenario import Scenario, joint_fault_limit, resolve_fdi
from coopft_drake.supervisor import Supervisor


def neural_detector(scenario: Scenario) -> str:
    """The FSJF/LJF detector the scenario gets ("auto" resolved; fdi.method paper: mlp_rbfn)."""
    d = resolve_fdi(scenario.fdi).detector
    if d != "auto":
        return d
    if scenario.fdi.model or fdi_model_path(scenario.fdi, scenario.plant.arms, profile=scenario.plant.profile).is_file():
        return "mlp_rbfn"
    profile = scenario.plant.profile
    logging.getLogger("coopft_drake").warning(
        "no neural FDI model shipped for %d arms and the %s plant: FSJF/LJF are not detected (train one with "
        "`coopft train --arms %d%s`)",
        scenario.plant.arms,
        profile,
        scenario.plant.arms,
        " --profile realistic" if profile == "realistic" else "",
    )
    return "none"


def check_model_period(path, model, period: float) -> None:
    """The MLPs predict one control period ahead and the RBFN learned residuals of that period: a model
    serves only the period it was trained at."""
    if abs(model.control_period - period) > 1e-12:
        raise ModelError(
            f"{path} was trained at control.period {model.control_period} s, the scenario has {period} s "
            f"(train one with `coopft train --period {period}`)"
        )


def make_momentum_fdi(scenario: Scenario, cp) -> MomentumFDI:
    """The momentum-observer baseline: the nominal arm model with the scenario's model error."""
    path = scenario.fdi.model or default_model_path(scenario.plant.arms, "momentum")
    model = load_model(path, scenario.plant.arms)
    check_model_period(path, model, scenario.control.period)
    arms = [a.scaled(1.0 + scenario.control.model_error) for a in arm_inertias(cp)]
    f = resolve_fdi(scenario.fdi)
    return MomentumFDI(
        cp.geometry,
        arms,
        model.rbfn,
        scenario.control.period,
        f.consecutive,
        f.zeta_threshold,
        max_faults=joint_fault_limit(scenario.fdi, scenario.plant.arms),
        criterion=f.criterion,
        residual_leak=model.residual_leak,
        declared=known_joint_faults(scenario),
        consecutive_after_fault=f.consecutive_after_fault,
        **lock_options(scenario),
        link_input=scenario.hardware,
    )


def lock_options(scenario: Scenario) -> dict:
    """The joint criterion's kind options for the FSJF/LJF detectors (ActuatorFdiSystem): ``lock_span``
    [rad] (fdi.lock_span in units of the encoder filter's band; None: off) and ``lock_arm``."""
    f = resolve_fdi(scenario.fdi)
    on = f.lock_span > 0
    return {"lock_span": f.lock_span * velocity_filter_band(scenario.sensors) if on else None, "lock_arm": f.lock_arm and on}


def known_joint_faults(scenario: Scenario) -> np.ndarray:
    """The ``joint_faults`` declarations (2n: FSJF first, LJF next; 0.0 = declared at t = 0, NaN = none)
    of the scenario's ``fdi.known_joint_faults``."""
    n = 3 * scenario.plant.arms
    v = np.full(2 * n, np.nan)
    for k in scenario.fdi.known_joint_faults:
        v[(n if k.kind == "LJF" else 0) + 3 * (k.arm - 1) + (k.joint - 1)] = 0.0
    return v


def neural_model(scenario: Scenario) -> tuple:
    """(path, model) of the neural FDI model the scenario uses (``fdi.model``, or the one shipped for its
    arm count, method and plant profile), checked against the control period and the method
    (:func:`coopft_drake.fdi.neural.check_model_method`)."""
    f = resolve_fdi(scenario.fdi)
    m = scenario.plant.arms
    path = fdi_model_path(f, m, profile=scenario.plant.profile)
    model = load_model(path, m)
    check_model_period(path, model, scenario.control.period)
    check_model_method(path, model, f.method)
    return path, model


def make_neural_fdi(scenario: Scenario, cp=None, model=None) -> NeuralFDI:
    """The neural FDI with the scenario's model (:func:`neural_model`; ``model`` = an already loaded
    ``(path, model)``), criterion, d and delta after the method's preset
    (:func:`coopft_drake.scenario.resolve_fdi`)."""
    f = resolve_fdi(scenario.fdi)
    _, model = model or neural_model(scenario)
    limit = joint_fault_limit(scenario.fdi, scenario.plant.arms, model_modes=bool(model.modes))
    return NeuralFDI(
        model,
        scenario.control.period,
        f.consecutive,
        f.zeta_threshold,
        limit,
        f.criterion,
        declared=known_joint_faults(scenario),
        consecutive_after_fault=f.consecutive_after_fault,
        confident_margin=f.confident_margin,
        confident_margin_after_fault=f.confident_margin_after_fault,
        **lock_options(scenario),
        link_input=scenario.hardware,
    )


def kinematic_noise(scenario: Scenario, model=None) -> tuple:
    """(sigma_q, sigma_v, source) of the kinematic FDI's noise model: the calibration on fault-free data
    stored in the neural FDI model the run uses (``coopft train`` makes it); without a model, the
    encoder's datasheet values (resolution and ``sensors.position_noise_std``: a bring-up default, logged
    as such, which a calibrated deployment never uses). ``model``: an already loaded ``(path, model)``
    of :func:`neural_model`."""
    if neural_detector(scenario) == "mlp_rbfn":
        path, model = model or neural_model(scenario)
        noise = model.meta.get("kinematic_noise")
        if noise is None:
            raise ModelError(f"{path} holds no kinematic FDI noise calibration (retrain it with `coopft train`)")
        return float(noise["sigma_q"]), float(noise["sigma_v"]), f"calibrated ({path})"
    se = scenario.sensors
    sigma_q, sigma_v = reading_noise(
        encoder_resolution(se.encoder_counts_per_rev), se.position_noise_std, scenario.control.period
    )
    return sigma_q, sigma_v, "datasheet"


def sensor_check(scenario: Scenario) -> int:
    """The supervisor's sensor check (``fdi.sensor_check``, the method's): 0 with the paper's Euclidean
    velocity tests (``gamma_v1`` or ``gamma_v2`` set), under which the kinematic FDI runs no standstill
    test (the check's brake is for it) and its paper isolation keeps no alarm open unisolated."""
    f = resolve_fdi(scenario.fdi)
    return f.sensor_check if f.gamma_v1 is None and f.gamma_v2 is None else 0


def make_kinematic_fdi(scenario: Scenario, cp, model=None) -> KinematicFDI:
    """The kinematic FDI with its noise model from :func:`kinematic_noise` (``model``: as there)."""
    sigma_q, sigma_v, _ = kinematic_noise(scenario, model)
    f = resolve_fdi(scenario.fdi)  # fdi.method paper: the paper's Euclidean gammas unless the scenario sets them
    cfg = KinematicFdiConfig(
        sigma_q,
        sigma_v,
        f.k_detect,
        f.k_isolate,
        f.gamma_p1,
        f.gamma_p2,
        f.gamma_v1,
        f.gamma_v2,
        velocity_lag=f.velocity_lag,
        velocity_lag_acceleration=f.velocity_lag_acceleration,
        increment_threshold=f.velocity_increment * velocity_filter_band(scenario.sensors),
        alarm_jump=f.alarm_jump,
    )
    return KinematicFDI(cp.geometry, cfg, scenario.control.period, link_input=scenario.hardware)


def nominal_plan(scenario: Scenario) -> LoadPlan:
    """The scenario's desired load motion: rest-to-rest quintic from the initial pose by ``trajectory.goal``."""
    x0 = np.asarray(scenario.plant.load_initial_pose, dtype=float)
    return quintic_plan(x0, x0 + np.asarray(scenario.trajectory.goal, dtype=float), scenario.trajectory.duration)


def hybrid_design(scenario: Scenario, cp, q0=None) -> tuple:
    """(gains, load model) of the hybrid controller: designed on the controller's (possibly wrong) model
    of the scenario's load and arms at the start configuration ``q0`` (None: the plant's, ``cp.q0``)."""
    c = scenario.control
    scale = 1.0 + c.model_error
    load_izz = load_inertia(cp, scenario.plant.load_mass).CalcRotationalInertia().get_moments()[2]
    load = LoadModel(mass=scenario.plant.load_mass * scale, inertia_zz=load_izz * scale)
    arms = [a.scaled(scale) for a in arm_inertias(cp)]
    q0 = cp.q0 if q0 is None else q0
    m_eff = load_space_inertia(q0, cp.geometry, arms, load_mass_matrix(np.zeros(3), load.mass, load.inertia_zz))
    gains = design_gains(
        m_eff,
        c.motion_omega,
        c.motion_zeta,
        c.squeeze_kf,
        c.squeeze_force,
        c.squeeze_anti_windup,
        c.motion_integral,
        c.motion_integral_limit,
    )
    return gains, load


def make_hybrid_controller(scenario: Scenario, cp) -> HybridController:
    """The hybrid controller with the design of :func:`hybrid_design`."""
    return HybridController(cp.geometry, *hybrid_design(scenario, cp), scenario.control.period)


@dataclass
class ControllerSide:
    """Handles to the controller side added by :func:`add_controller_side` (None: not in this diagram)."""

    trajectory: LoadTrajectorySource
    kinematic_fdi: KinematicFDI
    controller: object
    neural_fdi: object = None
    supervisor: object = None
    known_faults: object = None
    plan: LoadPlan = None
    cooperative: object = None


def add_controller_side(builder: DiagramBuilder, station, scenario: Scenario, cooperative=None) -> ControllerSide:
    """Adds the controller side for ``scenario`` to ``builder`` and wires it to ``station`` (a system in
    the same builder with the station's port names); returns its handles.

    ``cooperative``: the CooperativePlant the controller side's models come from (geometry, start pose,
    joint limits, the nominal arm inertias); None = one built from ``scenario.plant`` (what a station of
    another make, e.g. a real robot behind LCM, needs). The station's ``link_status`` output, when it has
    one and ``scenario.hardware`` is set, goes to the supervisor (a link fault is a safe stop), to the
    kinematic FDI (a held status is not compared with the last one) and to the FSJF/LJF detector (which
    holds its decision over a held status).
    """
    cp = cooperative if cooperative is not None else add_cooperative_plant(DiagramBuilder(), scenario.plant)
    c = scenario.control
    plan = nominal_plan(scenario)
    detector = neural_detector(scenario)
    declares = detector in ("mlp_rbfn", "momentum") or bool(scenario.fdi.known_joint_faults)
    supervised = declares and scenario.reconfiguration != "none" and c.controller == "hybrid"
    trajectory = builder.AddNamedSystem("trajectory", LoadTrajectorySource(plan, with_replan_input=supervised))
    model = neural_model(scenario) if detector == "mlp_rbfn" else None  # loaded once, for both FDIs
    fdi = builder.AddNamedSystem("kinematic_fdi", make_kinematic_fdi(scenario, cp, model))
    builder.Connect(station.GetOutputPort("joint_position_measured"), fdi.GetInputPort("joint_position_measured"))
    builder.Connect(station.GetOutputPort("joint_velocity_estimated"), fdi.GetInputPort("joint_velocity_estimated"))
    if scenario.hardware:  # a held status is no new reading: the velocity increment test skips it
        builder.Connect(station.GetOutputPort("link_status"), fdi.GetInputPort("link_status"))
    if c.controller == "hybrid":
        controller = builder.AddNamedSystem("controller", make_hybrid_controller(scenario, cp))
        builder.Connect(trajectory.GetOutputPort("load_desired"), controller.GetInputPort("load_desired"))
        builder.Connect(station.GetOutputPort("wrist_wrench_measured"), controller.GetInputPort("wrist_wrench"))
    else:
        bias = c.hold_bias_torque or None
        controller = builder.AddNamedSystem("controller", JointHoldController(cp.q0, c.hold_kp, c.hold_kd, c.period, bias))
    builder.Connect(fdi.GetOutputPort("joint_position_corrected"), controller.GetInputPort("joint_position"))
    builder.Connect(fdi.GetOutputPort("joint_velocity_corrected"), controller.GetInputPort("joint_velocity"))
    builder.Connect(controller.GetOutputPort("joint_torque_commanded"), station.GetInputPort("joint_torque_commanded"))
    neural = None
    if detector in ("mlp_rbfn", "momentum"):
        neural = builder.AddNamedSystem(
            "neural_fdi", make_neural_fdi(scenario, cp, model) if detector == "mlp_rbfn" else make_momentum_fdi(scenario, cp)
        )
        builder.Connect(fdi.GetOutputPort("joint_position_corrected"), neural.GetInputPort("joint_position"))
        builder.Connect(fdi.GetOutputPort("joint_velocity_corrected"), neural.GetInputPort("joint_velocity"))
        builder.Connect(station.GetOutputPort("wrist_wrench_measured"), neural.GetInputPort("wrist_wrench"))
        builder.Connect(controller.GetOutputPort("joint_torque_commanded"), neural.GetInputPort("joint_torque_commanded"))
        builder.Connect(neural.GetOutputPort("joint_faults_in_force"), fdi.GetInputPort("actuator_faults"))
        # this tick's declarations too: the neural FDI holds in the tick a reading it uses is declared faulty
        builder.Connect(fdi.GetOutputPort("sensor_faults_now"), neural.GetInputPort("sensor_faults"))
        if scenario.hardware:  # a held status is no new reading: the neural FDI holds its decision over it
            builder.Connect(station.GetOutputPort("link_status"), neural.GetInputPort("link_status"))
    known = None
    if neural is None and scenario.fdi.known_joint_faults:
        known = builder.AddNamedSystem("known_joint_faults", ConstantVectorSource(known_joint_faults(scenario)))
        builder.Connect(known.get_output_port(), fdi.GetInputPort("actuator_faults"))
    if supervised:
        sup = builder.AddNamedSystem(
            "supervisor",
            Supervisor(
                cp.geometry,
                plan.goal,
                plan.t0 + plan.duration,
                c.period,
                scenario.reconfiguration,
                cp.joint_lower,
                cp.joint_upper,
                link_input=scenario.hardware,
                active_isolation=scenario.active_isolation,
                hedge=scenario.hedge and neural is not None,
                hedge_votes=scenario.hedge_votes,
                velocity_limit=cp.velocity_limit,
                sensor_check=sensor_check(scenario),
            ),
        )
        builder.Connect(fdi.GetOutputPort("sensor_alarm"), sup.GetInputPort("sensor_alarm"))
        builder.Connect(station.GetOutputPort("wrist_wrench_measured"), sup.GetInputPort("wrist_wrench"))
        if scenario.hardware:
            builder.Connect(station.GetOutputPort("link_status"), sup.GetInputPort("link_status"))
        builder.Connect(sup.GetOutputPort("joint_brake_commanded"), station.GetInputPort("joint_brake_commanded"))
        # the kinematic FDI's standstill test: a joint held by its brake must read zero velocity
        builder.Connect(sup.GetOutputPort("joint_brake_commanded"), fdi.GetInputPort("joint_brake_commanded"))
        if neural is not None:
            builder.Connect(neural.GetOutputPort("joint_faults"), sup.GetInputPort("joint_faults"))
            builder.Connect(sup.GetOutputPort("joint_brake_commanded"), neural.GetInputPort("joint_brake_commanded"))
            # the hedge (scenario.hedge; else both unused): the alarm brakes, the test's finding is declared
            builder.Connect(neural.GetOutputPort("fault_alarm"), sup.GetInputPort("fault_alarm"))
            builder.Connect(sup.GetOutputPort("joint_faults_found"), neural.GetInputPort("joint_faults_found"))
            # a declaration the supervisor's test cancelled is withdrawn (its arm watched again, by both FDIs)
            builder.Connect(sup.GetOutputPort("joint_faults_cancelled"), neural.GetInputPort("joint_faults_cancelled"))
        else:  # no detector: the supervisor acts on the known faults only
            builder.Connect(known.get_output_port(), sup.GetInputPort("joint_faults"))
        builder.Connect(fdi.GetOutputPort("joint_position_corrected"), sup.GetInputPort("joint_position"))
        builder.Connect(fdi.GetOutputPort("joint_velocity_corrected"), sup.GetInputPort("joint_velocity"))
        builder.Connect(sup.GetOutputPort("controller_mode"), controller.GetInputPort("controller_mode"))
        builder.Connect(sup.GetOutputPort("replan"), trajectory.GetInputPort("replan"))

    return ControllerSide(
        trajectory=trajectory,
        kinematic_fdi=fdi,
        controller=controller,
        neural_fdi=neural,
        supervisor=sup if supervised else None,
        known_faults=known,
        plan=plan,
        cooperative=cp,
    )


def set_controller_side_run(side: ControllerSide, root_context, scenario: Scenario) -> None:
    """Writes ``scenario``'s per-run values into the controller side's part of ``root_context``: the
    nominal plan (the trajectory's initial abstract state) and, supervised, the goal the supervisor sends
    the load to (its initial state) and the plan's end time.

    :func:`add_controller_side` builds the structure; this sets a run on it, for a fresh build and a
    reused one alike (``Supervisor.set_run``: its initial state and the plan end time, a context
    parameter). The controllers and FDIs hold no per-run values apart from what
    :func:`coopft_drake.simulation.reuse.structure_key` keeps in the key.
    """
    plan = nominal_plan(scenario)
    trajectory = side.trajectory
    trajectory.set_plan(trajectory.GetMyMutableContextFromRoot(root_context), plan)
    cp, controller = side.cooperative, side.controller
    if cp is not None:  # the start configuration the controller is designed at / holds
        q0 = start_configuration(scenario.plant, cp.geometry)
        ctx = controller.GetMyMutableContextFromRoot(root_context)
        if isinstance(controller, HybridController):
            controller.set_design(ctx, *hybrid_design(scenario, cp, q0))
        else:
            ctx.get_mutable_numeric_parameter(controller.reference_parameter_index()).SetFromVector(q0)
    sup = side.supervisor
    if sup is not None:
        sup.set_run(sup.GetMyMutableContextFromRoot(root_context), plan.goal, float(plan.t0 + plan.duration))
