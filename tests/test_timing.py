"""Pins down when the controller side samples the plant (drake 1.51 event semantics).

At a control tick t_k the discrete plant's step from t_k is applied before the other systems' periodic
updates at t_k read it, so every periodic system reads the state at t_k + h (h the plant step). The
torque it commands then acts from t_k + h on: the sample-to-actuation latency is zero and the torque of
tick k holds over [t_k + h, t_{k+1} + h]. The logs follow the same convention (collect_log).
"""

import numpy as np
from conftest import run_scenario

from coopft_drake.scenario import Scenario


def test_logged_samples_are_the_plant_state_one_step_after_the_tick():
    s = Scenario(duration=1.0)
    s.sensors.position_noise_std = 0.0
    s.sensors.encoder_counts_per_rev = 2**30  # quantization far below what the test looks at
    built, log = run_scenario(s)
    h = s.plant.time_step
    t_true, q_true = log["true_time"], log["q_true"]
    for t, q_meas in zip(log["joint_position_measured_time"][1:], log["joint_position_measured"][1:], strict=True):
        k_after = int(np.argmin(np.abs(t_true - (t + h))))
        k_at = int(np.argmin(np.abs(t_true - t)))
        assert np.abs(q_meas - q_true[k_after]).max() < 1e-7
        if np.abs(q_true[k_after] - q_true[k_at]).max() > 1e-5:
            assert np.abs(q_meas - q_true[k_at]).max() > 1e-6
