"""Encoders, the adaptive-windowing velocity filter and the wrist F/T sensors."""

import numpy as np
import pytest
from pydrake.multibody.math import SpatialForce
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from coopft_drake.sensors.encoders import JointEncoders, quantize
from coopft_drake.sensors.velocity_filter import AdaptiveVelocityFilter, adaptive_window_velocity, default_band
from coopft_drake.sensors.wrist_ft import WristForceTorqueSensors

RES = 2 * np.pi / 65536
T = 0.05


def test_quantize_error_is_within_half_a_count():
    q = np.random.default_rng(0).uniform(-3, 3, size=10000)
    e = quantize(q, RES) - q
    assert np.abs(e).max() <= RES / 2 + 1e-15
    np.testing.assert_allclose(np.round(quantize(q, RES) / RES), quantize(q, RES) / RES, atol=1e-9)


def _tick(system, ctx, until=0.0):
    """Runs the system's own events (initialization, then periodic ones) up to ``until``."""
    sim = Simulator(system, ctx)
    sim.Initialize()
    sim.AdvanceTo(until)
    return ctx


def test_encoder_system_samples_and_holds():
    enc = JointEncoders([0, 1], num_plant_states=4, resolution=RES, noise_std=0.0, period=T)
    ctx = enc.CreateDefaultContext()
    state = enc.GetInputPort("plant_state").FixValue(ctx, [0.123456, -1.0, 5.0, 6.0])
    enc.GetInputPort("noise").FixValue(ctx, [0.0, 0.0])
    assert np.all(enc.GetOutputPort("position_measured").Eval(ctx) == 0.0)  # nothing sampled yet
    sim = Simulator(enc, ctx)
    sim.Initialize()
    np.testing.assert_allclose(enc.GetOutputPort("position_measured").Eval(ctx), quantize(np.array([0.123456, -1.0]), RES))
    # Between ticks the reading is held even if the joint moves; the next tick samples the new angle.
    sim.AdvanceTo(0.1 * T)
    state.GetMutableData().set_value(np.array([0.2, -1.1, 0.0, 0.0]))
    sim.AdvanceTo(0.5 * T)
    np.testing.assert_allclose(enc.GetOutputPort("position_measured").Eval(ctx), quantize(np.array([0.123456, -1.0]), RES))
    sim.AdvanceTo(1.01 * T)
    np.testing.assert_allclose(enc.GetOutputPort("position_measured").Eval(ctx), quantize(np.array([0.2, -1.1]), RES))


def test_encoder_noise_is_scaled_before_quantization():
    enc = JointEncoders([0], num_plant_states=2, resolution=RES, noise_std=1e-3, period=T)
    ctx = enc.CreateDefaultContext()
    enc.GetInputPort("plant_state").FixValue(ctx, [0.5, 0.0])
    enc.GetInputPort("noise").FixValue(ctx, [2.0])
    _tick(enc, ctx)
    assert enc.GetOutputPort("position_measured").Eval(ctx)[0] == pytest.approx(quantize(0.502, RES))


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
    noise = b.AddSystem(ConstantVectorSource([0.0]))
    filt = b.AddSystem(AdaptiveVelocityFilter(1, T, default_band(RES, 0.0), 8))
    sink = b.AddSystem(VectorLogSink(1, T))
    b.Connect(source.get_output_port(), enc.GetInputPort("plant_state"))
    b.Connect(noise.get_output_port(), enc.GetInputPort("noise"))
    b.Connect(enc.GetOutputPort("position_measured"), filt.GetInputPort("position_measured"))
    b.Connect(filt.GetOutputPort("velocity_estimated"), sink.get_input_port())
    d = b.Build()
    sim = Simulator(d)
    sim.AdvanceTo(2.0)
    v = sink.FindLog(sim.get_context()).data()[0]
    assert v[0] == 0.0  # zero until the history is primed
    # Default band (half a count): the estimate stays within one count per period of the true rate.
    np.testing.assert_allclose(v[12:], ramp_rate, atol=RES / T)


def test_wrist_sensor_reads_the_ft_joints_in_plane_components():
    sensors = WristForceTorqueSensors([2, 0], noise_std=[0.0, 0.0, 0.0], period=T)
    ctx = sensors.CreateDefaultContext()
    forces = [SpatialForce([1, 2, 3], [4, 5, 6]), SpatialForce(), SpatialForce([0.1, 0.2, 0.3], [7, 8, 9])]
    sensors.GetInputPort("reaction_forces").FixValue(ctx, forces)
    sensors.GetInputPort("noise").FixValue(ctx, np.ones(6))
    _tick(sensors, ctx)
    np.testing.assert_allclose(sensors.GetOutputPort("wrench_measured").Eval(ctx), [7, 8, 0.3, 4, 5, 3])
