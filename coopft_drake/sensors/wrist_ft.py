"""Wrist force/torque sensors from the plant's weld-joint reaction forces."""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from coopft_drake.sensors.noise import STREAM_WRENCH, gaussian_list, tick_index

_PLANAR = np.array([3, 4, 2])  # fx, fy, mz in a SpatialForce's [torque; force] coefficients


def planar_wrench_from_reaction(F_spatial) -> np.ndarray:
    """In-plane components [fx, fy, mz] of a Drake SpatialForce (the out-of-plane ones carry the
    indeterminate split of the load's weight between the arms and are not meaningful)."""
    return F_spatial.get_coeffs()[_PLANAR]


class WristForceTorqueSensors(LeafSystem):
    """Each arm's wrist wrench.

    .. pydrake_system::

        name: WristForceTorqueSensors
        input_ports:
        - reaction_forces
        output_ports:
        - wrench_measured

    ``reaction_forces`` is the plant's reaction-force output (one SpatialForce per joint). For each arm
    the sensor reads the ``ft_weld`` joint between link 3 and the sensor body: the spatial force the arm
    exerts on the sensor body at the sensor frame, in sensor axes. That is the wrench the arm applies to
    the load at the grasp point (the sensor's own 0.05 kg is on the load side). Output: (3m,) stacked
    [fx, fy, mz] per arm in each sensor's frame, plus Gaussian noise scaled per component (a new sample
    every ``period``, counter-based, seeded by the context's numeric parameter ``seed``). The plant's
    reaction forces are those of its last step (its output ports are sampled), so they read zero before
    the first step. With the realistic plant profile each component also carries a constant bias and a
    slow linear drift (strain gauges after taring): the numeric parameter ``offsets`` [bias; drift]
    (2 x 3m), present when the sensors are built with offsets, set per run by :meth:`set_offsets`.
    """

    def __init__(self, ft_joint_indices, noise_std, period: float, seed: int = 0, bias=None, drift=None):
        """``bias`` (m, 3) constant offsets and ``drift`` (m, 3) drift rates [per s] of each arm's
        [fx, fy, mz] (the plant profile's per-run draws, the ``offsets`` parameter's defaults); None for
        both = a sensor without offsets (no parameter)."""
        super().__init__()
        self._joints = [int(i) for i in ft_joint_indices]
        m = len(self._joints)
        self._offsets = None
        if bias is not None or drift is not None:
            b = np.zeros(3 * m) if bias is None else np.asarray(bias, dtype=float).reshape(-1)
            d = np.zeros(3 * m) if drift is None else np.asarray(drift, dtype=float).reshape(-1)
            self._offsets = self.DeclareNumericParameter(BasicVector(np.concatenate([b, d])))
        std = np.tile(np.asarray(noise_std, dtype=float), m)
        self._std_list, self._any_noise = std.tolist(), bool(np.any(std > 0))
        self._T = float(period)
        self._rf_in = self.DeclareAbstractInputPort("reaction_forces", _reaction_forces_model())
        self._seed = self.DeclareNumericParameter(BasicVector([float(seed)]))
        self.DeclareVectorOutputPort(
            "wrench_measured",
            3 * m,
            self._read,
            prerequisites_of_calc={self.all_input_ports_ticket(), self.all_parameters_ticket(), self.time_ticket()},
        )

    def seed_parameter_index(self) -> int:
        return int(self._seed)

    def set_seed(self, context, seed: int) -> None:
        """Writes the run's noise seed into ``context``."""
        context.get_mutable_numeric_parameter(int(self._seed)).SetAtIndex(0, float(seed))

    @property
    def has_offsets(self) -> bool:
        return self._offsets is not None

    def set_offsets(self, context, bias, drift) -> None:
        """Writes the run's bias (m, 3) and drift rates (m, 3) into ``context`` (sensors built with offsets)."""
        value = np.concatenate([np.asarray(bias, dtype=float).reshape(-1), np.asarray(drift, dtype=float).reshape(-1)])
        context.get_mutable_numeric_parameter(int(self._offsets)).SetFromVector(value)

    def _read(self, context, output):
        forces = self._rf_in.Eval(context)
        h = []
        for j in self._joints:
            c = forces[j].get_coeffs()
            h += (float(c[3]), float(c[4]), float(c[2]))  # fx, fy, mz (_PLANAR)
        if self._any_noise:
            seed = int(context.get_numeric_parameter(self._seed).value()[0])
            noise = gaussian_list(seed, STREAM_WRENCH, tick_index(context.get_time(), self._T), len(h))
            h = [v + s * w for v, s, w in zip(h, self._std_list, noise, strict=True)]
        if self._offsets is not None:
            o, k, t = context.get_numeric_parameter(int(self._offsets)).value().tolist(), len(h), context.get_time()
            h = [v + b + d * t for v, b, d in zip(h, o[:k], o[k:], strict=True)]
        output.SetFromVector(h)


def _reaction_forces_model():
    from pydrake.common.value import Value
    from pydrake.multibody.math import SpatialForce

    return Value[list[SpatialForce]]([])
