"""The cooperative plant: m UARM II arms rigidly holding one load, as a discrete SAP MultibodyPlant.

The load closes a kinematic loop. Drake's tree cannot hold a loop, so (SPEC §3):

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
from pydrake.multibody.tree import RigidBody, WeldJoint
from pydrake.systems.framework import DiagramBuilder

from coopft_drake.kinematics.planar import (
    UARM2_LINK_LENGTHS,
    CooperativeGeometry,
    UnreachablePoseError,
    cooperative_inverse_kinematics,
)
from coopft_drake.plant.models import (
    ARM_URL,
    LOAD_URL,
    WRIST_SENSOR_URL,
    ModelFileError,
    add_package_paths,
    load_sdf_with_mass,
    model_text,
    resolve_model_url,
)
from coopft_drake.scenario import PlantConfig, ScenarioError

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
    grasps[:, 2] = np.mod(grasps[:, 2] + np.pi, 2 * np.pi) - np.pi
    if config.base_poses:
        bases = np.array(config.base_poses, dtype=float)
    else:
        bases = np.array(
            [
                [x0 + config.base_radius * np.cos(a + th0), y0 + config.base_radius * np.sin(a + th0), a + th0 + np.pi]
                for a in alphas
            ]
        )
        bases[:, 2] = np.mod(bases[:, 2] + np.pi, 2 * np.pi) - np.pi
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
        joint_lower, joint_upper, effort_limit: (3m,) limits from the SDF.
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

    @property
    def num_arms(self) -> int:
        return len(self.arm_instances)

    def stacked_positions(self, plant_q: np.ndarray) -> np.ndarray:
        """Arm-major stacked joint angles from the plant's generalized positions."""
        return np.asarray(plant_q)[self.position_indices]


def add_cooperative_plant(builder: DiagramBuilder, config: PlantConfig) -> CooperativePlant:
    """Adds the cooperative plant (and its SceneGraph) to ``builder``.

    Raises:
        ScenarioError: fewer than 2 arms, or a load pose an arm cannot reach.
        ModelFileError: a model file is missing or unreadable.
    """
    if config.arms < 2:
        raise ScenarioError("plant.arms", f"must be >= 2, got {config.arms}", "2, 3, 4, ...")
    geometry = default_geometry(config)
    x0 = np.asarray(config.load_initial_pose, dtype=float)
    try:
        q0 = cooperative_inverse_kinematics(x0, geometry, config.elbows or None)
    except UnreachablePoseError as e:
        raise ScenarioError("plant.load_initial_pose", str(e), "a pose every arm can reach") from None

    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=config.time_step, discrete_contact_approximation="sap"), builder
    )
    plant.set_name("plant")
    scene_graph.set_name("scene_graph")

    arms, sensors, ft_joints, joints = [], [], [], []
    for i in range(config.arms):
        parser = Parser(plant, model_name_prefix=f"arm{i + 1}")
        add_package_paths(parser.package_map())
        (arm,) = _parse(parser, ARM_URL)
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
    grasp_frames = [planar_transform(*g) for g in geometry.grasps]  # X_LG_i
    plant.AddJoint(WeldJoint("grasp_weld", sensors[0].body_frame(), load_body.body_frame(), grasp_frames[0].inverse()))
    for i in range(1, config.arms):
        plant.AddWeldConstraint(sensors[i], RigidTransform(), load_body, grasp_frames[i])
    plant.Finalize()

    position_indices = np.array([j.position_start() for arm_joints in joints for j in arm_joints])
    for j, q in zip((j for arm_joints in joints for j in arm_joints), q0, strict=True):
        j.set_default_angle(q)
    flat = [j for arm_joints in joints for j in arm_joints]
    effort = np.array([plant.get_joint_actuator(_actuator_of(plant, j)).effort_limit() for j in flat])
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
        effort_limit=effort,
    )


def _parse(parser: Parser, url: str) -> list:
    """Adds the models of ``url`` from its text (see :func:`model_text`), naming the file on a parse error."""
    text = model_text(parser.package_map(), url)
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
    """(3m,) for each stacked joint, its index in the plant's actuation input vector."""
    plant = cp.plant
    order = []
    actuators = [plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices()]
    for arm_joints in cp.joints:
        for j in arm_joints:
            order.append(next(a.input_start() for a in actuators if a.joint().index() == j.index()))
    return np.array(order)


def arm_inertias(cp: CooperativePlant) -> list:
    """The nominal inertial parameters of each arm, read from the plant's SDF-defined bodies.

    The wrist sensor body (welded at the tip of link 3) is lumped into link 3.
    """
    from coopft_drake.kinematics.arm_dynamics import ArmInertia

    plant = cp.plant
    out = []
    for i, arm in enumerate(cp.arm_instances):
        masses, coms, izz = [], [], []
        for k in (1, 2, 3):
            body = plant.GetBodyByName(f"link{k}", arm)
            m, c = body.default_mass(), np.asarray(body.default_com())
            masses.append(m)
            coms.append(c[0])
            izz.append(body.default_rotational_inertia().get_moments()[2] - m * (c[0] ** 2 + c[1] ** 2))
        s = cp.sensor_bodies[i]
        ms = s.default_mass()
        L3 = cp.geometry.link_lengths[2]
        c3 = (masses[2] * coms[2] + ms * L3) / (masses[2] + ms)
        izz[2] = (
            izz[2] + masses[2] * (coms[2] - c3) ** 2 + s.default_rotational_inertia().get_moments()[2] + ms * (L3 - c3) ** 2
        )
        masses[2] += ms
        coms[2] = c3
        out.append(ArmInertia(np.array(masses), np.array(coms), np.array(izz), cp.geometry.link_lengths.copy()))
    return out
