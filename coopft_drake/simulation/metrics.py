"""Post-run metrics computed from logged signals (pure numpy)."""

import numpy as np

from coopft_drake.kinematics.planar import (
    CooperativeGeometry,
    pose_difference,
    squeeze_projector,
)


def end_effector_series(q_series: np.ndarray, geometry: CooperativeGeometry) -> np.ndarray:
    """(N, m, 3) every arm's end-effector pose at each sample (arm_forward_kinematics, vectorized over
    samples and arms); q_series is (N, 3m)."""
    g = geometry
    q = np.asarray(q_series, dtype=float).reshape(-1, g.num_arms, 3)
    a = np.cumsum(q, axis=2) + g.bases[None, :, 2:3]
    ee = np.empty_like(a)
    ee[..., 0] = g.bases[None, :, 0] + np.sum(g.link_lengths * np.cos(a), axis=2)
    ee[..., 1] = g.bases[None, :, 1] + np.sum(g.link_lengths * np.sin(a), axis=2)
    ee[..., 2] = a[..., 2]
    return ee


def _load_from_ee(ee: np.ndarray, grasp: np.ndarray) -> np.ndarray:
    """(N, 3) load_pose_from_end_effector for (N, 3) end-effector poses of one grasp."""
    th = ee[:, 2] - grasp[2]
    c, s = np.cos(th), np.sin(th)
    return np.column_stack([ee[:, 0] - (c * grasp[0] - s * grasp[1]), ee[:, 1] - (s * grasp[0] + c * grasp[1]), th])


def load_pose_series(q_series: np.ndarray, geometry: CooperativeGeometry, arm: int = 0) -> np.ndarray:
    """(N, 3) load pose phi_arm (eq 4) from arm ``arm``'s joint angles at each sample; q_series is (N, 3m)."""
    ee = end_effector_series(q_series, geometry)
    return _load_from_ee(ee[:, arm], geometry.grasps[arm])


def loop_closure_series(q_series: np.ndarray, geometry: CooperativeGeometry) -> np.ndarray:
    """(N,) worst loop-closure distance [m] at each sample (loop_closure_errors, vectorized)."""
    g = geometry
    ee = end_effector_series(q_series, g)
    x_o = _load_from_ee(ee[:, 0], g.grasps[0])
    c, s = np.cos(x_o[:, 2]), np.sin(x_o[:, 2])
    worst = np.zeros(len(x_o))
    for i in range(1, g.num_arms):
        gx, gy = g.grasps[i][0], g.grasps[i][1]
        dx = ee[:, i, 0] - (x_o[:, 0] + c * gx - s * gy)
        dy = ee[:, i, 1] - (x_o[:, 1] + s * gx + c * gy)
        worst = np.maximum(worst, np.hypot(dx, dy))
    return worst


def world_wrenches(q_series: np.ndarray, wrench_sensor_series: np.ndarray, geometry: CooperativeGeometry) -> np.ndarray:
    """(N, 3m) wrist wrenches rotated from sensor to world axes with the given joint angles
    (wrench_sensor_to_world per arm and sample, vectorized)."""
    h = np.asarray(wrench_sensor_series, dtype=float)
    H = h.reshape(len(h), geometry.num_arms, 3)
    th = end_effector_series(q_series, geometry)[..., 2]
    c, s = np.cos(th), np.sin(th)
    out = H.copy()
    out[..., 0] = c * H[..., 0] - s * H[..., 1]
    out[..., 1] = s * H[..., 0] + c * H[..., 1]
    return out.reshape(h.shape)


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
