"""§5.1 reading substitution: a declared reading is replaced by its estimate from the healthy arms (eq 7
for an angle; the velocity analogue of eq 9 for a velocity), for the controller and for the tests that
follow. One declared reading per arm is substituted this way; an arm with two or more is unusable as a
reference (the closure fit of :mod:`~coopft_drake.fdi.kinematic_fit` replaces them).

Beyond the paper: while the closure says a reading is wrong but not yet which one (an open position alarm,
eq 6, before eq 8 isolates a joint), :func:`carried_readings` stands in for every reading."""

import numpy as np

from coopft_drake.fdi.kinematic_statistics import joint_position_estimate, joint_velocity_estimate
from coopft_drake.kinematics.planar import CooperativeGeometry, chain_kinematics, mean_load_pose


def mean_pose(poses: np.ndarray) -> np.ndarray:
    """The mean of arms' load pose estimates (eq 4), as an array."""
    return np.array(mean_load_pose(np.asarray(poses).tolist()))


def substitutions(declared: np.ndarray, m: int):
    """arm -> replaced joint for arms with one declared joint; arms with more are unusable; the rest are
    the healthy references."""
    subs, unusable = {}, set()
    flags = np.asarray(declared).tolist()
    for a in range(m):
        js = [k for k in range(3) if flags[3 * a + k]]
        if len(js) == 1:
            subs[a] = int(js[0])
        elif len(js) > 1:
            unusable.add(a)
    healthy = [a for a in range(m) if a not in subs and a not in unusable]
    return subs, unusable, healthy


def declared_replaced(values: np.ndarray, found) -> np.ndarray:
    """The readings after a declaration (``found``: the index and eq 7's one value, or the closure fit's
    whole vector)."""
    idx, replacement = found
    if np.ndim(replacement) == 0:
        out = np.array(values, dtype=float)
        out[idx] = replacement
        return out
    return np.array(replacement, dtype=float)


def substitute_positions(th: np.ndarray, declared: np.ndarray, g: CooperativeGeometry) -> np.ndarray:
    """§5.1: replace the declared joints' angles by their eq 7 estimates from the healthy arms."""
    if not declared.any():
        return th
    subs, _, healthy = substitutions(declared, g.num_arms)
    out = np.where(np.isfinite(th), th, 0.0)
    if not healthy:
        return out
    ck = chain_kinematics(out, g)
    x_hat = mean_pose(ck.phi[healthy])
    for f, j in subs.items():
        out[3 * f + j] = joint_position_estimate(out[3 * f : 3 * f + 3], j, x_hat, g.bases[f], g.grasps[f])
    return out


def substitute_velocities(thd: np.ndarray, declared: np.ndarray, ck, g: CooperativeGeometry) -> np.ndarray:
    """§5.1: replace the declared joints' velocities by their estimates from the healthy arms."""
    out = np.where(np.isfinite(thd), thd, 0.0)
    if not declared.any():
        return out
    subs, _, healthy = substitutions(declared, g.num_arms)
    if not healthy:
        return out
    v_hat = np.mean([ck.D[i] @ out[3 * i : 3 * i + 3] for i in healthy], axis=0)
    for f, j in subs.items():
        out[3 * f + j] = joint_velocity_estimate(out[3 * f : 3 * f + 3], j, v_hat)
    return out


def carried_readings(theta: np.ndarray, theta_dot: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Beyond the paper: the readings of a tick in which the angle readings disagree (eq 6) and no joint is
    isolated yet, from the last tick's corrected ones (``theta``, ``theta_dot``): the angles carried one
    ``period`` on at their velocities, the velocities held.

    Which reading is wrong is not known yet, and an angle reading's error moves both arms' estimate of the
    load (eq 4), so the controller would answer it with every joint; a velocity reading the encoder filter
    derives from the wrong angle is wrong too. Over one tick the carried angles are off by the chain's
    acceleration times period^2 / 2 and the velocities by the acceleration times period."""
    theta, theta_dot = np.asarray(theta, dtype=float), np.asarray(theta_dot, dtype=float)
    return theta + period * theta_dot, theta_dot.copy()
