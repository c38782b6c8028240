"""Plant-side fault injection: the actuator fault injector and the sensor fault channels."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from coopft_drake.faults.channels import SensorFaultChannel, corrupt_reading
from coopft_drake.faults.injector import FaultInjector
from coopft_drake.faults.schedule import ScheduledFault, active_mask, event_times
from coopft_drake.scenario import FaultConfig, Scenario
from coopft_drake.simulation.run import simulate

T = 0.05


def test_schedule_activity_and_events():
    f = ScheduledFault("FSJF", 4, onset=1.0, clear=2.0)
    assert (f.arm, f.joint) == (2, 2)
    assert not f.active(0.99) and f.active(1.0) and f.active(1.99) and not f.active(2.0)
    assert event_times([f, ScheduledFault("LJF", 0, 0.5)]) == [0.5, 1.0, 2.0]
    np.testing.assert_array_equal(active_mask([f], ("FSJF",), 1.5, 6), [0, 0, 0, 0, 1, 0])


def test_injector_removes_the_torque_of_a_free_swinging_joint_from_onset_to_clear():
    inj = FaultInjector([ScheduledFault("FSJF", 1, onset=0.12, clear=0.3), ScheduledFault("LJF", 5, onset=0.2)], 6)
    ctx = inj.CreateDefaultContext()
    inj.GetInputPort("joint_torque_commanded").FixValue(ctx, np.arange(1.0, 7.0))
    out = inj.GetOutputPort("joint_torque_applied")
    sim = Simulator(inj, ctx)
    sim.AdvanceTo(0.11)
    np.testing.assert_array_equal(out.Eval(ctx), np.arange(1.0, 7.0))
    sim.AdvanceTo(0.125)  # the onset event at 0.12 has fired
    np.testing.assert_array_equal(out.Eval(ctx), [1, 0, 3, 4, 5, 6])
    sim.AdvanceTo(0.25)  # the LJF's torque passes (its brake absorbs it: tests/test_realism.py)
    np.testing.assert_array_equal(out.Eval(ctx), [1, 0, 3, 4, 5, 6])
    sim.AdvanceTo(0.31)  # cleared
    np.testing.assert_array_equal(out.Eval(ctx), np.arange(1.0, 7.0))


@pytest.mark.parametrize(
    "mode, want",
    [("bias", 1.2), ("frozen", 0.7), ("drift", 1.0 + 0.2 * 0.5), ("nonfinite", float("nan"))],
)
def test_corrupt_reading_modes(mode, want):
    f = ScheduledFault("JPF", 0, onset=1.0, mode=mode, magnitude=0.2)
    got = corrupt_reading(1.0, f, 1.5, frozen_value=0.7, seed=0, period=T)
    assert (math.isnan(got) and math.isnan(want)) or got == pytest.approx(want)


def test_noise_mode_is_a_fresh_sample_each_tick_and_reproducible():
    f = ScheduledFault("JVF", 2, onset=0.0, mode="noise", magnitude=0.1)
    a = [corrupt_reading(0.0, f, k * T, 0.0, seed=3, period=T) for k in range(200)]
    assert a == [corrupt_reading(0.0, f, k * T, 0.0, seed=3, period=T) for k in range(200)]
    assert 0.07 < np.std(a) < 0.13 and len(set(a)) == 200


def test_frozen_channel_holds_the_onset_reading():
    ch = SensorFaultChannel([ScheduledFault("JPF", 1, onset=0.1, mode="frozen")], "JPF", 3, T)
    ctx = ch.CreateDefaultContext()
    port = ch.GetInputPort("reading").FixValue(ctx, [0.0, 0.5, 0.0])
    sim = Simulator(ch, ctx)
    sim.AdvanceTo(0.105)
    port.GetMutableData().set_value(np.array([0.0, 0.9, 1.0]))
    np.testing.assert_allclose(ch.GetOutputPort("reading_out").Eval(ctx), [0.0, 0.5, 1.0])


def _scenario(fault: FaultConfig, duration=2.0):
    s = Scenario(duration=duration)
    s.faults = [fault]
    s.active_isolation = False  # the plant-side fault is under test here, not the supervisor's test
    return s


def test_locked_joint_is_held_still_from_the_plant_step_after_the_onset():
    # The brake grips in the event at the onset; the plant's step at that same instant still ran with the
    # brake open, so the joint stops within the next step (near-rigid SAP: a 2e-5 rad/s residue there)
    # and then creeps by torque / BRAKE_KD, far below an encoder count.
    s = _scenario(FaultConfig(kind="LJF", arm=2, joint=3, onset=0.8))
    r = simulate(s, progress=False)
    t, q, v = r.log["true_time"], r.log["q_true"][:, 5], r.log["v_true"][:, 5]
    after = t >= 0.8 + 2 * s.plant.time_step + 1e-9
    assert np.abs(v[after]).max() < 1e-5
    assert np.ptp(q[after]) < 1e-5
    assert np.ptp(q[t < 0.8]) > 1e-4  # it was moving before
    assert r.summary["completed"]


def test_free_swinging_joint_gets_no_torque():
    s = _scenario(FaultConfig(kind="FSJF", arm=1, joint=1, onset=0.5), duration=1.0)
    from coopft_drake.simulation.diagram import build_diagram

    built = build_diagram(s)
    sim = Simulator(built.diagram)
    sim.AdvanceTo(0.9)
    station = built.station.diagram
    inj = station.GetSubsystemByName("fault_injector")
    ictx = inj.GetMyContextFromRoot(sim.get_context())
    assert inj.GetOutputPort("joint_torque_applied").Eval(ictx)[0] == 0.0
    assert inj.GetInputPort("joint_torque_commanded").Eval(ictx)[0] != 0.0


def test_a_position_fault_also_corrupts_the_derived_velocity():
    s = _scenario(FaultConfig(kind="JPF", arm=1, joint=2, onset=1.0, mode="bias", magnitude=0.2))
    r = simulate(s, progress=False)
    t, v = r.log["time"], r.log["joint_velocity_estimated"][:, 1]
    k = int(np.argmin(np.abs(t - 1.0)))
    assert v[k] > 2.0  # 0.2 rad in one 0.05 s sample
    assert np.abs(r.log["joint_velocity_corrected"][k, 1]) < 0.5  # the FDI replaced it
