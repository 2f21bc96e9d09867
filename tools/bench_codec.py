"""Codec cost per frame: ``python -m tools.bench_codec [--frames N] [--hub]``.

Encodes and decodes the frames of one lockstep cycle (every message of the DBC with
mid-range values, ECU_Engine2 included) over and over, and reports microseconds per
frame for each direction: the best of ``--repeat`` batches (the floor, not the load
of whatever else runs on the machine) and the median batch.
``--hub`` also measures the round trip through a fresh loopback hub.
"""
from __future__ import annotations

import sys
import time
from typing import Any

from dbc.codec import Codec
from dbc.protocol import CYCLE_S


def typical_values(codec: Codec) -> dict[str, dict[str, Any]]:
    """Mid-range values of every payload signal of every message."""
    out = {}
    for name, spec in codec.messages.items():
        vals: dict[str, Any] = {}
        for s in spec.signals:
            raw = (s.raw_min + s.raw_max) // 2
            vals[s.name] = s.to_physical(raw)
        out[name] = vals
    return out


def measure(frames: int = 90, repeat: int = 300) -> dict[str, float]:
    """Microseconds per frame for encode and for decode: ``repeat`` batches of
    ``frames`` frames; best batch (the codec's own cost, what a loaded machine's
    time slicing cannot inflate) and median batch."""
    tx, rx = Codec(), Codec()
    cycle = list(typical_values(tx).items())
    per_cycle = len(cycle)
    cycles = max(1, frames // per_cycle)
    n = cycles * per_cycle
    enc, dec = [], []
    now = 0.0
    for _ in range(repeat):
        msgs = []
        t0 = time.perf_counter()
        for _ in range(cycles):
            for name, values in cycle:
                msgs.append(tx.encode(name, values))
        t1 = time.perf_counter()
        for i, msg in enumerate(msgs):
            if i % per_cycle == 0:
                now += CYCLE_S
            res = rx.decode(msg, now)
            if not res.ok:
                raise AssertionError(f"bench frame rejected: {res}")
        t2 = time.perf_counter()
        enc.append((t1 - t0) / n * 1e6)
        dec.append((t2 - t1) / n * 1e6)
    enc.sort()
    dec.sort()
    return {"frames": n, "batches": repeat, "encode_us": enc[0], "decode_us": dec[0],
            "total_us": enc[0] + dec[0], "encode_median_us": enc[len(enc) // 2],
            "decode_median_us": dec[len(dec) // 2]}


def main(argv: list[str] | None = None) -> int:
    from canbus import cli                  # one-line argument errors, as every entry point
    parser = cli.ArgumentParser(prog="python -m tools.bench_codec")
    parser.add_argument("--frames", type=cli.positive_int, default=90, help="frames per batch")
    parser.add_argument("--repeat", type=cli.positive_int, default=300, help="batches")
    parser.add_argument("--hub", action="store_true", help="also time the hub round trip")
    args = parser.parse_args(argv)
    r = measure(args.frames, args.repeat)
    print(f"codec: encode {r['encode_us']:.2f} us/frame, decode {r['decode_us']:.2f} "
          f"us/frame, together {r['total_us']:.2f} us/frame (best of {r['batches']} "
          f"batches of {r['frames']} frames; medians {r['encode_median_us']:.2f} and "
          f"{r['decode_median_us']:.2f} us)")
    cycle_ms = r["total_us"] * 9 / 1000
    print(f"one 10 ms cycle (9 frames, each encoded and decoded once): {cycle_ms:.3f} ms of codec time "
          f"= {10 / cycle_ms:.0f}x real time if nothing else ran")
    if args.hub:
        from canbus.hub import round_trip, start_hub
        hub = start_hub()
        try:
            h = round_trip(hub)
        finally:
            hub.stop()
        print(f"hub round trip: median {h['median_ms']:.3f} ms, p99 {h['p99_ms']:.3f} ms, "
              f"max {h['max_ms']:.3f} ms over {h['n']} frames")
    return 0


if __name__ == "__main__":
    sys.exit(main())
