"""Joint velocities from encoder samples by adaptive windowing (paper §6: Wijngaard 1996).

The servo board has no tachometers: velocities come from the quantized, noisy encoder samples. A fixed
backward difference over one sample amplifies quantization (one count over 0.05 s is 1.9e-3 rad/s);
a long fixed window lags when the joint accelerates. The adaptive-windowing filter (end-fit first-order
adaptive windowing, the scheme of Wijngaard 1996 and Janabi-Sharifi, Hayward & Chen 2000) picks, at every
sample, the longest window n <= N for which the straight line through the newest sample y_k and
y_{k-n} passes within the uncertainty band ``band`` of every sample in between, and returns that line's
slope (y_k - y_{k-n}) / (n T). At rest or at constant speed the window grows to N (noise / N); when the
joint accelerates the window shrinks towards a one-sample backward difference (no lag beyond it).

Error bound (tested in tests/test_sensors.py): for a signal that is a straight line plus sample errors
within +-e with 2 e <= d, every window is admissible, the window reaches N and the estimate is within
2 e / (N T) of the true slope; for any signal it is the exact mean slope of the measured samples over
the chosen window.
"""

import numpy as np
from pydrake.systems.framework import LeafSystem


def default_band(resolution: float, noise_std: float) -> float:
    """Uncertainty band of one sample: half a count of quantization plus 3 sigma of additive noise."""
    return 0.5 * resolution + 3.0 * noise_std


def adaptive_window_velocity(samples: np.ndarray, period: float, band: float) -> np.ndarray:
    """End-fit adaptive-windowing velocity estimate.

    Args:
        samples: (N + 1, n) the last N + 1 samples of n signals, oldest first, newest last.
        period: sample period T [s].
        band: uncertainty band d of a sample.

    Returns:
        (n,) slope of the longest admissible end-fit line for each signal. A window n is admissible when
        |y_{k-j} - (y_k - j (y_k - y_{k-n}) / n)| <= d for all 0 < j < n; windows grow from 1 and stop at
        the first inadmissible one (see the module docstring for the error bound).
    """
    y = np.asarray(samples, dtype=float)
    newest = y[-1]
    depth = y.shape[0] - 1
    best = (newest - y[-2]) / period if depth >= 1 else np.zeros_like(newest)
    alive = np.ones(newest.shape, dtype=bool)
    for n in range(2, depth + 1):
        slope = (newest - y[-1 - n]) / n  # per sample
        j = np.arange(1, n)[:, None]
        line = newest[None, :] - j * slope[None, :]
        ok = np.all(np.abs(y[-1 - j[:, 0]] - line) <= band, axis=0)
        alive &= ok
        if not alive.any():
            break
        best = np.where(alive, slope / period, best)
    return best


class AdaptiveVelocityFilter(LeafSystem):
    """Velocity estimates of n joints from their sampled encoder readings.

    .. pydrake_system::

        name: AdaptiveVelocityFilter
        input_ports:
        - position_measured
        output_ports:
        - velocity_estimated

    The discrete state holds the previous N samples (oldest first) and a "primed" flag; each tick pushes
    in the held input. The output combines that history with the current (held) input, so at tick k it
    already includes sample k and stays constant until the next tick. Until the first tick has filled
    the history with the first sample, the output is zero (at initialization the encoders' first sample
    is not yet visible to this system: initialization updates are simultaneous).
    """

    def __init__(self, num_joints: int, period: float, band: float, max_window: int):
        super().__init__()
        self._n = int(num_joints)
        self._N = int(max_window)
        self._T = float(period)
        self._band = float(band)
        self._q_in = self.DeclareVectorInputPort("position_measured", self._n)
        self._hist = self.DeclareDiscreteState(self._n * self._N + 1)
        self.DeclareVectorOutputPort(
            "velocity_estimated",
            self._n,
            self._calc_velocity,
            prerequisites_of_calc={self.input_port_ticket(self._q_in.get_index()), self.xd_ticket()},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._push)
        self.DeclareInitializationDiscreteUpdateEvent(self._fill)

    def _history(self, context):
        x = context.get_discrete_state(self._hist).value()
        return x[:-1].reshape(self._N, self._n), bool(x[-1])

    def _calc_velocity(self, context, output):
        history, primed = self._history(context)
        if not primed:
            output.SetFromVector(np.zeros(self._n))
            return
        samples = np.vstack([history, self._q_in.Eval(context)[None, :]])
        output.SetFromVector(adaptive_window_velocity(samples, self._T, self._band))

    def _push(self, context, discrete_state):
        history, primed = self._history(context)
        q = self._q_in.Eval(context)
        new = np.vstack([history[1:], q[None, :]]) if primed else np.tile(q, (self._N, 1))
        discrete_state.get_mutable_vector().SetFromVector(np.append(new.ravel(), 1.0))

    def _fill(self, context, discrete_state):
        discrete_state.get_mutable_vector().SetFromVector(np.zeros(self._n * self._N + 1))
