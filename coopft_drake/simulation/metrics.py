"""Post-run metrics computed from logged signals (pure numpy)."""

import numpy as np

from coopft_drake.kinematics.planar import (
    CooperativeGeometry,
    arm_forward_kinematics,
    load_pose_from_arm,
    loop_closure_errors,
    pose_difference,
    split_arms,
    squeeze_projector,
    wrench_sensor_to_world,
)


def load_pose_series(q_series: np.ndarray, geometry: CooperativeGeometry, arm: int = 0) -> np.ndarray:
    """(N, 3) load pose from arm ``arm``'s joint angles at each sample; q_series is (N, 3m)."""
    g = geometry
    return np.array(
        [load_pose_from_arm(q[3 * arm : 3 * arm + 3], g.bases[arm], g.grasps[arm], g.link_lengths) for q in q_series]
    )


def loop_closure_series(q_series: np.ndarray, geometry: CooperativeGeometry) -> np.ndarray:
    """(N,) worst loop-closure distance [m] at each sample."""
    return np.array([loop_closure_errors(q, geometry).max() for q in q_series])


def world_wrenches(q_series: np.ndarray, wrench_sensor_series: np.ndarray, geometry: CooperativeGeometry) -> np.ndarray:
    """(N, 3m) wrist wrenches rotated from sensor to world axes with the given joint angles."""
    m = geometry.num_arms
    out = np.empty_like(np.asarray(wrench_sensor_series, dtype=float))
    for k, (q, h) in enumerate(zip(q_series, wrench_sensor_series, strict=True)):
        qs, hs = split_arms(q, m), split_arms(h, m)
        out[k] = np.concatenate(
            [
                wrench_sensor_to_world(hs[i], arm_forward_kinematics(qs[i], geometry.bases[i], geometry.link_lengths)[2])
                for i in range(m)
            ]
        )
    return out


def squeeze_series(q_series: np.ndarray, h_world_series: np.ndarray, geometry: CooperativeGeometry) -> np.ndarray:
    """(N, 3m) squeeze component P_s(x_o) h of the world-axis wrist wrenches."""
    x_o = load_pose_series(q_series, geometry)
    return np.array([squeeze_projector(x, geometry) @ h for x, h in zip(x_o, h_world_series, strict=True)])


def squeeze_force_magnitude(squeeze: np.ndarray, num_arms: int) -> np.ndarray:
    """(N,) largest in-plane squeeze force [N] over the arms at each sample."""
    s = np.asarray(squeeze).reshape(len(squeeze), num_arms, 3)
    return np.linalg.norm(s[:, :, :2], axis=2).max(axis=1)


def final_pose_error(actual: np.ndarray, desired: np.ndarray) -> dict:
    """{"position": m, "orientation": rad} of actual vs desired planar pose."""
    d = pose_difference(actual, desired)
    return {"position": float(np.linalg.norm(d[:2])), "orientation": float(abs(d[2]))}


def tracking_rms(actual: np.ndarray, desired: np.ndarray) -> dict:
    """{"position": m, "orientation": rad} RMS tracking error over a run."""
    if len(actual) == 0:
        return {"position": None, "orientation": None}
    d = pose_difference(actual, desired)
    return {
        "position": float(np.sqrt(np.mean(np.sum(d[:, :2] ** 2, axis=1)))),
        "orientation": float(np.sqrt(np.mean(d[:, 2] ** 2))),
    }


def squeeze_relative_error(t: np.ndarray, squeeze: np.ndarray, num_arms: int, desired: float, after: float):
    """Largest |squeeze force - desired| / desired over the arms and the samples with t >= after (None if
    there are none or the desired force is zero)."""
    sel = np.asarray(t) >= after
    if desired <= 0 or not np.any(sel):
        return None
    s = np.asarray(squeeze)[sel].reshape(int(sel.sum()), num_arms, 3)
    return float(np.abs(np.linalg.norm(s[:, :, :2], axis=2) - desired).max() / desired)
