"""SocketCAN smoke workload: DBC frames with valid E2E protection, sent and read back.

Inside the micro-VM (or on any Linux with vcan0)::

    python tools/vm_smoke.py run --out OUT [--frames 200] [--interface socketcan --channel vcan0]

opens two python-can buses on the channel, sends ``--frames`` frames cycling over
the messages of dbc/aclamt.dbc (signals from a seeded random generator, alive
counter in the low nibble of byte 1, AUTOSAR E2E profile 2 CRC with the message's
E2EDataID in byte 0), receives each on the second bus and compares. It writes

- ``OUT/smoke-trace.log``: what was received, in ``candump -L`` format (the
  workload's own trace, to compare with the real candump's log),
- ``OUT/smoke-result.json``: counts, import time, elapsed time, frames/s.

On the host, after ``python -m hil vm-run --out OUT`` (whose default workload this is)::

    python tools/vm_smoke.py verify OUT

checks that OUT/candump.log (written by the real candump) parses, decodes with the
DBC, has valid CRCs and continuous counters, and matches the trace frame by frame.
"""
from __future__ import annotations

import json
import os
import random
import sys
import time
from pathlib import Path

T_START = time.perf_counter()
REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))
DBC_FILE = REPO_ROOT / "dbc" / "aclamt.dbc"


def _raw_range(sig) -> tuple[int, int]:
    bits_max = (1 << sig.length) - 1
    lo, hi = (-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1) if sig.is_signed else (0, bits_max)
    scale = sig.scale or 1
    if sig.minimum is not None:
        lo = max(lo, int(-(-(sig.minimum - sig.offset) // scale)))  # ceil
    if sig.maximum is not None:
        hi = min(hi, int((sig.maximum - sig.offset) // scale))
    return lo, max(lo, hi)


def make_frames(db, n: int, seed: int = 6):
    """n (arbitration_id, data) pairs cycling over the DBC's messages, E2E protected."""
    from cantools.autosar.end_to_end import compute_profile2_crc

    rng = random.Random(seed)
    messages = sorted(db.messages, key=lambda m: m.frame_id)
    counters = {m.frame_id: 0 for m in messages}
    frames = []
    for i in range(n):
        msg = messages[i % len(messages)]
        raw = {}
        for sig in msg.signals:
            if sig.name == "CRC":
                raw[sig.name] = 0
            elif sig.name == "Counter":
                raw[sig.name] = counters[msg.frame_id]
            else:
                lo, hi = _raw_range(sig)
                raw[sig.name] = rng.randint(lo, hi)
        data = bytearray(msg.encode(raw, scaling=False, strict=False))
        data[1] = (data[1] & 0xF0) | counters[msg.frame_id]
        attr = msg.dbc.attributes.get("E2EDataID") if msg.dbc else None
        if attr is not None:
            data[0] = compute_profile2_crc(bytes(data), int(attr.value))
        counters[msg.frame_id] = (counters[msg.frame_id] + 1) % 16
        frames.append((msg.frame_id, bytes(data)))
    return frames


def run(out: Path, frames: int, interface: str, channel: str, timeout: float) -> int:
    t_imp = time.perf_counter()
    import can
    import cantools
    import_s = time.perf_counter() - t_imp

    out.mkdir(parents=True, exist_ok=True)
    db = cantools.database.load_file(str(DBC_FILE))
    todo = make_frames(db, frames)
    rx = can.Bus(interface=interface, channel=channel)
    tx = can.Bus(interface=interface, channel=channel)
    received = []
    errors = []
    sent = 0
    try:
        # drain anything already queued
        while rx.recv(timeout=0) is not None:
            pass
        t0 = time.perf_counter()
        for i, (can_id, data) in enumerate(todo):
            tx.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
            sent += 1
            m = rx.recv(timeout=timeout)
            if m is None:
                errors.append(f"frame {i}: nothing received within {timeout} s")
                break
            received.append(m)
            if m.arbitration_id != can_id or bytes(m.data) != data:
                errors.append(f"frame {i}: sent {can_id:X}#{data.hex()} got "
                              f"{m.arbitration_id:X}#{bytes(m.data).hex()}")
        elapsed = time.perf_counter() - t0
    finally:
        tx.shutdown()
        rx.shutdown()

    with open(out / "smoke-trace.log", "w") as f:
        for m in received:
            f.write(f"({m.timestamp:.6f}) {channel} {m.arbitration_id:03X}#{bytes(m.data).hex().upper()}\n")
    result = {
        "interface": interface, "channel": channel, "in_vm": os.environ.get("ACLAMT_IN_VM") == "1",
        "frames_sent": sent,
        "frames_wanted": len(todo), "frames_received": len(received),
        "errors": errors[:20], "import_s": round(import_s, 3),
        "startup_s": round(t0 - T_START, 3),
        "elapsed_s": round(elapsed, 4),
        "frames_per_s": round(len(received) / elapsed, 1) if elapsed > 0 else None,
    }
    (out / "smoke-result.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"vm_smoke: {len(received)}/{len(todo)} frames on {interface}:{channel} in "
          f"{elapsed:.3f} s ({result['frames_per_s']} frames/s); imports {import_s:.2f} s; "
          f"{len(errors)} errors")
    for e in errors[:5]:
        print("vm_smoke: " + e)
    return 0 if not errors and len(received) == len(todo) else 1


def verify(out: Path, bus_log: str = "candump.log") -> list[str]:
    """Problems with OUT/candump.log against the DBC and OUT/smoke-trace.log (empty: good)."""
    import cantools
    from hil.vm import check_bus_log, compare_frames, read_candump_log

    errors = []
    try:
        bus = read_candump_log(out / bus_log)
        trace = read_candump_log(out / "smoke-trace.log")
    except (OSError, ValueError) as e:
        return [str(e)]
    result = json.loads((out / "smoke-result.json").read_text())
    if not bus:
        errors.append(f"{bus_log} is empty")
    if len(bus) != result["frames_sent"] or result["frames_sent"] != result["frames_wanted"]:
        errors.append(f"{bus_log} has {len(bus)} frames; the workload sent {result['frames_sent']} "
                      f"of {result['frames_wanted']}")
    db = cantools.database.load_file(str(DBC_FILE))
    errors += check_bus_log(bus, db)
    errors += compare_frames(bus, trace)
    return errors


def main(argv=None) -> int:
    from canbus import cli
    ap = cli.ArgumentParser(prog="python -m tools.vm_smoke", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", metavar="run|verify")
    r = sub.add_parser("run", help="send and receive DBC frames on a CAN channel")
    r.add_argument("--out", required=True, help="folder for smoke-result.json and the frames sent")
    r.add_argument("--frames", type=cli.positive_int, default=200, help="frames to send and read back (default 200)")
    r.add_argument("--interface", default=os.environ.get("CAN_INTERFACE", "socketcan"),
                   help="python-can interface (default $CAN_INTERFACE, else socketcan)")
    r.add_argument("--channel", default=os.environ.get("CAN_CHANNEL", "vcan0"),
                   help="python-can channel (default $CAN_CHANNEL, else vcan0)")
    r.add_argument("--timeout", type=cli.positive_float, default=5.0, help="receive timeout per frame [s]")
    v = sub.add_parser("verify", help="check OUT/candump.log against the DBC and the trace")
    v.add_argument("out", help="the folder a run wrote (with the bus log)")
    v.add_argument("--bus-log", default="candump.log", help="the candump -L log in OUT (default candump.log)")
    args = ap.parse_args(argv)
    ap.require_verb(args, "cmd")
    if args.cmd == "run":
        return run(Path(args.out), args.frames, args.interface, args.channel, args.timeout)
    errors = verify(Path(args.out), args.bus_log)
    for e in errors:
        print("verify: " + e)
    print("verify: OK" if not errors else f"verify: {len(errors)} problem(s)")
    return 0 if not errors else 1


if __name__ == "__main__":
    sys.exit(main())
