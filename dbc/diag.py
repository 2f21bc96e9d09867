"""The diagnostic frames on the bus: UDS (ISO 14229-1) over ISO-TP (ISO 15765-2), 11-bit
normal addressing. One definition for the TCU's server (tcu/uds), the tester
(tools/diag.py), the contract check (:func:`problems`) and the trace reader.

| frame id | direction | what |
|---|---|---|
| 0x7DF | tester -> all ECUs | functional request (single frames only) |
| 0x7E1 | tester -> TCU | physical request (and the tester's flow control) |
| 0x7E9 | TCU -> tester | response (and the TCU's flow control) |

The frames are not in the DBC and carry no E2E protection (their integrity is ISO-TP's
length and sequence numbers and UDS's own checks); no DBC message may use these ids
(``dbc.contract.problems`` says so). Data length 8, padded with ``PADDING``. Standard
library only.
"""
from __future__ import annotations

from typing import Any

FUNCTIONAL_REQUEST_ID = 0x7DF
TCU_REQUEST_ID = 0x7E1
TCU_RESPONSE_ID = 0x7E9
UDS_IDS = {FUNCTIONAL_REQUEST_ID: "UDS functional request", TCU_REQUEST_ID: "UDS TCU request",
           TCU_RESPONSE_ID: "UDS TCU response"}
"""Every diagnostic frame id, with what it is."""
DIAG_IDS = frozenset(UDS_IDS)

PADDING = 0xCC
"""ISO-TP padding byte of every diagnostic frame (DLC always 8)."""
STMIN_MS = 0
"""Separation time the TCU asks of a tester sending it consecutive frames."""
BLOCKSIZE = 8
"""Consecutive frames per flow control the TCU asks of a tester."""
MAX_PAYLOAD = 4095
"""Largest UDS message (ISO-TP 2016 classic, 12-bit length)."""


def problems(db: Any) -> list[str]:
    """A DBC message whose frame id is a diagnostic one, one phrase each."""
    return [f"{m.name} frame id {m.frame_id:#05x} is reserved for {UDS_IDS[m.frame_id]} (dbc/diag.py)"
            for m in db.messages if m.frame_id in UDS_IDS and not m.is_extended_frame]
