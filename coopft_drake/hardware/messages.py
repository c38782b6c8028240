"""Pure conversions between the servo-board LCM messages and the station's vectors (no Drake systems).

Times travel as integer microseconds (``utime``); vectors are stacked arm-major (see the ``.lcm`` files in
``lcmtypes/``). The LeafSystems in :mod:`coopft_drake.hardware.interface` and
:mod:`coopft_drake.hardware.servo` call these functions, and so do the tests.
"""

from dataclasses import dataclass

import numpy as np

from coopft_drake.hardware.lcmtypes import servo_command_t, servo_status_t


def to_utime(t: float) -> int:
    """Seconds -> integer microseconds (rounded)."""
    return int(round(float(t) * 1e6))


def from_utime(utime: int) -> float:
    """Integer microseconds -> seconds."""
    return float(utime) * 1e-6


def tick_index(t: float, period: float) -> int:
    """Index k of the latest control tick t_k = k * period at or before time t (tolerant to rounding)."""
    return int(np.floor(t / period + 1e-6))


UNDECODABLE = -1
"""``num_joints`` of the stand-in message a subscriber holds after bytes that do not decode as its type
(:class:`coopft_drake.hardware.interface.TolerantSerializer`): :func:`decode_status` reports it as
received but malformed (a ``malformed`` link fault), :func:`decode_command` as an invalid command."""


def undecodable_status() -> servo_status_t:
    """The stand-in status for undecodable bytes on the status channel (seq -1, num_joints UNDECODABLE)."""
    msg = servo_status_t()
    msg.seq = msg.command_seq = -1
    msg.num_joints = UNDECODABLE
    return msg


def undecodable_command() -> servo_command_t:
    """The stand-in command for undecodable bytes on the command channel (seq -1, num_joints UNDECODABLE)."""
    msg = servo_command_t()
    msg.seq = -1
    msg.num_joints = UNDECODABLE
    return msg


def make_command(t: float, seq: int, torque, brake, nonce: int = 0) -> servo_command_t:
    """A command message: torque [N m] and brake flags (> 0.5 = engage) per joint, with the run's pairing
    ``nonce`` (the board's, from its statuses; the board refuses any other)."""
    torque = np.asarray(torque, dtype=float)
    brake = np.asarray(brake, dtype=float)
    msg = servo_command_t()
    msg.utime = to_utime(t)
    msg.seq = int(seq)
    msg.nonce = int(nonce)
    msg.num_joints = len(torque)
    msg.joint_torque = torque.tolist()
    msg.joint_brake = [1 if b > 0.5 else 0 for b in brake]
    return msg


def safe_command(t: float, seq: int, num_joints: int, nonce: int = 0) -> servo_command_t:
    """Zero torque, every brake engaged: what the controller side sends when it stops on a fault."""
    return make_command(t, seq, np.zeros(num_joints), np.ones(num_joints), nonce)


@dataclass(frozen=True)
class DecodedCommand:
    """A command as the board applies it. ``valid`` is False for a command of the wrong size or with
    non-finite torques (the board then applies zero torque with every brake engaged)."""

    torque: np.ndarray
    brake: np.ndarray
    seq: int
    time: float
    valid: bool


def decode_command(msg: servo_command_t, num_joints: int) -> DecodedCommand:
    """The torques and brakes of ``msg`` for a board with ``num_joints`` joints. A message with no joints
    (the board's value before the first command) is zero torque, brakes released, seq -1 -- the board
    admits only commands that pass :func:`coopft_drake.hardware.link.check_command`, so a received
    ``num_joints: 0`` never gets here; the :func:`undecodable_command` stand-in is invalid (zero torque,
    every brake), like a wrong-sized one."""
    n = int(num_joints)
    if msg.num_joints == 0:
        return DecodedCommand(np.zeros(n), np.zeros(n), -1, from_utime(msg.utime), True)
    torque = np.asarray(msg.joint_torque, dtype=float)
    brake = np.asarray(msg.joint_brake, dtype=float)
    if msg.num_joints != n or len(torque) != n or len(brake) != n or not np.all(np.isfinite(torque)):
        return DecodedCommand(np.zeros(n), np.ones(n), int(msg.seq), from_utime(msg.utime), False)
    return DecodedCommand(torque, (brake > 0.5).astype(float), int(msg.seq), from_utime(msg.utime), True)


def make_status(t: float, seq: int, command_seq: int, position, velocity, wrench, brake, nonce: int = 0) -> servo_status_t:
    """A status message. ``velocity`` None or empty gives ``num_velocities`` 0 (a board without velocity
    estimates): :func:`decode_status` reports such a status as not well formed (a ``malformed`` link
    fault), since this controller side needs the board's estimates."""
    position = np.asarray(position, dtype=float)
    velocity = np.zeros(0) if velocity is None else np.asarray(velocity, dtype=float)
    wrench = np.asarray(wrench, dtype=float)
    msg = servo_status_t()
    msg.utime = to_utime(t)
    msg.seq = int(seq)
    msg.command_seq = int(command_seq)
    msg.nonce = int(nonce)
    msg.num_joints = len(position)
    msg.joint_position = position.tolist()
    msg.num_velocities = len(velocity)
    msg.joint_velocity = velocity.tolist()
    msg.num_wrenches = len(wrench)
    msg.wrist_wrench = wrench.tolist()
    msg.joint_brake = [1 if b > 0.5 else 0 for b in np.asarray(brake, dtype=float)]
    return msg


@dataclass(frozen=True)
class DecodedStatus:
    """A status as vectors. ``received`` is False for the subscriber's value before the first message;
    ``well_formed`` is False when the sizes do not match the controller's arm count (or the message is the
    :func:`undecodable_status` stand-in); ``finite`` is False when any reading is NaN or infinite;
    ``decodable`` is False for the stand-in (its seq and time mean nothing); ``nonce`` is the board's
    pairing nonce."""

    time: float
    seq: int
    command_seq: int
    position: np.ndarray
    velocity: np.ndarray
    wrench: np.ndarray
    received: bool
    well_formed: bool
    finite: bool
    decodable: bool = True
    nonce: int = 0


def decode_status(msg: servo_status_t, num_joints: int) -> DecodedStatus:
    """The readings of ``msg`` for a controller of ``num_joints`` joints (3 per arm)."""
    n = int(num_joints)
    q = np.asarray(msg.joint_position, dtype=float)
    v = np.asarray(msg.joint_velocity, dtype=float)
    h = np.asarray(msg.wrist_wrench, dtype=float)
    decodable = msg.num_joints != UNDECODABLE
    received = msg.num_joints > 0 or not decodable
    well_formed = msg.num_joints == n and len(q) == n and len(v) == n and len(h) == n
    finite = bool(np.all(np.isfinite(q)) and np.all(np.isfinite(v)) and np.all(np.isfinite(h)))
    return DecodedStatus(
        from_utime(msg.utime),
        int(msg.seq),
        int(msg.command_seq),
        q,
        v,
        h,
        received,
        received and well_formed,
        finite,
        decodable,
        int(msg.nonce),
    )
