"""The cooperative plant: m UARM II arms rigidly holding one load, as a discrete SAP MultibodyPlant.

The load closes a kinematic loop. Drake's tree cannot hold a loop, so:

- arm 1's wrist sensor body carries the load through a tree ``WeldJoint`` (``grasp_weld``);
- every other arm's wrist sensor body is tied to its grasp frame on the load with
  ``MultibodyPlant.AddWeldConstraint``, which needs the discrete SAP solver;
- each arm's wrist sensor body hangs on its link 3 through a ``WeldJoint`` named ``ft_weld``, whose
  reaction force is the wrist force/torque measurement.

The initial configuration is solved by planar 3R inverse kinematics from the load pose, so the loop
starts closed.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import PdControllerGains, RigidBody, RotationalInertia, SpatialInertia, WeldJoint
from pydrake.systems.framework import DiagramBuilder

from coopft_drake.kinematics.arm_dynamics import ArmInertia
from coopft_drake.kinematics.planar import (
    UARM2_LINK_LENGTHS,
    CooperativeGeometry,
    UnreachablePoseError,
    cooperative_inverse_kinematics,
    wrap_angle,
)
from coopft_drake.plant.brakes import BRAKE_KD
from coopft_drake.plant.models import (
    ARM_URL,
    LOAD_URL,
    WRIST_SENSOR_URL,
    ModelFileError,
    add_package_paths,
    arm_link_inertials,
    arm_link_ixx,
    arm_sdf_with_inertials,
    load_inertia_terms,
    load_sdf_with_mass,
    model_text,
    resolve_model_url,
)
from coopft_drake.plant.realism import PlantRealism, resolve_realism
from coopft_drake.scenario import PlantConfig, Scenario, ScenarioError

JOINT_NAMES = ("joint1", "joint2", "joint3")


def planar_transform(x: float, y: float, theta: float) -> RigidTransform:
    """A RigidTransform for a planar pose (rotation about z)."""
    return RigidTransform(RotationMatrix.MakeZRotation(theta), [x, y, 0.0])


def default_geometry(config: PlantConfig) -> CooperativeGeometry:
    """Bases and grasps from the scenario (explicit ``base_poses`` or the default circular layout).

    Grasp i sits on the load at angle alpha_i = pi + 2 pi (i - 1) / m from the load's x axis, at
    ``grasp_radius``; the end-effector x axis points into the load (beta_i = alpha_i + pi). In the default
    layout base i lies on the same ray at ``base_radius`` from the initial load centre, facing it.
    """
    m = config.arms
    x0, y0, th0 = config.load_initial_pose
    alphas = np.pi + 2.0 * np.pi * np.arange(m) / m
    grasps = np.array([[config.grasp_radius * np.cos(a), config.grasp_radius * np.sin(a), a + np.pi] for a in alphas])
    grasps[:, 2] = wrap_angle(grasps[:, 2])
    if config.base_poses:
        bases = np.array(config.base_poses, dtype=float)
    else:
        bases = np.array(
            [
                [x0 + config.base_radius * np.cos(a + th0), y0 + config.base_radius * np.sin(a + th0), a + th0 + np.pi]
                for a in alphas
            ]
        )
        bases[:, 2] = wrap_angle(bases[:, 2])
    return CooperativeGeometry(bases=bases, grasps=grasps, link_lengths=np.array(UARM2_LINK_LENGTHS))


@dataclass
class CooperativePlant:
    """Handles to what :func:`add_cooperative_plant` built.

    Attributes:
        plant, scene_graph: the Drake systems (named ``plant`` and ``scene_graph``).
        geometry: the closed-form kinematic description matching the plant.
        arm_instances: model instance of each arm (names ``arm{i}::uarm2``).
        sensor_bodies: wrist F/T sensor body of each arm.
        ft_joints: the ``ft_weld`` joint of each arm (reaction force = wrist wrench).
        load_body: the load.
        joints: per arm, its three revolute joints.
        position_indices: (3m,) index of each stacked joint angle in the plant's q (arm-major order).
        q0: (3m,) initial joint angles closing the loop.
        joint_lower, joint_upper, effort_limit, velocity_limit: (3m,) limits from the SDF.
        motor_actuators: per stacked joint, its motor (the SDF's actuator; fed ``actuation``).
        brake_actuators: per stacked joint, its brake: a pair of PD-controlled actuators with half the
            holding torque each (coopft_drake/plant/brakes.py).
        friction_actuators: per stacked joint, its stiction actuator (PD-controlled, effort limit = the
            static friction), or None where the joint has no dry friction.
        velocity_indices: (3m,) index of each stacked joint's velocity in the plant's v.
        realism: the resolved plant profile the plant was built for (plant truth); a run's own per-run
            draws go into its context (:func:`set_plant_run`).
        nominal_arms: per arm, the inertial parameters the plant was built from before the per-run
            spread: what a controller or an FDI may assume (:func:`arm_inertias`).
        link_bodies: per arm, its links 1-3; link_terms: per link, the nominal (mass, com, izz) and the
            model file's ixx (what :func:`set_plant_run` scales per run); load_terms: the load file's
            (mass, [ixx, iyy, izz, ixy, ixz, iyz]) (:func:`load_inertia`).
    """

    plant: MultibodyPlant
    scene_graph: object
    geometry: CooperativeGeometry
    arm_instances: list
    sensor_bodies: list
    ft_joints: list
    load_body: RigidBody
    joints: list
    position_indices: np.ndarray
    q0: np.ndarray
    joint_lower: np.ndarray
    joint_upper: np.ndarray
    effort_limit: np.ndarray
    velocity_limit: np.ndarray
    motor_actuators: list
    brake_actuators: list
    friction_actuators: list
    velocity_indices: np.ndarray
    realism: PlantRealism
    nominal_arms: list
    link_bodies: list
    link_terms: list
    load_terms: tuple

    @property
    def num_arms(self) -> int:
        return len(self.arm_instances)

    def stacked_positions(self, plant_q: np.ndarray) -> np.ndarray:
        """Arm-major stacked joint angles from the plant's generalized positions."""
        return np.asarray(plant_q)[self.position_indices]


def add_cooperative_plant(
    builder: DiagramBuilder, config: PlantConfig, realism: PlantRealism | None = None
) -> CooperativePlant:
    """Adds the cooperative plant (and its SceneGraph) to ``builder``.

    ``realism`` is the run's resolved plant profile (:func:`coopft_drake.plant.realism.resolve_realism`);
    None = ``config``'s profile with seed 0. The arms' links get the profile's nominal inertias times the
    per-run spread, the joints its viscous friction, and every joint a pair of brake actuators and (with
    dry friction) a stiction actuator (coopft_drake/plant/brakes.py); the station drives both.

    Raises:
        ScenarioError: fewer than 2 arms, or a load pose an arm cannot reach.
        ModelFileError: a model file is missing or unreadable.
    """
    if config.arms < 2:
        raise ScenarioError("plant.arms", f"must be >= 2, got {config.arms}", "2, 3, 4, ...")
    if realism is None:
        realism = resolve_realism(Scenario(plant=config))
    geometry = default_geometry(config)
    q0 = start_configuration(config, geometry)

    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=config.time_step, discrete_contact_approximation="sap"), builder
    )
    plant.set_name("plant")
    scene_graph.set_name("scene_graph")

    arms, sensors, ft_joints, joints, nominal_links = [], [], [], [], None
    for i in range(config.arms):
        parser = Parser(plant, model_name_prefix=f"arm{i + 1}")
        add_package_paths(parser.package_map())
        text = model_text(parser.package_map(), ARM_URL)
        source = str(resolve_model_url(parser.package_map(), ARM_URL))
        nominal_links = _nominal_links(text, realism, source)
        link_ixx = arm_link_ixx(text, source)
        true_links = spread_links(nominal_links, realism, i)  # the default; a run writes its own (set_plant_run)
        (arm,) = _parse_text(parser, ARM_URL, arm_sdf_with_inertials(text, true_links))
        (sensor_instance,) = _parse(parser, WRIST_SENSOR_URL)
        bx, by, byaw = geometry.bases[i]
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base", arm), planar_transform(bx, by, byaw))
        sensor = plant.GetBodyByName("sensor", sensor_instance)
        ft_joints.append(
            plant.AddJoint(WeldJoint("ft_weld", plant.GetFrameByName("tool", arm), sensor.body_frame(), RigidTransform()))
        )
        arms.append(arm)
        sensors.append(sensor)
        joints.append([plant.GetJointByName(n, arm) for n in JOINT_NAMES])

    parser = Parser(plant)
    load_path = resolve_model_url(parser.package_map(), LOAD_URL)
    (load_instance,) = parser.AddModelsFromString(load_sdf_with_mass(load_path, config.load_mass), "sdf")
    load_body = plant.GetBodyByName("load", load_instance)
    load_terms = load_inertia_terms(load_path)
    grasp_frames = [planar_transform(*g) for g in geometry.grasps]  # X_LG_i
    plant.AddJoint(WeldJoint("grasp_weld", sensors[0].body_frame(), load_body.body_frame(), grasp_frames[0].inverse()))
    for i in range(1, config.arms):
        plant.AddWeldConstraint(sensors[i], RigidTransform(), load_body, grasp_frames[i])

    flat = [j for arm_joints in joints for j in arm_joints]
    motors = [plant.get_joint_actuator(_actuator_of(plant, j)) for j in flat]
    gains = PdControllerGains(p=0.0, d=BRAKE_KD)
    brakes, friction = [], []
    for k, j in enumerate(flat):
        pair = []
        for side in ("a", "b"):  # released, the two pull against each other at their limits: net zero
            brake = plant.AddJointActuator(f"{j.name()}_brake_{side}", j, 0.5 * float(realism.holding_torque[k]))
            brake.set_controller_gains(gains)
            pair.append(brake)
        brakes.append(tuple(pair))
        if realism.static[k] > 0.0:
            stiction = plant.AddJointActuator(f"{j.name()}_friction", j, float(realism.static[k]))
            stiction.set_controller_gains(gains)
            friction.append(stiction)
        else:
            friction.append(None)
    if realism.viscous is not None:
        for j, b in zip(flat, realism.viscous, strict=True):
            j.set_default_damping(float(b))
    plant.Finalize()
    link_bodies = [[plant.GetBodyByName(f"link{k}", arm) for k in (1, 2, 3)] for arm in arms]
    link_terms = list(zip(nominal_links, link_ixx, strict=True))

    position_indices = np.array([j.position_start() for j in flat])
    for j, q in zip(flat, q0, strict=True):
        j.set_default_angle(q)
    return CooperativePlant(
        plant=plant,
        scene_graph=scene_graph,
        geometry=geometry,
        arm_instances=arms,
        sensor_bodies=sensors,
        ft_joints=ft_joints,
        load_body=load_body,
        joints=joints,
        position_indices=position_indices,
        q0=q0,
        joint_lower=np.array([j.position_lower_limit() for j in flat]),
        joint_upper=np.array([j.position_upper_limit() for j in flat]),
        effort_limit=np.array([a.effort_limit() for a in motors]),
        velocity_limit=np.array([j.velocity_upper_limits()[0] for j in flat]),
        motor_actuators=motors,
        brake_actuators=brakes,
        friction_actuators=friction,
        velocity_indices=np.array([j.velocity_start() for j in flat]),
        realism=realism,
        nominal_arms=[_arm_inertia(nominal_links, s, geometry.link_lengths) for s in sensors],
        link_bodies=link_bodies,
        link_terms=link_terms,
        load_terms=load_terms,
    )


def start_configuration(config: PlantConfig, geometry: CooperativeGeometry) -> np.ndarray:
    """(3m,) joint angles closing the chain at the start pose ``config.load_initial_pose`` (ScenarioError
    naming the key when an arm cannot reach it)."""
    x0 = np.asarray(config.load_initial_pose, dtype=float)
    try:
        return cooperative_inverse_kinematics(x0, geometry, config.elbows or None)
    except UnreachablePoseError as e:
        raise ScenarioError("plant.load_initial_pose", str(e), "a pose every arm can reach") from None


def load_inertia(cp: CooperativePlant, mass: float) -> SpatialInertia:
    """The load's spatial inertia at ``mass``: the model file's inertia scaled with the mass (uniform
    density), as load_sdf_with_mass writes it; computed from the file, whatever load the plant was built
    with, so that a run's plant does not depend on the diagram it runs in."""
    m_file, terms = cp.load_terms
    scale = float(mass) / m_file
    return SpatialInertia.MakeFromCentralInertia(float(mass), [0.0, 0.0, 0.0], RotationalInertia(*[t * scale for t in terms]))


def spread_links(nominal_links, realism: PlantRealism, arm: int) -> list:
    """[(mass, com, izz about the centre)] of links 1-3 of ``arm`` with the run's spread: the nominal
    mass and izz scaled by the profile's per-run factors."""
    return [
        (mass * realism.mass_scale[arm, k], com, izz * realism.inertia_scale[arm, k])
        for k, (mass, com, izz) in enumerate(nominal_links)
    ]


def _set_static_friction(cp: CooperativePlant, static) -> None:
    """The stiction actuators' effort limits (a plant value, outside the context)."""
    for actuator, value in zip(cp.friction_actuators, static, strict=True):
        if actuator is not None:
            actuator.set_effort_limit(float(value))


def restore_plant_model(cp: CooperativePlant) -> None:
    """Writes back the plant model values :func:`set_plant_run` changes outside the context (the stiction
    actuators' effort limits) to those of the scenario the plant was built for, so that after a run the
    diagram's default contexts hold that scenario again."""
    _set_static_friction(cp, cp.realism.static)


def set_plant_run(cp: CooperativePlant, plant_context, realism: PlantRealism, q0, load_mass: float) -> None:
    """Writes one run's plant into ``plant_context`` (the plant's context): the per-run link masses and
    inertias (the profile's spread: mass scaled, ixx with it, iyy = izz scaled, as the model file's
    inertials are written by arm_sdf_with_inertials), the load's mass (its inertia with it: uniform
    density, as load_sdf_with_mass writes it), the joint damping, and the start configuration ``q0`` at
    rest. The static friction of each stiction actuator is its effort limit, which Drake keeps
    in the plant, not in the context: it is written into the plant (the diagram serves one run at a time;
    :func:`restore_plant_model` writes the build's values back after it).
    ``realism`` must have the structure the plant was built for (coopft_drake.simulation.reuse)."""
    nominal = [n for n, _ in cp.link_terms]
    for i, bodies in enumerate(cp.link_bodies):
        for body, (mass, com, izz), (n, ixx) in zip(bodies, spread_links(nominal, realism, i), cp.link_terms, strict=True):
            inertia = RotationalInertia(ixx * mass / n[0], izz, izz)
            body.SetSpatialInertiaInBodyFrame(
                plant_context, SpatialInertia.MakeFromCentralInertia(mass, [com, 0.0, 0.0], inertia)
            )
    cp.load_body.SetSpatialInertiaInBodyFrame(plant_context, load_inertia(cp, load_mass))
    flat = [j for arm_joints in cp.joints for j in arm_joints]
    if realism.viscous is not None:
        for j, b in zip(flat, realism.viscous, strict=True):
            j.SetDamping(plant_context, float(b))
    _set_static_friction(cp, realism.static)
    for j, q in zip(flat, q0, strict=True):
        j.set_angle(plant_context, float(q))
        j.set_angular_rate(plant_context, 0.0)


@dataclass(frozen=True)
class JointLimits:
    """What a plan or a start pose is checked against, without a plant: the plant's ``geometry`` and the
    SDF's ``joint_lower``, ``joint_upper`` (3m,)."""

    geometry: CooperativeGeometry
    joint_lower: np.ndarray
    joint_upper: np.ndarray


_JOINT_LIMITS: dict = {}


def joint_limits(config: PlantConfig) -> JointLimits:
    """The :class:`JointLimits` of ``config``'s plant, from one plant built per distinct config in this
    process (a run's scenario construction needs the limits, not a plant of its own)."""
    key = repr(config)
    if key not in _JOINT_LIMITS:
        cp = add_cooperative_plant(DiagramBuilder(), config)
        _JOINT_LIMITS[key] = JointLimits(cp.geometry, cp.joint_lower.copy(), cp.joint_upper.copy())
    return _JOINT_LIMITS[key]


def _nominal_links(text: str, realism: PlantRealism, source: str) -> list:
    """[(mass, com, izz about the centre)] of links 1-3: the SDF's, with the profile's nominal inertias and
    centres where it gives them."""
    links = arm_link_inertials(text, source)
    if realism.link_inertia is not None:
        links = [(m, c, float(i)) for (m, c, _), i in zip(links, realism.link_inertia, strict=True)]
    if realism.link_com is not None:
        links = [(m, float(c), i) for (m, _, i), c in zip(links, realism.link_com, strict=True)]
    return links


def _arm_inertia(links, sensor: RigidBody, link_lengths) -> ArmInertia:
    """The closed-form arm model of links [(mass, com, izz about the centre)] with the wrist sensor body
    (welded at the tip of link 3) lumped into link 3."""
    masses = [m for m, _, _ in links]
    coms = [c for _, c, _ in links]
    izz = [i for _, _, i in links]
    ms = sensor.default_mass()
    L3 = float(link_lengths[2])
    c3 = (masses[2] * coms[2] + ms * L3) / (masses[2] + ms)
    izz[2] = (
        izz[2] + masses[2] * (coms[2] - c3) ** 2 + sensor.default_rotational_inertia().get_moments()[2] + ms * (L3 - c3) ** 2
    )
    masses[2] += ms
    coms[2] = c3
    return ArmInertia(np.array(masses), np.array(coms), np.array(izz), np.array(link_lengths, dtype=float).copy())


def _parse(parser: Parser, url: str) -> list:
    """Adds the models of ``url`` from its text (see :func:`model_text`), naming the file on a parse error."""
    return _parse_text(parser, url, model_text(parser.package_map(), url))


def _parse_text(parser: Parser, url: str, text: str) -> list:
    """Adds the models of ``text`` (read from ``url``), naming the file on a parse error."""
    try:
        return parser.AddModelsFromString(text, "sdf")
    except RuntimeError as e:
        raise ModelFileError(f"cannot parse model {url} ({resolve_model_url(parser.package_map(), url)}): {e}") from None


def _actuator_of(plant: MultibodyPlant, joint):
    for index in plant.GetJointActuatorIndices():
        if plant.get_joint_actuator(index).joint().index() == joint.index():
            return index
    raise RuntimeError(f"joint {joint.name()} of {plant.GetModelInstanceName(joint.model_instance())} has no actuator")


def actuation_order(cp: CooperativePlant) -> np.ndarray:
    """(3m,) for each stacked joint, the index of its motor in the plant's actuation input vector."""
    return np.array([a.input_start() for a in cp.motor_actuators])


def arm_inertias(cp: CooperativePlant) -> list:
    """The nominal inertial parameters of each arm (before the per-run spread): what a controller or an
    FDI may assume. The wrist sensor body is lumped into link 3."""
    return [ArmInertia(a.masses.copy(), a.com.copy(), a.izz.copy(), a.link_lengths.copy()) for a in cp.nominal_arms]
