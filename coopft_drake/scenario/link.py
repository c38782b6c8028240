"""The LCM link between the controller side and the servo board: its config, the faults the board
injects into it, and the LCM URL check."""

import re
import typing
from dataclasses import dataclass, field

from coopft_drake.scenario.checks import ScenarioError, allowed_values, check_choices, choice, finite, integer_in, join
from coopft_drake.scenario.faults import check_onset_clear

LCM_URL_FORMS = "udpm://GROUP:PORT?ttl=0 with a multicast GROUP (224.0.0.0-239.255.255.255), memq://"


def check_lcm_url(url) -> None:
    """Raises ScenarioError naming ``lcm_url`` unless it is a UDP-multicast or memq LCM URL."""
    if not isinstance(url, str):
        raise ScenarioError("lcm_url", f"must be a string, got {url!r}", LCM_URL_FORMS)
    if url == "memq://" or re.fullmatch(r"memq://[A-Za-z0-9_.-]*", url):
        return
    m = re.fullmatch(r"udpm://(\d{1,3})\.(\d{1,3})\.(\d{1,3})\.(\d{1,3}):(\d{1,5})(\?[A-Za-z0-9_=&.]*)?", url)
    if m is None:
        raise ScenarioError("lcm_url", f"not an LCM URL: {url!r}", LCM_URL_FORMS)
    octets = [int(x) for x in m.groups()[:4]]
    if any(o > 255 for o in octets) or not 224 <= octets[0] <= 239:
        raise ScenarioError("lcm_url", f"{url!r} is not a multicast group address", LCM_URL_FORMS)
    if not 1 <= int(m.group(5)) <= 65535:
        raise ScenarioError("lcm_url", f"port {m.group(5)} out of range", "1..65535")
    for option in (m.group(6) or "?").lstrip("?").split("&"):
        if option and not re.fullmatch(r"(ttl|recv_buf_size)=\d+", option):
            raise ScenarioError("lcm_url", f"unknown option {option!r} in {url!r}", "ttl=N, recv_buf_size=N")


@dataclass
class LinkFaultConfig:
    """A fault of the LCM link itself, injected by the servo board into the statuses it publishes from
    ``onset`` on (``coopft servo``'s scenario only: it tests how the controller side reacts)."""

    kind: str = choice("missing", ("missing", "late", "out_of_order", "nonfinite"), "link fault")
    """missing (not sent), late (held back ``delay`` periods: sent in order, with its old sample time),
    out_of_order (the status of two periods ago is sent again, so its sequence number goes back), nonfinite
    (a NaN joint reading)."""

    onset: float = 1.0
    """Time [s] >= 0 on the board's clock from which the statuses are affected."""

    clear: typing.Optional[float] = None
    """Time [s] the link recovers, > onset; null = never."""

    delay: int = 3
    """late only: periods each status is held back, an integer >= 1 (3 x 0.05 s is older than the default
    max_status_age). No status at all arrives during the first ``delay`` periods, so a controller side
    whose ``link.max_missed_periods`` is below ``delay`` reports ``missing`` before the first late status."""

    def validate(self, path: str, scenario=None) -> None:
        """Raises ScenarioError naming the first bad field under ``path``."""
        check_choices(self, path)
        check_onset_clear(self, path)
        integer_in(join(path, "delay"), self.delay, 1)


LINK_FAULT_KINDS = allowed_values(LinkFaultConfig, "kind")


@dataclass
class LinkConfig:
    """The LCM link between the controller side and the servo board (``hardware: true`` / ``coopft servo``).
    Both processes must agree on the mode, the channels and the control period."""

    mode: str = choice("lockstep", ("lockstep", "realtime"), "mode")
    """lockstep: the board advances one control period per command and the controller waits for each
    status (deterministic: same results as the in-process simulation); realtime: both sides run on the
    wall clock, the board applies a command when it arrives."""

    command_channel: str = "COOPFT_SERVO_COMMAND"
    """LCM channel of servo_command_t (controller side -> board): letters, digits, _ - . /"""

    status_channel: str = "COOPFT_SERVO_STATUS"
    """LCM channel of servo_status_t (board -> controller side): letters, digits, _ - . /, not the
    command channel."""

    max_missed_periods: int = 3
    """Link fault "missing" when no new status arrives for more than this many control periods in a row,
    an integer >= 0 (0.15 s at 20 Hz: about the motion loop's time constant, 1/omega = 0.1 s)."""

    max_status_age: float = 0.1
    """Link fault "late" when a new status was sampled more than this [s] >= 0 before the tick that reads
    it (two periods; lock-step statuses have age 0, real-time ones about the round-trip latency)."""

    status_timeout: float = 0.5
    """Lock-step: wall time [s] > 0 the controller waits for each status before it counts the period as
    missed (the board needs a few ms per period)."""

    command_timeout: float = 5.0
    """Wall time [s] > 0 the board waits for a command before it engages every brake and stops."""

    connect_timeout: float = 30.0
    """Wall time [s] > 0 each side waits for the other's first message (process start-up included)."""

    resend_interval: float = 0.2
    """Wall time [s] > 0 after which a side that got no answer sends its last message again (UDP may
    drop)."""

    faults: list[LinkFaultConfig] = field(default_factory=list)
    """Link faults the board injects (servo side only; the controller side ignores them)."""

    def validate(self, path: str, scenario=None) -> None:
        """Raises ScenarioError naming the first bad field under ``path``."""
        check_choices(self, path)
        for name in ("command_channel", "status_channel"):
            value = getattr(self, name)
            if not value or not all(c.isalnum() or c in "_-./" for c in value):
                raise ScenarioError(join(path, name), f"bad channel name {value!r}", "letters, digits, _ - . /")
        if self.command_channel == self.status_channel:
            raise ScenarioError(join(path, "status_channel"), f"must differ from {join(path, 'command_channel')}")
        integer_in(join(path, "max_missed_periods"), self.max_missed_periods, 0)
        finite(join(path, "max_status_age"), self.max_status_age, nonnegative=True)
        for name in ("status_timeout", "command_timeout", "connect_timeout", "resend_interval"):
            finite(join(path, name), getattr(self, name), positive=True)
        for i, f in enumerate(self.faults):
            f.validate(f"{join(path, 'faults')}[{i}]", scenario)


LINK_MODES = allowed_values(LinkConfig, "mode")
