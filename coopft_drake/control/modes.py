"""The ``controller_mode`` signal the supervisor sends the controller: [phase, status of each joint, test
torque of each joint].

The controller side's only contract with the supervisor, kept apart from both so neither imports the other.
"""

JOINT_HEALTHY, JOINT_PASSIVE, JOINT_LOCKED = 0, 1, 2
"""Per-joint status: actuated; free-swinging (FSJF, §5.2: no torque, moves with the chain); locked
(LJF or held, §5.3: still)."""
PHASE_NORMAL, PHASE_RECONFIGURED, PHASE_BRAKING, PHASE_STOPPED, PHASE_TESTING = 0, 1, 2, 3, 4
"""``controller_mode[0]``: fault-free law; reconfigured law for the joint status; brakes holding (zero
torque, integrators frozen) before a replan from rest; safe stop (brakes on for good); active isolation
test (the controller commands exactly the test torques, integrators frozen)."""


def mode_size(num_joints: int) -> int:
    """Length of ``controller_mode``: [phase, status of each joint, test torque of each joint]."""
    return 2 * num_joints + 1
