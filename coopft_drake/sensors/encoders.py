"""Joint encoders read by the servo board (paper §6)."""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from coopft_drake.sensors.noise import STREAM_ENCODERS, gaussian_list, tick_index


def quantize(q: np.ndarray, resolution: float) -> np.ndarray:
    """Encoder reading of angles ``q``: the nearest multiple of ``resolution`` (error within +-res/2)."""
    return np.round(np.asarray(q) / resolution) * resolution


class JointEncoders(LeafSystem):
    """Encoder readings q_meas = quantize(q + sigma * noise) of the joints at ``position_indices``.

    .. pydrake_system::

        name: JointEncoders
        input_ports:
        - plant_state
        output_ports:
        - position_measured

    ``plant_state`` is the plant's [q; v]. The noise is a new standard normal sample every ``period``
    (counter-based, see :mod:`coopft_drake.sensors.noise`), seeded by the numeric parameter ``seed`` of
    the context (default from the constructor). The reading is a direct function of the current plant
    state: the periodic systems downstream (velocity filter, FDI, controller) read it at their ticks,
    which is when the servo board samples.
    """

    def __init__(
        self, position_indices, num_plant_states: int, resolution: float, noise_std: float, period: float, seed: int = 0
    ):
        super().__init__()
        self._idx_list = [int(i) for i in position_indices]
        self._res = float(resolution)
        self._std = float(noise_std)
        self._T = float(period)
        n = len(self._idx_list)
        self._state_in = self.DeclareVectorInputPort("plant_state", num_plant_states)
        self._seed = self.DeclareNumericParameter(BasicVector([float(seed)]))
        self.DeclareVectorOutputPort(
            "position_measured",
            n,
            self._read,
            prerequisites_of_calc={self.all_input_ports_ticket(), self.all_parameters_ticket(), self.time_ticket()},
        )

    def seed_parameter_index(self) -> int:
        return int(self._seed)

    def set_seed(self, context, seed: int) -> None:
        """Writes the run's noise seed into ``context``."""
        context.get_mutable_numeric_parameter(int(self._seed)).SetAtIndex(0, float(seed))

    def _read(self, context, output):
        x = self._state_in.Eval(context).tolist()
        q = [x[i] for i in self._idx_list]
        if self._std > 0.0:
            seed = int(context.get_numeric_parameter(self._seed).value()[0])
            noise = gaussian_list(seed, STREAM_ENCODERS, tick_index(context.get_time(), self._T), len(q))
            q = [v + self._std * w for v, w in zip(q, noise, strict=True)]
        res = self._res
        # quantize() on floats: round(x, 0) is numpy's round bit for bit (half to even, the sign of zero
        # kept, NaN and inf passed through)
        output.SetFromVector([round(v / res, 0) * res for v in q])
