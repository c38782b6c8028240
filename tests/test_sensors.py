"""Encoders, the adaptive-windowing velocity filter and the wrist F/T sensors."""

import numpy as np
import pytest
from pydrake.multibody.math import SpatialForce
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from coopft_drake.sensors.encoders import JointEncoders, quantize
from coopft_drake.sensors.noise import STREAM_ENCODERS, STREAM_WRENCH, gaussian
from coopft_drake.sensors.velocity_filter import AdaptiveVelocityFilter, adaptive_window_velocity, default_band
from coopft_drake.sensors.wrist_ft import WristForceTorqueSensors

RES = 2 * np.pi / 65536
T = 0.05


def _vectorized_velocity(samples: np.ndarray, period: float, band: float) -> np.ndarray:
    """A vectorized reference of the filter (over windows and signals), test-only: the same operations,
    so the per-tick form must match it exactly (a window admitted or not is a decision)."""
    y = np.asarray(samples, dtype=float)
    depth = y.shape[0] - 1
    if depth < 1:
        return np.zeros(y.shape[1:])
    newest = y[-1]
    back = newest[None, :] - y[-2::-1]  # (depth, n): y_k - y_{k-j}, j = 1..depth
    if depth >= 2:
        # Window w (2..depth) is admissible when every intermediate j < w lies within the band of the end-fit
        # line: |(y_k - y_{k-j}) - j (y_k - y_{k-w}) / w| <= band. ok[w-2] is (n,) for window w.
        w = np.arange(2, depth + 1)[:, None, None]  # (W, 1, 1)
        j = np.arange(1, depth)[None, :, None]  # (1, J, 1)
        dev = np.abs(back[None, : depth - 1, :] - j * back[w[:, 0, 0] - 1][:, None, :] / w)
        ok = np.all((dev <= band) | (j >= w), axis=1)  # (W, n)
        alive = np.cumprod(ok, axis=0).astype(bool)
        n_best = 1 + alive.sum(axis=0)
    else:
        n_best = np.ones(y.shape[1], dtype=int)
    cols = np.arange(y.shape[1])
    return back[n_best - 1, cols] / (n_best * period)


def test_quantize_error_is_within_half_a_count():
    q = np.random.default_rng(0).uniform(-3, 3, size=10000)
    e = quantize(q, RES) - q
    assert np.abs(e).max() <= RES / 2 + 1e-15
    np.testing.assert_allclose(np.round(quantize(q, RES) / RES), quantize(q, RES) / RES, atol=1e-9)


def test_encoder_reading_is_the_quantized_angle_with_per_tick_noise():
    enc = JointEncoders([0, 1], num_plant_states=4, resolution=RES, noise_std=0.0, period=T)
    ctx = enc.CreateDefaultContext()
    enc.GetInputPort("plant_state").FixValue(ctx, [0.123456, -1.0, 5.0, 6.0])
    np.testing.assert_allclose(enc.GetOutputPort("position_measured").Eval(ctx), quantize(np.array([0.123456, -1.0]), RES))

    noisy = JointEncoders([0], num_plant_states=2, resolution=RES, noise_std=1e-3, period=T, seed=4)
    ctx = noisy.CreateDefaultContext()
    noisy.GetInputPort("plant_state").FixValue(ctx, [0.5, 0.0])
    port = noisy.GetOutputPort("position_measured")

    def read(t):
        ctx.SetTime(t)
        return port.Eval(ctx)[0]

    want = quantize(0.5 + 1e-3 * gaussian(4, STREAM_ENCODERS, 3, 1)[0], RES)
    assert read(3 * T) == want and read(3.5 * T) == want  # one noise sample per tick
    assert read(4 * T) != want
    # The seed is a context parameter: changing it changes the noise, the same seed repeats it.
    ctx.get_mutable_numeric_parameter(noisy.seed_parameter_index()).SetFromVector([5.0])
    assert read(3 * T) != want
    ctx.get_mutable_numeric_parameter(noisy.seed_parameter_index()).SetFromVector([4.0])
    assert read(3 * T) == want


def test_counter_based_noise_statistics():
    x = np.concatenate([gaussian(0, STREAM_ENCODERS, k, 6) for k in range(5000)])
    assert abs(x.mean()) < 0.03 and abs(x.std() - 1.0) < 0.03
    assert abs(np.corrcoef(x[:-1], x[1:])[0, 1]) < 0.03
    y = np.concatenate([gaussian(0, STREAM_WRENCH, k, 6) for k in range(5000)])
    assert abs(np.corrcoef(x, y)[0, 1]) < 0.03  # streams are independent


def _reference_velocity(samples, period, band):
    """The end-fit rule written as plainly as possible (windows grow from 1, stop at the first bad one)."""
    y = np.asarray(samples, dtype=float)
    out = []
    for c in range(y.shape[1]):
        col, best = y[:, c], 1
        for n in range(2, len(col)):
            slope = (col[-1] - col[-1 - n]) / n
            if all(abs(col[-1 - j] - (col[-1] - j * slope)) <= band for j in range(1, n)):
                best = n
            else:
                break
        out.append((col[-1] - col[-1 - best]) / (best * period))
    return np.array(out)


def test_vectorized_filter_equals_the_plain_rule():
    rng = np.random.default_rng(7)
    for _ in range(300):
        depth = int(rng.integers(1, 10))
        y = np.cumsum(rng.normal(scale=rng.choice([1e-5, 1e-4, 1e-3]), size=(depth + 1, 4)), axis=0)
        band = float(rng.choice([5e-5, 2e-4, 1e-3]))
        np.testing.assert_allclose(adaptive_window_velocity(y, T, band), _reference_velocity(y, T, band), rtol=0, atol=1e-12)


def _encoded(signal, t, sigma=0.0, seed=0):
    y = signal(t)
    if sigma:
        y = y + sigma * np.random.default_rng(seed).normal(size=y.shape)
    return quantize(y, RES)


def test_filter_on_constant_velocity_reaches_full_window_and_error_bound():
    """Ramp 0.3 rad/s, quantization error e <= RES/2, band d = RES (so 2 e <= d): the window stays at N
    and the error is within 2 e / (N T), the bound stated in the module docstring."""
    N = 8
    t = np.arange(40) * T
    y = _encoded(lambda tt: 0.3 * tt + 0.1, t)
    band = RES  # 2 e <= d with e = RES / 2
    for k in range(N, len(t)):
        v = adaptive_window_velocity(y[k - N : k + 1, None], T, band)[0]
        assert abs(v - 0.3) <= 2 * (RES / 2) / (N * T) + 1e-12


def test_filter_tracks_a_sine_and_beats_backward_difference_at_rest():
    """Known signal 0.2 sin(pi t) with 1e-4 rad noise. Stated bounds: while moving, the RMS error is
    within 10 % of a one-sample backward difference's (which carries the unavoidable half-sample lag,
    measured 0.0354 vs 0.0353 rad/s); at rest the window grows and the RMS noise falls below 35 % of the
    backward difference's."""
    N, sigma = 8, 1e-4
    band = default_band(RES, sigma)
    t = np.arange(200) * T
    y = _encoded(lambda tt: 0.2 * np.sin(np.pi * tt), t, sigma, seed=1)
    v_true = 0.2 * np.pi * np.cos(np.pi * t)
    est = np.array([adaptive_window_velocity(y[k - N : k + 1, None], T, band)[0] for k in range(N, len(t))])
    backward_moving = np.diff(y)[N - 1 :] / T
    rms = np.sqrt(np.mean((est - v_true[N:]) ** 2))
    assert rms < 1.1 * np.sqrt(np.mean((backward_moving - v_true[N:]) ** 2))
    rest = _encoded(lambda tt: 0.7 + 0 * tt, t, sigma, seed=2)
    adaptive = np.array([adaptive_window_velocity(rest[k - N : k + 1, None], T, band)[0] for k in range(N, len(t))])
    backward = np.diff(rest)[N - 1 :] / T
    assert np.sqrt(np.mean(adaptive**2)) < 0.35 * np.sqrt(np.mean(backward**2))


def test_filter_window_shrinks_on_a_step_in_velocity():
    """After a velocity jump the window must shrink: the estimate reaches the new speed in 2 samples."""
    t = np.arange(30) * T
    y = quantize(np.where(t < 0.5, 0.0, 1.0 * (t - 0.5)), RES)
    k = int(round(0.5 / T)) + 2
    v = adaptive_window_velocity(y[k - 8 : k + 1, None], T, default_band(RES, 0.0))[0]
    assert v == pytest.approx(1.0, abs=2 * RES / T)


def test_filter_system_in_a_diagram_matches_the_function():
    b = DiagramBuilder()
    ramp_rate = 0.4
    tt = np.array([0.0, 10.0])
    traj = PiecewisePolynomial.FirstOrderHold(tt, np.array([[0.0, ramp_rate * 10.0]]))
    source = b.AddSystem(TrajectorySource(traj))
    enc = b.AddSystem(JointEncoders([0], 1, RES, 0.0, T))
    filt = b.AddSystem(AdaptiveVelocityFilter(1, T, default_band(RES, 0.0), 8))
    sink = b.AddSystem(VectorLogSink(1, T))
    b.Connect(source.get_output_port(), enc.GetInputPort("plant_state"))
    b.Connect(enc.GetOutputPort("position_measured"), filt.GetInputPort("position_measured"))
    b.Connect(filt.GetOutputPort("velocity_estimated"), sink.get_input_port())
    d = b.Build()
    sim = Simulator(d)
    sim.AdvanceTo(2.0)
    v = sink.FindLog(sim.get_context()).data()[0]
    assert v[0] == 0.0  # the history starts filled with the first reading
    # Default band (half a count): the estimate stays within one count per period of the true rate.
    np.testing.assert_allclose(v[12:], ramp_rate, atol=RES / T)


def test_wrist_sensor_reads_the_ft_joints_in_plane_components():
    sensors = WristForceTorqueSensors([2, 0], noise_std=[0.0, 0.0, 0.0], period=T)
    ctx = sensors.CreateDefaultContext()
    forces = [SpatialForce([1, 2, 3], [4, 5, 6]), SpatialForce(), SpatialForce([0.1, 0.2, 0.3], [7, 8, 9])]
    sensors.GetInputPort("reaction_forces").FixValue(ctx, forces)
    np.testing.assert_allclose(sensors.GetOutputPort("wrench_measured").Eval(ctx), [7, 8, 0.3, 4, 5, 3])


def test_scalar_filter_is_bit_identical_to_the_vectorized_form():
    rng = np.random.default_rng(21)
    T, band = 0.05, default_band(RES, 1e-4)
    for depth in (0, 1, 2, 8):
        for _ in range(300):
            y = np.cumsum(rng.normal(0, rng.choice([1e-4, 1e-3, 1e-2]), (depth + 1, 6)), axis=0)
            assert adaptive_window_velocity(y, T, band).tobytes() == _vectorized_velocity(y, T, band).tobytes()
    y = np.zeros((9, 2))
    y[4, 1] = np.nan
    np.testing.assert_array_equal(adaptive_window_velocity(y, T, band), _vectorized_velocity(y, T, band))


def test_block_noise_is_bit_identical_to_the_one_value_definition():
    from coopft_drake.sensors.noise import BLOCK_TICKS, gaussian_list, gaussian_reference

    for seed, stream, n in ((0, STREAM_ENCODERS, 6), (123456789, STREAM_WRENCH, 9), (2**40 + 7, 17, 1)):
        for tick in [*range(3 * BLOCK_TICKS), 10**6 + 5, 2**33]:
            assert gaussian_list(seed, stream, tick, n) == gaussian_reference(seed, stream, tick, n)


def test_encoder_quantization_on_floats_matches_numpy_round_bit_for_bit():
    from coopft_drake.sensors.velocity_filter import end_fit_slopes

    values = np.array([-1e-9, 1e-9, -0.0, 0.0, RES / 2, -RES / 2, 1.5 * RES, -2.5 * RES, 0.123456, np.nan, np.inf, -np.inf])
    enc = JointEncoders(range(len(values)), num_plant_states=len(values), resolution=RES, noise_std=0.0, period=T)
    ctx = enc.CreateDefaultContext()
    enc.GetInputPort("plant_state").FixValue(ctx, values)
    assert enc.GetOutputPort("position_measured").Eval(ctx).tobytes() == quantize(values, RES).tobytes()
    assert end_fit_slopes([[0.1, 0.2]], 0.05, 1e-3) == [0.0, 0.0]  # one sample: no slope yet
