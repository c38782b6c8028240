"""The ``controller_mode`` record the supervisor sends the controller: [phase, status of each joint, test
torque of each joint].

It is the controller's only contract with the supervisor (paper §3, Fig 1: the supervisor switches the
controller), kept apart from both so that neither imports the other. The numeric codes are part of the
logs and of the LCM hardware interface: they never change.
"""

import functools
from enum import IntEnum

import numpy as np
from pydrake.common.containers import namedview


class JointStatus(IntEnum):
    """Per-joint status in ``controller_mode``."""

    HEALTHY = 0
    """Actuated: the joint takes part in the fault-free or reconfigured law."""
    PASSIVE = 1
    """Free-swinging (FSJF): no torque, moves with the chain (§5.2 passive-joint law)."""
    LOCKED = 2
    """Locked (LJF, or held by its brake): still (§5.3 locked-joint law)."""


class Phase(IntEnum):
    """``controller_mode.phase``: what the controller does at its tick."""

    NORMAL = 0
    """The fault-free hybrid law (§2)."""
    RECONFIGURED = 1
    """The reconfigured law for the joint status: §5.2 with passive joints, else §5.3 with locked ones."""
    BRAKING = 2
    """Every brake holds before a replan from rest: zero torque, squeeze integral frozen."""
    STOPPED = 3
    """Safe stop: every brake on for the rest of the run, zero torque."""
    TESTING = 4
    """Active isolation test: the controller commands exactly the test torques, integral frozen."""


BRAKED_PHASES = (Phase.BRAKING, Phase.STOPPED, Phase.TESTING)
"""Phases in which (some) brakes hold and the controller commands no law torque."""


def mode_size(num_joints: int) -> int:
    """Length of ``controller_mode``: [phase, status of each joint, test torque of each joint]."""
    return 2 * num_joints + 1


@functools.cache
def controller_mode_type(num_joints: int) -> type:
    """The namedview class of ``controller_mode`` for ``num_joints`` stacked joints: fields ``phase``,
    ``status_0`` ... ``status_{n-1}``, ``test_torque_0`` ... ``test_torque_{n-1}``, plus the slices
    ``status`` and ``test_torque`` (views onto the same vector)."""
    n = int(num_joints)
    fields = ["phase", *(f"status_{i}" for i in range(n)), *(f"test_torque_{i}" for i in range(n))]
    base = namedview("ControllerMode", fields)
    return type(
        "ControllerMode",
        (base,),
        {
            "status": property(lambda self: self[1 : n + 1], doc="(n,) JointStatus codes."),
            "test_torque": property(lambda self: self[n + 1 :], doc="(n,) [N m] active test torques."),
        },
    )


def controller_mode(vector):
    """A ControllerMode view onto a ``controller_mode`` vector (its length gives the number of joints)."""
    v = np.asarray(vector)
    return controller_mode_type((len(v) - 1) // 2)(v)


def mode_fields(vector) -> tuple:
    """(Phase, status (n floats), test torque (n floats)) of a ``controller_mode`` vector, as Python values:
    what :func:`controller_mode` views, read once (the controller's tick)."""
    v = vector.tolist() if isinstance(vector, np.ndarray) else [float(x) for x in vector]
    n = (len(v) - 1) // 2
    return Phase(int(v[0])), v[1 : n + 1], v[n + 1 :]


def encode_mode(phase: Phase, status, test_torque=None) -> np.ndarray:
    """The ``controller_mode`` vector of a phase, the joint status and (TESTING only) the test torques."""
    status = np.asarray(status, dtype=float)
    test = np.zeros(len(status)) if test_torque is None else np.asarray(test_torque, dtype=float)
    return np.concatenate([[float(phase)], status, test])
