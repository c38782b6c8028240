"""Joint encoders sampled by the servo board (paper §6)."""

import numpy as np
from pydrake.systems.framework import LeafSystem


def quantize(q: np.ndarray, resolution: float) -> np.ndarray:
    """Encoder reading of angles ``q``: the nearest multiple of ``resolution`` (error within +-res/2)."""
    return np.round(np.asarray(q) / resolution) * resolution


class JointEncoders(LeafSystem):
    """Samples the joint angles every ``period``: q_meas = quantize(q + sigma * noise).

    .. pydrake_system::

        name: JointEncoders
        input_ports:
        - plant_state
        - noise
        output_ports:
        - position_measured

    ``plant_state`` is the plant's [q; v]; only the joint angles at ``position_indices`` are read.
    ``noise`` is a standard normal vector (a RandomSource seeded from the scenario). The output is the
    sample held since the last tick (zero-order hold), as the servo board delivers it. The first sample
    is taken at initialization, so the reading is valid from t = 0.
    """

    def __init__(self, position_indices, num_plant_states: int, resolution: float, noise_std: float, period: float):
        super().__init__()
        self._idx = np.asarray(position_indices, dtype=int)
        self._res = float(resolution)
        self._std = float(noise_std)
        n = len(self._idx)
        self._state_in = self.DeclareVectorInputPort("plant_state", num_plant_states)
        self._noise_in = self.DeclareVectorInputPort("noise", n)
        xd = self.DeclareDiscreteState(n)
        self.DeclareStateOutputPort("position_measured", xd)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._sample)
        self.DeclareInitializationDiscreteUpdateEvent(self._sample)

    def _sample(self, context, discrete_state):
        q = self._state_in.Eval(context)[self._idx]
        if self._std > 0.0:
            q = q + self._std * self._noise_in.Eval(context)
        discrete_state.get_mutable_vector().SetFromVector(quantize(q, self._res))


__all__ = ["JointEncoders", "quantize"]
