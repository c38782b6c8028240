"""The ``link_status`` record the supervisor reads on hardware runs (written by the LCM hardware station,
coopft_drake/hardware/link.py): defined here, with its consumer, so the supervisor needs nothing from the
hardware layer above it."""

from pydrake.common.containers import namedview

LinkStatus = namedview("LinkStatus", ["code", "fault_time", "missed", "age", "last_seq", "bad_seq"])
"""``link_status`` vector: [fault code (coopft_drake.hardware.link LINK_*, 0 = ok), fault time (NaN if
none), consecutive missed ticks, age of the newest accepted status [s], last accepted sequence number (-1
before any), sequence number of the status that caused the fault (-1 if none)]."""

LINK_STATUS_SIZE = len(LinkStatus.get_fields())
