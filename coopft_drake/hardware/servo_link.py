"""The servo board's end of the LCM link (docs/lcm_link.md): which commands it admits, what status it
publishes at each tick (with its pairing nonce and, for tests, the scenario's injected ``link.faults``),
and the stop on a refused command."""

import copy
import secrets
import time

from coopft_drake.hardware.lcmtypes import servo_status_t
from coopft_drake.hardware.link import (
    CMD_ACCEPT,
    CMD_DUPLICATE,
    COMMAND_REFUSALS,
    LinkLimits,
    check_command,
    realtime_lead,
)


def active_link_faults(faults, t: float) -> frozenset:
    """Kinds of the scenario's ``link.faults`` active at board time t."""
    return frozenset(f.kind for f in faults if f.onset - 1e-9 <= t and (f.clear is None or t < f.clear - 1e-9))


def injected_status(k: int, last_sent_seq: int, active: frozenset, delay: int) -> tuple:
    """Which tick's status the board sends at tick k under the active link faults: (tick index or None for
    nothing, corrupt with a NaN reading?). missing: nothing; out_of_order: the status of tick k - 2 again
    (its seq goes back); late: the status of tick k - delay if it is newer than the last one sent (so the
    stream stays in order, with old sample times), else nothing; nonfinite: this tick's, corrupted."""
    if "missing" in active:
        return None, False
    if "out_of_order" in active and k >= 2:
        return k - 2, False
    if "late" in active:
        j = k - int(delay)
        return (j, False) if j >= 0 and j > last_sent_seq else (None, False)
    return k, "nonfinite" in active


def draw_nonce() -> int:
    """A fresh pairing nonce: uniform in [1, 2**63) (an int64 > 0; 0 means "no nonce")."""
    return secrets.randbits(63) or 1


class BoardLinkEnd:
    """The link protocol of :class:`coopft_drake.hardware.servo.ServoBoard`, a base class of it.

    :meth:`_init_link` sets up the link's state and subscribes to ``link.command_channel``; the board
    provides ``scenario``, ``lcm``, ``nonce``, ``context``, ``_n``, ``_T``, ``_k`` (the current tick),
    ``_done``, ``_watchdog``, the command decoder (``_decoder``, its context ``_dec_ctx``), the status
    sampler (``_encoder``), :meth:`trip_watchdog` and :meth:`finish`.
    """

    def _init_link(self, scenario) -> None:
        self._command_seq = -1  # seq of the last command admitted
        self._command_data = None  # its bytes (an exact re-send is no fault)
        self._commands = 0  # commands admitted
        self._duplicates = 0  # exact re-sends of the last one, ignored
        self._refused = dict.fromkeys(COMMAND_REFUSALS, 0)  # refused commands per reason
        self._refusal = None  # the first refusal: (board time, reason, detail)
        limits = LinkLimits(scenario.link.max_missed_periods, scenario.link.max_status_age)
        self._ahead = realtime_lead(limits, self._T)  # real time: how far a command's seq may lead the board
        self._command_wall = None
        self.lcm.Subscribe(scenario.link.command_channel, self._on_command)
        self._sent = {}  # tick -> status message
        self._late_delay = max([f.delay for f in scenario.link.faults if f.kind == "late"], default=1)
        # what a late (tick k - delay) or out_of_order (tick k - 2) fault may send again: any delay is kept
        self._keep = max(2, self._late_delay) + 1
        self._last_sent = None
        self._last_sent_seq = -1

    def _on_command(self, data: bytes) -> None:
        """Admits or refuses one message of the command channel (an LCM handler: never raises). Only an
        admitted command reaches the decoder; the run loop stops on a refusal (:meth:`_stop_if_refused`)."""
        if self._done:
            return
        c = check_command(
            bytes(data),
            nonce=self.nonce,
            num_joints=self._n,
            tick=self._k,
            last_seq=self._command_seq,
            last_data=self._command_data,
            lockstep=self.scenario.link.mode != "realtime",
            ahead=self._ahead,
        )
        if c.verdict == CMD_DUPLICATE:
            self._duplicates += 1
            return
        if c.verdict != CMD_ACCEPT:
            self._refused[c.reason] += 1
            if self._refusal is None:
                self._refusal = (float(self.context.get_time()), c.reason, c.detail)
                # brakes on at once (real time: before the plant's next step), whatever comes next
                self._decoder.trip(self._dec_ctx)
            return
        if self._refusal is not None or self._watchdog is not None:
            return  # braked for good: nothing is applied any more
        self._decoder.GetInputPort("servo_command").FixValue(self._dec_ctx, c.message)
        self._commands += 1
        self._command_seq = int(c.message.seq)
        self._command_data = bytes(data)
        self._command_wall = time.perf_counter()

    def _stamp(self, msg: servo_status_t) -> servo_status_t:
        """``msg`` with the board's nonce and its command-side fault fields (in place)."""
        msg.nonce = self.nonce
        msg.command_fault = 0 if self._refusal is None else 1 + COMMAND_REFUSALS.index(self._refusal[1])
        msg.commands_refused = [int(self._refused[r]) for r in COMMAND_REFUSALS]
        return msg

    def _publish_status(self) -> None:
        k = self._k
        msg = self._encoder.GetOutputPort("servo_status").Eval(self._encoder.GetMyContextFromRoot(self.context))
        self._sent[k] = msg
        self._sent.pop(k - self._keep, None)
        active = active_link_faults(self.scenario.link.faults, self.context.get_time())
        j, corrupt = injected_status(k, self._last_sent_seq, active, self._late_delay)
        if j is None or j not in self._sent:
            self._last_sent = None
            return
        out = self._stamp(copy.deepcopy(self._sent[j]))
        if corrupt:
            out.joint_position = [float("nan"), *list(out.joint_position)[1:]]
        self.lcm.Publish(self.scenario.link.status_channel, out.encode())
        self._last_sent = out
        self._last_sent_seq = max(self._last_sent_seq, int(out.seq))

    def _resend_status(self) -> None:
        if self._last_sent is not None:
            self.lcm.Publish(self.scenario.link.status_channel, self._stamp(self._last_sent).encode())

    def _stop_if_refused(self) -> bool:
        """After a refused command (see :func:`coopft_drake.hardware.link.check_command`): a link fault.
        Every brake is engaged with zero torque (already since the handler), the last status goes out again
        with the fault (``command_fault``, ``commands_refused``: the controller side records it), the run
        ends. ``link_fault.kind`` is ``malformed`` for undecodable bytes, else the refusal reason
        (``reason`` always). True when it stopped the run."""
        if self._refusal is None:
            return False
        t, reason, detail = self._refusal
        kind = "malformed" if reason == "undecodable" else reason
        self._link_fault = {"time": t, "kind": kind, "reason": reason, "detail": detail}
        self.trip_watchdog(f"link fault ({kind}): {detail}")
        for _ in range(3):  # UDP may drop one
            self._resend_status()
        self.finish(f"link fault ({kind}): {detail}")
        return True
