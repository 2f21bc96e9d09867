"""XCP on CAN (ASAM MCD-1 XCP 1.x): the bus facts, in one place.

The TCU's measurement and calibration slave (``tcu/xcp``, ``docs/xcp.md``) talks on two
standard 11-bit identifiers, outside the DBC and outside the E2E contract (XCP has its
own framing and the master times out and retries; no CRC, no alive counter):

=======  =========  ====================================================================
id       direction  what
=======  =========  ====================================================================
0x7F0    master->TCU  CRO: commands (CMD), 1..8 bytes, first byte the command code
0x7F1    TCU->master  DTO: responses (0xFF), errors (0xFE), events (0xFD), DAQ (PID < 0xFC)
=======  =========  ====================================================================

Why these: above every frame of ``dbc/aclamt.dbc`` (0x010..0x200), so an XCP frame
loses arbitration to every control frame and can delay one by at most one frame time
(non-preemptive blocking, 270 us at 500 kbit/s); clear of the OBD/UDS diagnostic range
0x7DF, 0x7E0..0x7EF (the TCU's UDS ids 0x7E1/0x7E9, functional 0x7DF). ``dbc.contract``
refuses a DBC that gives one of these ids to a message.
"""
from __future__ import annotations

CRO_ID = 0x7F0
"""Master -> slave: Command Receive Object (commands)."""
DTO_ID = 0x7F1
"""Slave -> master: Data Transmission Object (responses, errors, events, DAQ)."""
CAN_IDS = (CRO_ID, DTO_ID)
MAX_CTO = 8
"""Largest command / response packet: one classic CAN frame."""
MAX_DTO = 8
"""Largest DAQ packet: one classic CAN frame."""
BITRATE = 500_000
"""The bench's nominal bit rate (docs/can.md); in the A2L's XCP_ON_CAN BAUDRATE."""

RESERVED_IDS = {i: "XCP (dbc/xcp.py)" for i in CAN_IDS}
"""Identifiers no DBC message may take (``dbc.contract.problems``), and who owns them."""


def is_xcp(arbitration_id: int, is_extended_id: bool = False) -> bool:
    """True for a frame on one of the two XCP identifiers."""
    return not is_extended_id and arbitration_id in CAN_IDS
