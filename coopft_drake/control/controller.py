"""The hybrid controller as a Drake system: the fault-free law (control/hybrid.py) or, once the
supervisor reconfigures, the §5.2 / §5.3 laws (control/reconfigured.py), sampled every control period.

The laws are called through their modules (``hybrid.hybrid_control``), so a benchmark can time them by
replacing the module attribute."""

import math

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import LeafSystem

from coopft_drake.control import hybrid, reconfigured
from coopft_drake.control.modes import BRAKED_PHASES, JointStatus, Phase, mode_fields, mode_size
from coopft_drake.kinematics.planar import CooperativeGeometry


class HybridController(LeafSystem):
    """The fault-free hybrid motion/squeeze controller (paper §2).

    .. pydrake_system::

        name: HybridController
        input_ports:
        - joint_position
        - joint_velocity
        - wrist_wrench
        - load_desired
        - controller_mode (optional)
        output_ports:
        - joint_torque_commanded
        - squeeze_error

    The joint inputs are the readings after the kinematic FDI's §5.1 substitution (measured values, or
    estimates for joints declared faulty); the wrench input is the wrist sensors' reading.
    Every ``period`` the law reads the current inputs (the servo board's sample) and stores the torque it
    commands, the squeeze integral z (3m) and the squeeze error in discrete state; the torque output holds
    that value for the period (zero before the first tick).

    ``controller_mode`` (the supervisor's; fault-free law when unconnected) = the ControllerMode record
    (coopft_drake.control.modes: Phase, JointStatus of each joint, test torque of each joint): with passive
    joints the §5.2 law (:func:`~coopft_drake.control.reconfigured.passive_joint_control`), with locked
    joints only the §5.3 law (:func:`~coopft_drake.control.reconfigured.locked_joint_control`), else
    :func:`~coopft_drake.control.hybrid.hybrid_control`; while the brakes hold (braking or safe stop)
    zero torque, during an active isolation test the test torques, the squeeze integral frozen in both.
    The load-pose error integral (beyond the paper: gains.motion_ki, :func:`~coopft_drake.control.hybrid.motion_integral`;
    discrete state, zero at the start) is added to every law's desired load wrench, a load-space wrench
    that carries over a reconfiguration, and is frozen while the brakes hold, as the squeeze integral is.
    A torque that is not finite (Q undefined) is replaced by zero.

    The gains and the load model the laws are designed on are the abstract parameter ``design``
    (defaults from the constructor; :meth:`set_design` writes a run's: they depend on the run's start
    pose, load mass and model error).
    """

    def __init__(self, geometry: CooperativeGeometry, gains: hybrid.HybridGains, load: hybrid.LoadModel, period: float):
        super().__init__()
        self._g, self._T = geometry, float(period)
        self._design = self.DeclareAbstractParameter(Value(self._make_design(gains, load)))
        n = 3 * geometry.num_arms
        self._n = n
        self._q = self.DeclareVectorInputPort("joint_position", n)
        self._v = self.DeclareVectorInputPort("joint_velocity", n)
        self._h = self.DeclareVectorInputPort("wrist_wrench", n)
        self._d = self.DeclareVectorInputPort("load_desired", 9)
        self._mode = self.DeclareVectorInputPort("controller_mode", mode_size(n))
        self._tau = self.DeclareDiscreteState(n)
        self._z = self.DeclareDiscreteState(n)
        self._e = self.DeclareDiscreteState(n)
        self._w = self.DeclareDiscreteState(3)
        self.DeclareStateOutputPort("joint_torque_commanded", self._tau)
        self.DeclareStateOutputPort("squeeze_error", self._e)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._tick)

    def _make_design(self, gains: hybrid.HybridGains, load: hybrid.LoadModel) -> tuple:
        return (gains, load, hybrid.SqueezeReference.make(self._g, gains.squeeze_force))

    def set_design(self, context, gains: hybrid.HybridGains, load: hybrid.LoadModel) -> None:
        """Writes the gains and load model of a run into ``context``."""
        context.get_mutable_abstract_parameter(int(self._design)).set_value(self._make_design(gains, load))

    def design(self, context) -> tuple:
        """(gains, load model, squeeze reference) in force in ``context``."""
        return context.get_abstract_parameter(int(self._design)).get_value()

    def _tick(self, context, discrete_state):
        n = self._n
        if self._mode.HasValue(context):
            phase, status, test = mode_fields(self._mode.Eval(context))
        else:
            phase, status, test = Phase.NORMAL, [float(JointStatus.HEALTHY)] * n, None
        if phase in BRAKED_PHASES:
            # brakes hold (some) joints: no torque but the active test's, integrator frozen
            test = np.array(test) if phase == Phase.TESTING else np.zeros(n)
            discrete_state.get_mutable_vector(self._tau).SetFromVector(np.nan_to_num(test))
            discrete_state.get_mutable_vector(self._e).SetFromVector(np.zeros(n))
            return
        z = context.get_discrete_state(self._z).value()
        w = context.get_discrete_state(self._w).value().tolist()
        gains, load, squeeze = context.get_abstract_parameter(int(self._design)).get_value()
        desired = self._d.Eval(context)
        args = (
            self._q.Eval(context),
            self._v.Eval(context),
            self._h.Eval(context),
            desired,
            z,
            gains,
            load,
            self._g,
            self._T,
            squeeze,
        )
        passive = [i for i, st in enumerate(status) if st == JointStatus.PASSIVE]
        locked = [i for i, st in enumerate(status) if st == JointStatus.LOCKED]
        try:
            if passive:
                tau, e, x_o, z_next = reconfigured.passive_joint_control(*args, passive, locked, motion_integral=w)
            elif locked:
                tau, e, x_o, z_next = reconfigured.locked_joint_control(*args, locked, motion_integral=w)
            else:
                tau, e, x_o, z_next = hybrid.hybrid_control(*args, motion_integral=w)
        except np.linalg.LinAlgError:  # Q(q) undefined (the supervisor stops the run there)
            tau, e, x_o, z_next = np.zeros(n), np.zeros(n), None, z
        if x_o is None or not all(math.isfinite(v) for v in tau.tolist() + e.tolist()):
            tau, e, z_next, w_next = np.zeros(n), np.zeros(n), z, w
        else:
            w_next = hybrid.motion_integral(w, x_o.tolist(), desired[:3].tolist(), gains, self._T)
        discrete_state.get_mutable_vector(self._tau).SetFromVector(tau)
        discrete_state.get_mutable_vector(self._z).SetFromVector(z_next)
        discrete_state.get_mutable_vector(self._e).SetFromVector(e)
        discrete_state.get_mutable_vector(self._w).SetFromVector(np.asarray(w_next, dtype=float))
