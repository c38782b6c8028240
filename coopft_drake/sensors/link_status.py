"""The ``link_status`` record of the LCM hardware station's readings (written by
coopft_drake/hardware/link.py): defined with the sensors, below its readers, so the FDI (which tests
only readings that are new) and the supervisor (which brakes on a link fault) need nothing from the
hardware layer above them."""

from pydrake.common.containers import namedview

LinkStatus = namedview("LinkStatus", ["code", "fault_time", "missed", "age", "last_seq", "bad_seq"])
"""``link_status`` vector: [fault code (coopft_drake.hardware.link LINK_*, 0 = ok), fault time (NaN if
none), consecutive missed ticks, age of the newest accepted status [s], last accepted sequence number (-1
before any), sequence number of the status that caused the fault (-1 if none)]."""

LINK_STATUS_SIZE = len(LinkStatus.get_fields())


def readings_fresh(link_status) -> bool:
    """The readings of this tick are a new status (no link fault, no tick missed): not the last one held."""
    s = LinkStatus(link_status)
    return float(s.code) == 0.0 and float(s.missed) == 0.0
