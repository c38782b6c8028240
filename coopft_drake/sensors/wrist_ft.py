"""Wrist force/torque sensors from the plant's weld-joint reaction forces."""

import numpy as np
from pydrake.systems.framework import LeafSystem


def planar_wrench_from_reaction(F_spatial) -> np.ndarray:
    """In-plane components [fx, fy, mz] of a Drake SpatialForce (the out-of-plane ones carry the
    indeterminate split of the load's weight between the arms and are not meaningful)."""
    f = F_spatial.translational()
    tau = F_spatial.rotational()
    return np.array([f[0], f[1], tau[2]])


class WristForceTorqueSensors(LeafSystem):
    """Samples each arm's wrist wrench every ``period``.

    .. pydrake_system::

        name: WristForceTorqueSensors
        input_ports:
        - reaction_forces
        - noise
        output_ports:
        - wrench_measured

    ``reaction_forces`` is the plant's reaction-force output (one SpatialForce per joint). For each arm
    the sensor reads the ``ft_weld`` joint between link 3 and the sensor body: the spatial force the arm
    exerts on the sensor body at the sensor frame, in sensor axes. That is the wrench the arm applies to
    the load at the grasp point (the sensor's own 0.05 kg is on the load side). Output: (3m,) stacked
    [fx, fy, mz] per arm in each sensor's frame, plus ``noise`` (standard normal) scaled per component,
    held between ticks. The plant's sampled reaction forces are zero before its first step, so the first
    sample (t = 0) reads zero.
    """

    def __init__(self, ft_joint_indices, noise_std, period: float):
        super().__init__()
        self._joints = [int(i) for i in ft_joint_indices]
        m = len(self._joints)
        self._std = np.tile(np.asarray(noise_std, dtype=float), m)
        self._rf_in = self.DeclareAbstractInputPort("reaction_forces", _reaction_forces_model())
        self._noise_in = self.DeclareVectorInputPort("noise", 3 * m)
        xd = self.DeclareDiscreteState(3 * m)
        self.DeclareStateOutputPort("wrench_measured", xd)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._sample)

    def _sample(self, context, discrete_state):
        forces = self._rf_in.Eval(context)
        h = np.concatenate([planar_wrench_from_reaction(forces[j]) for j in self._joints])
        if np.any(self._std > 0):
            h = h + self._std * self._noise_in.Eval(context)
        discrete_state.get_mutable_vector().SetFromVector(h)


def _reaction_forces_model():
    from pydrake.common.value import Value
    from pydrake.multibody.math import SpatialForce

    return Value[list[SpatialForce]]([])
