"""The plant profiles: brakes and locks inside the diagram, stiction, the actuator model, per-run spread."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from coopft_drake.faults.schedule import ScheduledFault
from coopft_drake.fdi.dataset import RunSpec
from coopft_drake.plant.actuator import ActuatorModel, actuator_torque
from coopft_drake.plant.brakes import JointBrakes
from coopft_drake.plant.cooperative import arm_inertias
from coopft_drake.plant.realism import resolve_realism
from coopft_drake.plant.station import make_station, set_station_run
from coopft_drake.scenario import ScenarioError, load_scenario

QUIET_ACTUATOR = "plant: {actuator: {bias: [0, 0, 0], ripple: [0, 0, 0], noise: [0, 0, 0], gain_error: 0}}"


def _station_run(overrides, tau, brake=None, seconds=1.0):
    """A plain drake Simulator around the station alone: fixed torques (and brake command) for ``seconds``.
    Returns (station, logged joint velocities (N, 6), final stacked q - q0)."""
    s = load_scenario(overrides=overrides)
    st = make_station(s)
    d = st.diagram
    sim = Simulator(d)
    ctx = sim.get_mutable_context()
    d.GetInputPort("joint_torque_commanded").FixValue(ctx, np.asarray(tau, dtype=float))
    if brake is not None:
        d.GetInputPort("joint_brake_commanded").FixValue(ctx, np.asarray(brake, dtype=float))
    cp = st.cooperative
    nq = cp.plant.num_positions()
    velocities = []
    sim.Initialize()
    for t in np.arange(0.05, seconds + 1e-9, 0.05):
        sim.AdvanceTo(t)
        velocities.append(d.GetOutputPort("plant_state").Eval(ctx)[nq + cp.position_indices])
    q = cp.stacked_positions(d.GetOutputPort("plant_state").Eval(ctx)[:nq])
    return st, np.array(velocities), q - cp.q0


TAU = [0.4, 0, 0, 0, 0, 0]


@pytest.mark.parametrize("profile", ["ideal", "realistic"])
def test_plain_simulator_holds_a_locked_and_a_braked_joint_and_lets_a_free_one_swing(profile):
    prof = f"plant: {{profile: {profile}}}"
    _, _, free = _station_run([prof], TAU)
    assert abs(free[0]) > 0.5  # 0.4 N m swings an unbraked chain far in 1 s
    _, _, locked = _station_run([prof, "faults: [{kind: LJF, arm: 1, joint: 1, onset: 0.0}]"], TAU)
    assert abs(locked[0]) < 1e-5
    _, v, braked = _station_run([prof], TAU, brake=[1, 0, 0, 0, 0, 0])
    # The realistic brake grips 30 ms after the command: the joint moves about a milliradian first.
    assert abs(braked[0]) < (5e-3 if profile == "realistic" else 1e-5)
    assert np.abs(v[2:, 0]).max() < 1e-4  # then held


def test_a_brake_slips_above_its_holding_torque():
    over = ["plant: {brakes: {holding_torque: [0.3, 0.3, 0.3]}}", "faults: [{kind: LJF, arm: 1, joint: 1, onset: 0.0}]"]
    _, _, held = _station_run(over, [0.2, 0, 0, 0, 0, 0])
    _, _, slipped = _station_run(over, [0.8, 0, 0, 0, 0, 0])
    assert abs(held[0]) < 1e-4 and abs(slipped[0]) > 0.1


def test_stiction_holds_the_chain_at_rest_without_chatter_and_breaks_away_above_it():
    """Below the static friction the implicit (SAP) stiction actuators hold every joint: no velocity
    sample above 1e-5 rad/s (an explicit friction law at this step would chatter around zero). Well
    above it the chain moves."""
    prof = ["plant: {profile: realistic, spread: {friction: 0}}", QUIET_ACTUATOR]
    _, v, dq = _station_run(prof, [0.02, 0, 0, 0, 0, 0])  # joint statics 0.075 / 0.075 / 0.0375 N m
    assert np.abs(v).max() < 1e-5 and np.abs(dq).max() < 1e-5
    _, v, dq = _station_run(prof, [0.5, 0, 0, 0, 0, 0])
    assert np.abs(dq).max() > 0.05


def test_brakes_latch_the_command_after_their_delay_and_grip_an_ljf_at_its_onset():
    brakes = JointBrakes([ScheduledFault("LJF", 2, onset=0.12, clear=0.3)], 3, 0.05, 0.03)
    ctx = brakes.CreateDefaultContext()
    brakes.GetInputPort("joint_brake_commanded").FixValue(ctx, [1.0, 0.0, 0.0])
    out = brakes.GetOutputPort("brake_engaged")
    sim = Simulator(brakes, ctx)
    sim.AdvanceTo(0.02)
    np.testing.assert_array_equal(out.Eval(ctx), [0, 0, 0])  # commanded at 0, grips at 0.03
    sim.AdvanceTo(0.035)
    np.testing.assert_array_equal(out.Eval(ctx), [1, 0, 0])
    sim.AdvanceTo(0.125)
    np.testing.assert_array_equal(out.Eval(ctx), [1, 0, 1])  # the LJF from its onset
    sim.AdvanceTo(0.31)
    np.testing.assert_array_equal(out.Eval(ctx), [1, 0, 0])  # cleared
    direct = JointBrakes([], 3, 0.05, 0.0)  # no delay: the command passes straight through
    c2 = direct.CreateDefaultContext()
    direct.GetInputPort("joint_brake_commanded").FixValue(c2, [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(direct.GetOutputPort("brake_engaged").Eval(c2), [0, 1, 0])
    assert not direct.GetInputPort("joint_brake_commanded").HasValue(direct.CreateDefaultContext())


def test_actuator_model_applies_gain_bias_cogging_and_latency():
    s = load_scenario(overrides=["plant: {profile: realistic, actuator: {noise: [0, 0, 0], latency: 0.01}}"])
    r = resolve_realism(s)
    n = 6
    idx = np.arange(n)
    act = ActuatorModel(r, idx, 2 * n, 0.05, seed=0)
    ctx = act.CreateDefaultContext()
    q = np.linspace(-1.0, 1.0, n)
    act.GetInputPort("plant_state").FixValue(ctx, np.concatenate([q, np.zeros(n)]))
    cmd = act.GetInputPort("joint_torque_commanded").FixValue(ctx, np.full(n, 0.3))
    out = act.GetOutputPort("joint_torque_actuated")
    sim = Simulator(act, ctx)
    sim.AdvanceTo(0.005)
    np.testing.assert_allclose(out.Eval(ctx), r.torque_bias)  # nothing latched yet: the bias only
    sim.AdvanceTo(0.011)  # latched at 0.01
    want = actuator_torque(np.full(n, 0.3), r.torque_gain, r.torque_bias, r.ripple, r.ripple_cycles, r.ripple_phase, q, 0, 0)
    np.testing.assert_allclose(out.Eval(ctx), want)
    cmd.GetMutableData().set_value(np.full(n, -0.2))  # a new command reaches the joint only at the next latch
    sim.AdvanceTo(0.055)
    np.testing.assert_allclose(out.Eval(ctx), want)
    sim.AdvanceTo(0.061)
    assert np.all(out.Eval(ctx) < 0)


def test_realism_resolution_profile_values_explicit_values_and_seeded_draws():
    ideal = resolve_realism(load_scenario())
    assert not ideal.has_friction and not ideal.has_actuator_model and not ideal.has_wrench_offsets
    np.testing.assert_array_equal(ideal.mass_scale, 1.0)
    a = resolve_realism(load_scenario(overrides=["seed: 4", "plant: {profile: realistic}"]))
    b = resolve_realism(load_scenario(overrides=["seed: 4", "plant: {profile: realistic}"]))
    c = resolve_realism(load_scenario(overrides=["seed: 5", "plant: {profile: realistic}"]))
    np.testing.assert_array_equal(a.mass_scale, b.mass_scale)
    assert not np.allclose(a.mass_scale, c.mass_scale)
    assert np.all(np.abs(a.mass_scale - 1) <= 0.05) and np.all(np.abs(a.inertia_scale - 1) <= 0.1)
    assert np.all(a.static >= a.coulomb) and a.has_friction and a.has_actuator_model
    own = resolve_realism(
        load_scenario(overrides=["plant: {profile: realistic, friction: {coulomb: [0, 0, 0], static: [0, 0, 0]}}"])
    )
    assert not own.has_friction  # an explicit value wins over the profile's


def test_the_controller_side_sees_the_nominal_arm_not_the_spread_plant():
    s = load_scenario(overrides=["seed: 3", "plant: {profile: realistic}"])
    station = make_station(s)
    cp = station.cooperative
    nominal = arm_inertias(cp)
    np.testing.assert_allclose(nominal[0].izz[:2], [0.0075, 0.0075])  # the published values (REALISM.md)
    ctx = station.diagram.CreateDefaultContext()
    set_station_run(station, ctx, s)  # the run's spread is in its context
    link1 = cp.plant.GetBodyByName("link1", cp.arm_instances[0])
    true_mass = link1.get_mass(cp.plant.GetMyContextFromRoot(ctx))
    assert true_mass == pytest.approx(0.85 * resolve_realism(s).mass_scale[0, 0])
    assert true_mass != pytest.approx(nominal[0].masses[0])


def test_realistic_runs_start_from_seeded_poses_with_the_bases_in_place():
    specs = [RunSpec(20_000_000 + k, 3.0, 0.45, 0.1, 2, None, overrides=("plant: {profile: realistic}",)) for k in range(3)]
    scenarios = [sp.scenario() for sp in specs]
    starts = np.array([s.plant.load_initial_pose for s in scenarios])
    assert len({tuple(x) for x in starts.round(6)}) == 3 and np.all(np.abs(starts) <= [0.03, 0.03, 0.15])
    for s in scenarios:
        np.testing.assert_allclose(np.array(s.plant.base_poses)[:, :2], [[-0.55, 0.0], [0.55, 0.0]], atol=1e-12)
    assert RunSpec(20_000_000, 3.0).scenario().plant.load_initial_pose == [0.0, 0.0, 0.0]  # ideal: one start


@pytest.mark.parametrize(
    "override, field",
    [
        ("plant: {friction: {coulomb: [-0.01, 0, 0]}}", "plant.friction.coulomb[0]"),
        ("plant: {friction: {static: [.inf, 0, 0]}}", "plant.friction.static[0]"),
        ("plant: {brakes: {holding_torque: [1, 1]}}", "plant.brakes.holding_torque"),
        ("plant: {brakes: {delay: 0.05}}", "plant.brakes.delay"),
        ("plant: {actuator: {latency: -0.005}}", "plant.actuator.latency"),
        ("plant: {spread: {friction: 2}}", "plant.spread.friction"),
        ("plant: {spread: {mass: .nan}}", "plant.spread.mass"),
        ("sensors: {wrench_drift: [-1, 0, 0]}", "sensors.wrench_drift[0]"),
        ("plant: {profile: hardware}", "plant.profile"),
    ],
)
def test_bad_realism_values_name_their_field(override, field):
    with pytest.raises(ScenarioError) as e:
        load_scenario(overrides=[override])
    assert e.value.field == field


def test_the_kinematic_fdi_noise_model_is_the_models_calibration_not_the_simulator_settings():
    from coopft_drake.fdi.neural import default_model_path, load_model
    from coopft_drake.simulation.diagram import build_diagram, kinematic_noise

    for profile in ("ideal", "realistic"):
        s = load_scenario(overrides=[f"plant: {{profile: {profile}}}", "sensors: {position_noise_std: 0.01}"])
        noise = load_model(default_model_path(2, profile=profile)).meta["kinematic_noise"]
        sigma_q, sigma_v, source = kinematic_noise(s)
        assert (sigma_q, sigma_v) == (noise["sigma_q"], noise["sigma_v"]) and source.startswith("calibrated")
        cfg = build_diagram(s).diagram.GetSubsystemByName("kinematic_fdi")._cfg
        assert (cfg.sigma_q, cfg.sigma_v) == (noise["sigma_q"], noise["sigma_v"])  # not 0.01 from the sensors
    assert kinematic_noise(load_scenario(overrides=["fdi: {detector: none}"]))[2] == "datasheet"
