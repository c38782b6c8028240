"""Link checks (pure) and the link's scenario fields."""

import subprocess
import sys

import numpy as np
import pytest

from coopft_drake.hardware.link import (
    LINK_LATE,
    LINK_MALFORMED,
    LINK_MISSING,
    LINK_NONFINITE,
    LINK_OK,
    LINK_OUT_OF_ORDER,
    LinkLimits,
    check_status,
    describe_link_fault,
)
from coopft_drake.scenario import ScenarioError, load_scenario

LIMITS = LinkLimits(max_missed_periods=3, max_status_age=0.1)


def check(last_seq, missed, now, seq, t, *, received=True, well_formed=True, finite=True, decodable=True):
    return check_status(
        last_seq,
        missed,
        now,
        received=received,
        seq=seq,
        sample_time=t,
        well_formed=well_formed,
        finite=finite,
        limits=LIMITS,
        decodable=decodable,
    )


def test_a_new_timely_status_is_accepted_and_resets_the_missed_count():
    c = check(4, 2, 0.25, 5, 0.25)
    assert (c.code, c.last_seq, c.missed, c.accept) == (LINK_OK, 5, 0, True)
    assert check(4, 0, 0.30, 9, 0.30).accept  # a gap in seq (lost messages) is fine


def test_missing_after_more_than_max_missed_periods():
    missed, codes = 0, []
    for k in range(5):  # the same status (seq 4) at five ticks: no new one
        c = check(4, missed, 0.2 + 0.05 * k, 4, 0.2)
        missed, codes = c.missed, [*codes, c.code]
        assert not c.accept
    assert codes == [LINK_OK, LINK_OK, LINK_OK, LINK_MISSING, LINK_MISSING]
    assert check(-1, 3, 0.2, 0, 0.0, received=False).code == LINK_MISSING  # nothing ever received


def test_late_out_of_order_nonfinite_malformed():
    assert check(4, 0, 0.40, 5, 0.25).code == LINK_LATE  # sampled 0.15 s before the tick
    assert check(4, 0, 0.40, 5, 0.30).code == LINK_OK  # 0.1 s: at the limit
    assert check(4, 0, 0.25, 2, 0.10).code == LINK_OUT_OF_ORDER
    assert check(4, 0, 0.25, 5, 0.25, finite=False).code == LINK_NONFINITE
    assert check(4, 0, 0.25, 5, 0.25, well_formed=False).code == LINK_MALFORMED
    for c in (check(4, 0, 0.40, 5, 0.25), check(4, 0, 0.25, 2, 0.1), check(4, 0, 0.25, 5, 0.25, finite=False)):
        assert not c.accept and c.last_seq == 4


def test_undecodable_bytes_are_malformed_whatever_their_seq():
    """The subscriber's stand-in for undecodable bytes has seq -1: not 'no new status' (before any status)
    nor 'out of order' (after one), but malformed."""
    for last_seq in (-1, 4):
        c = check(last_seq, 0, 0.25, -1, 0.0, well_formed=False, decodable=False)
        assert (c.code, c.accept, c.last_seq) == (LINK_MALFORMED, False, last_seq)
    assert "does not decode" in describe_link_fault(np.array([LINK_MALFORMED, 0.25, 0, np.nan, 4, -1]), LIMITS)


@pytest.mark.parametrize(
    "code, words",
    [
        (LINK_MISSING, "no new status for 4 control periods"),
        (LINK_LATE, "sampled 0.150 s before"),
        (LINK_OUT_OF_ORDER, "arrived after seq 4"),
        (LINK_NONFINITE, "non-finite"),
        (LINK_MALFORMED, "sizes"),
    ],
)
def test_fault_descriptions(code, words):
    assert words in describe_link_fault(np.array([code, 0.4, 4, 0.15, 4, 2]), LIMITS)


@pytest.mark.parametrize(
    "text, field",
    [
        ("lcm_url: 'udpm://10.1.2.3:7667?ttl=0'", "lcm_url"),
        ("lcm_url: 'tcpq://localhost:7700'", "lcm_url"),
        ("lcm_url: 'udpm://239.255.76.67:99999'", "lcm_url"),
        ("lcm_url: 'udpm://239.255.76.67:7667?ttl=0&color=red'", "lcm_url"),
        ("hardware: yes please", "hardware"),
        ("{hardware: true, link: {speed: 3}}", "link.speed"),
        ("{hardware: true, link: {mode: fast}}", "link.mode"),
        ("link: {status_channel: COOPFT_SERVO_COMMAND}", "link.status_channel"),
        ("link: {max_missed_periods: -1}", "link.max_missed_periods"),
        ("link: {status_timeout: 0}", "link.status_timeout"),
        ("link: {faults: [{kind: slow}]}", "link.faults[0].kind"),
    ],
)
def test_bad_link_fields_name_the_field(text, field):
    with pytest.raises(ScenarioError) as e:
        load_scenario(overrides=[text])
    assert e.value.field == field


def test_good_urls():
    for url in ("udpm://239.255.76.67:7667?ttl=0", "udpm://224.0.0.251:7667", "memq://"):
        assert load_scenario(overrides=[f"{{hardware: true, lcm_url: '{url}'}}"]).lcm_url == url


def test_servo_cli_bad_url_exits_2():
    r = subprocess.run(
        [sys.executable, "-m", "coopft_drake", "servo", "--lcm-url", "udpm://127.0.0.1:7667"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "lcm_url" in lines[0]
