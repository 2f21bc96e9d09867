"""Bus load of a DBC: ``python -m tools.busload [DBC] [--bitrate N] [--limit PCT]``.

Bits per frame with worst-case bit stuffing for classic CAN (Davis, Burns, Bril,
Lukkien 2007, "Controller Area Network (CAN) schedulability analysis: refuted,
revisited and revised", eq. 1):

    bits = g + 8 s + 13 + floor((g + 8 s - 1) / 4)

with s data bytes and g = 34 (11-bit ID) or 54 (29-bit ID) stuffable bits of
overhead; the 13 unstuffed bits are the CRC delimiter, ACK, end of frame and the
3-bit interframe space. An 8-byte standard frame is 135 bits worst case (111 without
stuffing). Load = sum over messages of bits / cycle time, over the bit rate.
``--xcp-daq N`` adds N 8-byte XCP DAQ frames per 10 ms (the TCU's XCP slave, docs/xcp.md).
Exit status 1 if the total is above ``--limit`` (default 35 %), 2 for a DBC that cannot
be read or a wrong argument (one line each).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

DEFAULT_BITRATE = 500_000
DEFAULT_LIMIT_PCT = 35.0


def frame_bits(data_bytes: int, extended: bool = False, stuffing: bool = True) -> int:
    """Bits on the wire of one classic CAN data frame, interframe space included."""
    if not 0 <= data_bytes <= 8:
        raise ValueError("classic CAN carries 0..8 data bytes")
    g = 54 if extended else 34
    bits = g + 8 * data_bytes + 13
    if stuffing:
        bits += (g + 8 * data_bytes - 1) // 4
    return bits


@dataclass(frozen=True)
class MessageLoad:
    name: str
    frame_id: int
    length: int
    cycle_ms: float
    bits: int
    bits_per_s: float
    load_pct: float


def bus_load(dbc_path: str | Path | None = None, bitrate: int = DEFAULT_BITRATE,
             xcp_daq_frames: int = 0) -> tuple[list[MessageLoad], float]:
    """Per-message load and the total [%] of the DBC's cyclic messages; with
    ``xcp_daq_frames`` > 0 also that many 8-byte XCP DAQ frames (``dbc/xcp.py`` DTO id)
    per 10 ms event of the TCU's XCP slave (docs/xcp.md)."""
    import cantools

    from dbc import DBC_PATH
    db = cantools.database.load_file(str(dbc_path or DBC_PATH), strict=True)
    rows = []
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        if not m.cycle_time:
            continue
        bits = frame_bits(m.length, m.is_extended_frame)
        bps = bits * 1000.0 / m.cycle_time
        rows.append(MessageLoad(m.name, m.frame_id, m.length, float(m.cycle_time), bits,
                                bps, 100.0 * bps / bitrate))
    if xcp_daq_frames:
        from dbc import xcp
        from dbc.protocol import CYCLE_MS
        bits = frame_bits(xcp.MAX_DTO) * xcp_daq_frames
        bps = bits * 1000.0 / CYCLE_MS
        rows.append(MessageLoad(f"XCP_DAQ x{xcp_daq_frames}", xcp.DTO_ID, xcp.MAX_DTO, float(CYCLE_MS), bits,
                                bps, 100.0 * bps / bitrate))
    return rows, sum(r.load_pct for r in rows)


def format_table(rows: list[MessageLoad], total: float, bitrate: int) -> str:
    lines = [f"{'ID':>5}  {'message':<22} {'DLC':>3} {'cycle':>7} {'bits':>5} "
             f"{'bit/s':>8} {'load':>7}"]
    for r in rows:
        lines.append(f"{r.frame_id:#5x}  {r.name:<22} {r.length:>3} {r.cycle_ms:>5g}ms "
                     f"{r.bits:>5} {r.bits_per_s:>8.0f} {r.load_pct:>6.2f}%")
    frames = sum(1000.0 / r.cycle_ms * (r.bits // frame_bits(r.length)) for r in rows)
    lines.append(f"total: {len(rows)} messages, {frames:.0f} frames/s, "
                 f"{sum(r.bits_per_s for r in rows):.0f} bit/s = {total:.2f} % of "
                 f"{bitrate / 1000:g} kbit/s (worst-case bit stuffing)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    import cantools

    from canbus import cli
    parser = cli.ArgumentParser(prog="python -m tools.busload",
                                     description="Worst-case CAN bus load of a DBC.")
    parser.add_argument("dbc", nargs="?", default=None,
                        help="DBC file (default: dbc/aclamt.dbc)")
    parser.add_argument("--bitrate", type=cli.positive_int, default=DEFAULT_BITRATE,
                        help=f"bus bit rate [bit/s] (default {DEFAULT_BITRATE})")
    parser.add_argument("--limit", type=cli.nonneg_float, default=DEFAULT_LIMIT_PCT,
                        help="fail (exit 1) above this total load [%%]")
    parser.add_argument("--xcp-daq", type=int,
                        default=0, metavar="N",
                        help="add N XCP DAQ frames (8 bytes) per 10 ms event (docs/xcp.md)")
    args = parser.parse_args(argv)
    if args.xcp_daq < 0:
        parser.error(f"argument --xcp-daq: must be >= 0, got {args.xcp_daq}")
    try:
        rows, total = bus_load(args.dbc, args.bitrate, args.xcp_daq)
    except (OSError, ValueError, cantools.Error) as exc:
        print(f"busload: {args.dbc or 'dbc/aclamt.dbc'}: {cli.one_line(exc)}", file=sys.stderr)
        return 2
    print(format_table(rows, total, args.bitrate))
    if total > args.limit:
        print(f"busload: {total:.2f} % is above the {args.limit:g} % goal", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
