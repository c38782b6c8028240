"""Fuzzing the board's command admission (issue 14): >= 10 000 random and mutated messages.

Every message is judged by an oracle written from the link's rules (docs/lcm_link.md), not from the
code: a command is admissible only if it decodes exactly (no bytes beyond it), carries the board's nonce,
has the board's joint count, finite torques, brake flags 0/1 and the seq of the board's tick (or is the
safe command for the tick just applied). 100 % of the others must be refused, and on a board driven
through the bus the plant must not move on any of them. (A bit flip inside a torque of an otherwise valid
command is admissible by these rules: LCM carries no integrity check, see docs/lcm_link.md.)"""

import math
import struct

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm

from coopft_drake.hardware.lcmtypes import servo_command_t
from coopft_drake.hardware.link import (
    CMD_ACCEPT,
    CMD_DUPLICATE,
    CMD_REFUSE,
    COMMAND_REFUSALS,
    LinkLimits,
    check_command,
    realtime_lead,
)
from coopft_drake.hardware.messages import make_command
from coopft_drake.hardware.servo import ServoBoard
from coopft_drake.scenario import load_scenario

N = 6
T = 0.05
NONCE = 0x2C0F_FEE0_DDBA_11ED
COUNT = 12_000
CREEP = 1e-5


def _valid(k: int, rng) -> servo_command_t:
    return make_command(k * T, k, rng.uniform(-2.0, 2.0, N), rng.integers(0, 2, N), NONCE)


def _random_int64(rng, avoid) -> int:
    while True:
        x = int(rng.integers(-(2**63), 2**63 - 1, dtype=np.int64, endpoint=True))
        if x != avoid:
            return x


def _field_mutant(k: int, rng) -> bytes:
    """A command for tick k with one to three fields set to a random bad value (maybe a harmless utime too)."""
    msg = _valid(k, rng)
    for field in rng.choice(["nonce", "seq", "num_joints", "nonfinite", "brake"], size=rng.integers(1, 4), replace=False):
        if field == "nonce":
            msg.nonce = _random_int64(rng, NONCE) if rng.random() < 0.7 else int(rng.choice([0, NONCE ^ 1, -NONCE]))
        elif field == "seq":
            bad = [k + 1, k + 2, k - 2, -1, 10**15, 2**63 - 1, -(2**63)]
            msg.seq = int(rng.choice(bad)) if rng.random() < 0.5 else _random_int64(rng, k)
            if msg.seq == k - 1:
                msg.seq = k + 1
        elif field == "num_joints":
            m = int(rng.choice([0, 1, 3, 5, 7, 9, 12, 60]))
            msg.num_joints = m
            msg.joint_torque = rng.uniform(-2, 2, m).tolist()
            msg.joint_brake = rng.integers(0, 2, m).tolist()
        elif field == "nonfinite" and msg.num_joints > 0:
            torque = list(msg.joint_torque)
            torque[int(rng.integers(0, len(torque)))] = float(rng.choice([np.nan, np.inf, -np.inf]))
            msg.joint_torque = torque
        elif field == "brake" and msg.num_joints > 0:
            brake = list(msg.joint_brake)
            brake[int(rng.integers(0, len(brake)))] = int(rng.choice([v for v in range(-128, 128) if v not in (0, 1)]))
            msg.joint_brake = brake
    if rng.random() < 0.3:
        msg.utime = _random_int64(rng, None)
    return msg.encode()


def fuzz_messages(k: int, seed: int, count: int = COUNT) -> list:
    """``count`` messages for a board at tick k: random bytes, cut or padded encodings, field mutants and
    bit flips of valid encodings (a quarter each)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        kind = i % 4
        if kind == 0:
            data = rng.bytes(int(rng.integers(0, 300)))
            if rng.random() < 0.5:  # the right fingerprint, random rest
                data = servo_command_t._get_packed_fingerprint() + data
        elif kind == 1:
            data = _valid(k, rng).encode()
            cut = int(rng.integers(0, len(data)))
            data = data[:cut] if rng.random() < 0.5 else data + rng.bytes(int(rng.integers(1, 40)))
        elif kind == 2:
            data = _field_mutant(k, rng)
        else:
            buf = bytearray(_valid(k, rng).encode())
            for _ in range(int(rng.integers(1, 5))):
                bit = int(rng.integers(0, 8 * len(buf)))
                buf[bit // 8] ^= 1 << (bit % 8)
            data = bytes(buf)
        out.append(data)
    return out


def oracle(data: bytes, *, k: int, last_seq: int, last_data) -> str:
    """What the link's rules say of ``data`` at board tick k: 'duplicate', 'accept' or 'refuse'."""
    if last_data is not None and data == last_data:
        return "duplicate"
    fingerprint = servo_command_t._get_packed_fingerprint()
    if len(data) < 36 or data[:8] != fingerprint:
        return "refuse"
    _, seq, nonce, m = struct.unpack(">qqqi", data[8:36])
    if m < 0 or len(data) != 36 + 9 * m:
        return "refuse"
    torque = struct.unpack(f">{m}d", data[36 : 36 + 8 * m])
    brake = struct.unpack(f">{m}b", data[36 + 8 * m :])
    if nonce != NONCE or m != N or not all(math.isfinite(x) for x in torque) or not set(brake) <= {0, 1}:
        return "refuse"
    safe_resend = seq == last_seq and all(b == 1 for b in brake) and not any(torque)
    return "accept" if seq == k == last_seq + 1 or safe_resend else "refuse"


def test_fuzzed_commands_are_refused_exactly_when_the_rules_say_so():
    k = 5
    rng = np.random.default_rng(1)
    last = _valid(k - 1, rng).encode()
    messages = [*fuzz_messages(k, seed=2), last]
    verdicts = {"accept": 0, "duplicate": 0, "refuse": 0}
    reasons = dict.fromkeys(COMMAND_REFUSALS, 0)
    for i, data in enumerate(messages):
        want = oracle(data, k=k, last_seq=k - 1, last_data=last)
        if i < COUNT and i % 4 != 3:  # random bytes, cut or padded encodings, field mutants: all foreign or malformed
            assert want == "refuse"
        c = check_command(data, nonce=NONCE, num_joints=N, tick=k, last_seq=k - 1, last_data=last, lockstep=True)
        got = {CMD_ACCEPT: "accept", CMD_DUPLICATE: "duplicate", CMD_REFUSE: "refuse"}[c.verdict]
        assert got == want, (data, c)
        verdicts[got] += 1
        if got == "refuse":
            assert c.reason in COMMAND_REFUSALS and c.detail
            reasons[c.reason] += 1
    # the admitted ones are bit flips inside a utime, a torque or a brake flag's low bit of a valid command
    assert len(messages) > 10_000 and verdicts["refuse"] > 0.85 * len(messages) and verdicts["accept"] < COUNT // 4
    assert verdicts["duplicate"] == 1
    assert all(reasons[r] > 100 for r in COMMAND_REFUSALS), reasons  # every rule got exercised
    print(f"fuzz: {len(messages)} messages, verdicts {verdicts}, refused per reason {reasons}")


def test_the_real_time_rule_refuses_replays_and_the_future():
    ok = make_command(0.35, 7, np.zeros(N), np.zeros(N), NONCE).encode()
    kw = dict(nonce=NONCE, num_joints=N, tick=6, last_data=None, lockstep=False)
    assert check_command(ok, last_seq=4, **kw).verdict == CMD_ACCEPT  # a lost command (seq 5) is no fault
    assert check_command(ok, last_seq=7, **kw).reason == "sequence"  # a replay
    assert check_command(ok, last_seq=8, **kw).reason == "sequence"  # going back
    assert check_command(ok, **{**kw, "tick": 5}, last_seq=4).reason == "sequence"  # two ticks ahead of the board
    assert check_command(ok, **{**kw, "tick": 5}, last_seq=4, ahead=2).verdict == CMD_ACCEPT  # allowed: lagging board
    far = make_command(0.35, 10**15, np.zeros(N), np.zeros(N), NONCE).encode()
    assert check_command(far, **kw, last_seq=4, ahead=realtime_lead(LinkLimits(3, 0.1), T)).reason == "sequence"
    assert realtime_lead(LinkLimits(3, 0.1), T) == 6


@pytest.fixture(scope="module")
def board_on_the_bus():
    s = load_scenario(overrides=["duration: 1.0", "faults: []", "lcm_url: 'memq://'"])
    lcm = DrakeLcm("memq://")
    board = ServoBoard(s, lcm, nonce=NONCE)
    board.start()
    return s, lcm, board


def test_the_plant_never_moves_on_a_fuzzed_command(board_on_the_bus):
    """All the fuzzed messages a board at tick 0 must refuse, through the bus: each counted, none applied,
    and the true joints held (beyond the brakes' creep) over 0.5 s of simulation."""
    s, lcm, board = board_on_the_bus
    bad = [d for d in fuzz_messages(0, seed=3) if oracle(d, k=0, last_seq=-1, last_data=None) == "refuse"]
    assert len(bad) > 10_000
    q0 = board._true_q()
    for i in range(0, len(bad), 500):
        for data in bad[i : i + 500]:
            lcm.Publish(s.link.command_channel, data)
        while lcm.HandleSubscriptions(0) > 0:
            pass
    assert board.poll()  # the run ends on the first
    b = board.summary
    assert sum(b["commands_refused"].values()) == len(bad) and b["commands_received"] == 0
    assert b["completed"] is False and b["link_fault"] is not None and b["ticks"] == 0
    dec = board.diagram.GetSubsystemByName("command_decoder")
    ctx = dec.GetMyContextFromRoot(board.context)
    assert dec.GetInputPort("servo_command").Eval(ctx).num_joints == 0  # nothing reached the decoder
    assert not dec.GetOutputPort("joint_torque_commanded").Eval(ctx).any()
    assert dec.GetOutputPort("joint_brake_commanded").Eval(ctx).all()
    board.simulator.AdvanceTo(0.5)
    assert np.abs(board._true_q() - q0).max() < CREEP
