"""Checks on what the bus carried: a ``candump -L`` log read back and judged against the DBC.

``read_candump_log`` parses the real candump's log (and python-can's canutils logs such
as the HIL runner's trace.log); ``check_bus_log`` checks every frame against the DBC
and its AUTOSAR E2E profile 2 protection (layout in ``dbc/e2e.py``); ``compare_frames``
compares two captures of the same bus.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Sequence

Frame = tuple[float, str, int, bytes]  # (timestamp, channel, arbitration_id, data)

# "(ts) iface ID#DATA", optionally followed by python-can's direction flag (T/R)
_CANDUMP_LINE = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#([0-9A-Fa-f]*)"
                           r"(?:\s+[TR])?$")


def read_candump_log(path: str | Path) -> list[Frame]:
    """Parse a ``candump -L`` log: [(timestamp, channel, arbitration_id, data)].

    Also reads python-can's canutils logs (a trailing T/R direction flag), such as the
    HIL runner's trace.log. Raises ValueError on a line that is not ``(ts) iface ID#DATA``.
    """
    frames = []
    for n, line in enumerate(Path(path).read_text().splitlines(), 1):
        if not line.strip():
            continue
        m = _CANDUMP_LINE.match(line.strip())
        if not m or len(m.group(4)) % 2:
            raise ValueError(f"{path}:{n}: not a candump -L line: {line!r}")
        frames.append((float(m.group(1)), m.group(2), int(m.group(3), 16),
                       bytes.fromhex(m.group(4))))
    return frames


def e2e_data_id(message) -> int | None:
    """The E2EDataID attribute of a cantools DBC message (None when it has none)."""
    from dbc.codec import DATA_ID_ATTRIBUTE

    attrs = getattr(getattr(message, "dbc", None), "attributes", None) or {}
    attr = attrs.get(DATA_ID_ATTRIBUTE)
    return None if attr is None else int(attr.value)


def check_bus_log(frames: Sequence[Frame], db=None, max_errors: int = 20) -> list[str]:
    """Checks on frames read back from the bus (e.g. ``read_candump_log``) against the DBC.

    Every frame must be a DBC message of the right length that decodes; byte 0 must
    be its AUTOSAR E2E profile 2 CRC (data ID from E2EDataID) and the alive counter
    (low nibble of byte 1) must go up by one, modulo 16, per message.  Returns the
    problems found (empty: all good), at most ``max_errors`` of them plus a count.
    The CRC is cantools' reference implementation, not the codec's table.
    """
    import cantools

    from dbc import DBC_PATH
    from dbc.e2e import COUNTER_MODULO, CRC_BYTE, counter_of, crc_profile2_reference

    if db is None:
        db = cantools.database.load_file(str(DBC_PATH))
    errors: list[str] = []
    n_err = 0
    last_counter: dict[int, int] = {}

    def err(msg: str) -> None:
        nonlocal n_err
        n_err += 1
        if len(errors) < max_errors:
            errors.append(msg)

    for i, (_ts, _ch, can_id, data) in enumerate(frames):
        try:
            msg = db.get_message_by_frame_id(can_id)
        except KeyError:
            err(f"frame {i}: id 0x{can_id:X} is not in the DBC")
            continue
        if len(data) != msg.length:
            err(f"frame {i}: {msg.name} has {len(data)} bytes, DBC says {msg.length}")
            continue
        try:
            msg.decode(data, decode_choices=False)
        except Exception as e:  # noqa: BLE001 - any decode failure is a finding
            err(f"frame {i}: {msg.name} does not decode: {e}")
            continue
        did = e2e_data_id(msg)
        if did is not None:
            crc = crc_profile2_reference(bytes(data), did)
            if crc != data[CRC_BYTE]:
                err(f"frame {i}: {msg.name} CRC 0x{data[CRC_BYTE]:02X}, expected 0x{crc:02X}")
            counter = counter_of(data)
            prev = last_counter.get(can_id)
            if prev is not None and counter != (prev + 1) % COUNTER_MODULO:
                err(f"frame {i}: {msg.name} counter {counter} after {prev}")
            last_counter[can_id] = counter
    if n_err > len(errors):
        errors.append(f"... {n_err - len(errors)} more")
    return errors


def compare_frames(got: Sequence[tuple], want: Sequence[tuple], max_errors: int = 10) -> list[str]:
    """Compare two captures of the same bus by (arbitration_id, data), timestamps ignored.

    Every identifier's frames must be the same, in the same order, in both. The
    interleaving of different identifiers is not compared: two receivers on a
    multi-CPU kernel may see frames of different senders in a different order (vcan
    loops each frame back through the sending CPU's backlog; seen here: one HIL_Sync
    behind the TCU's answers to it in candump.log, in order in the runner's trace).
    """
    errors = []
    if len(got) != len(want):
        errors.append(f"{len(got)} frames on the bus, {len(want)} in the trace")

    def by_id(frames):
        out: dict[int, list[bytes]] = {}
        for f in frames:
            out.setdefault(f[2], []).append(bytes(f[3]))
        return out

    a, b = by_id(got), by_id(want)
    for can_id in sorted(set(a) | set(b)):
        xs, ys = a.get(can_id, []), b.get(can_id, [])
        if len(xs) != len(ys):
            errors.append(f"0x{can_id:X}: {len(xs)} frames on the bus, {len(ys)} in the trace")
        for i, (x, y) in enumerate(zip(xs, ys)):
            if x != y:
                errors.append(f"0x{can_id:X} frame {i}: bus {x.hex()} != trace {y.hex()}")
                break
        if len(errors) >= max_errors:
            break
    return errors
