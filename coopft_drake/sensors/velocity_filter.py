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
    if y.shape[0] < 2:
        return np.zeros(y.shape[1:])
    return np.array(end_fit_slopes(y.tolist(), period, band))


def end_fit_slopes(rows: list, period: float, band: float) -> list:
    """:func:`adaptive_window_velocity` on a list of N + 1 sample rows (oldest first): the per-tick form,
    on Python floats (windows of a few samples of 3m joints), tested against a vectorized reference in
    tests/test_sensors.py."""
    depth = len(rows) - 1
    newest = rows[-1]
    if depth < 1:
        return [0.0] * len(newest)
    out = []
    for c, yk in enumerate(newest):
        back = [yk - rows[-1 - j][c] for j in range(1, depth + 1)]  # y_k - y_{k-j}, j = 1..depth
        best = 1
        for w in range(2, depth + 1):
            bw = back[w - 1]
            # window w is admissible when every intermediate sample lies within the band of the end-fit line
            # (NaN is outside it); windows grow from 1 and stop at the first inadmissible one. A plain loop,
            # not all() over a generator: this runs for every joint at every tick.
            admissible = True
            for j in range(1, w):
                if not abs(back[j - 1] - j * bw / w) <= band:
                    admissible = False
                    break
            if not admissible:
                break
            best = w
        out.append(back[best - 1] / (best * period))
    return out


class AdaptiveVelocityFilter(LeafSystem):
    """Velocity estimates of n joints from their sampled encoder readings.

    .. pydrake_system::

        name: AdaptiveVelocityFilter
        input_ports:
        - position_measured
        output_ports:
        - velocity_estimated

    The discrete state holds the previous N samples (oldest first); each tick pushes in the current
    input. The output combines that history with the current input, so at tick k it already includes
    sample k (read it at the ticks, as the periodic systems downstream do). At initialization the history
    is filled with the first reading (zero velocity at t = 0).
    """

    def __init__(self, num_joints: int, period: float, band: float, max_window: int):
        super().__init__()
        self._n = int(num_joints)
        self._N = int(max_window)
        self._T = float(period)
        self._band = float(band)
        self._q_in = self.DeclareVectorInputPort("position_measured", self._n)
        self._hist = self.DeclareDiscreteState(self._n * self._N)
        self.DeclareVectorOutputPort(
            "velocity_estimated",
            self._n,
            self._calc_velocity,
            prerequisites_of_calc={self.input_port_ticket(self._q_in.get_index()), self.xd_ticket()},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._push)
        self.DeclareInitializationDiscreteUpdateEvent(self._fill)

    def _calc_velocity(self, context, output):
        flat = context.get_discrete_state(self._hist).value().tolist()
        n = self._n
        rows = [flat[k : k + n] for k in range(0, n * self._N, n)]
        rows.append(self._q_in.Eval(context).tolist())
        output.SetFromVector(end_fit_slopes(rows, self._T, self._band))

    def _push(self, context, discrete_state):
        flat = context.get_discrete_state(self._hist).value().tolist()
        discrete_state.get_mutable_vector().SetFromVector(flat[self._n :] + self._q_in.Eval(context).tolist())

    def _fill(self, context, discrete_state):
        discrete_state.get_mutable_vector().SetFromVector(np.tile(self._q_in.Eval(context), self._N))
