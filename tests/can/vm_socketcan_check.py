"""Run inside the micro-VM (real SocketCAN vcan0) by test_can_socketcan_vm.py.

Opens vcan0 through canbus.bus.open_bus, sends one lockstep cycle of codec frames from
one socket to another, checks they decode, and checks the one-line errors for a
missing vcan, a missing adapter (can0) and a down interface. Prints CHECK lines; exit status 0 when all pass."""
from __future__ import annotations

import subprocess
import sys

from tools.bench_codec import typical_values
from canbus.bus import BusOpenError, open_bus
from dbc.codec import Codec


def main() -> int:
    failures = []
    tx_codec, rx_codec = Codec(), Codec()
    with open_bus("socketcan", "vcan0") as tx, open_bus("socketcan", "vcan0") as rx:
        sent = [tx_codec.encode(name, values)
                for name, values in typical_values(tx_codec).items()]
        for msg in sent:
            tx.send(msg)
        for msg in sent:
            got = rx.recv(5.0)
            res = rx_codec.decode(got, 0.0) if got is not None else None
            if res is None or not res.ok or got.arbitration_id != msg.arbitration_id:
                failures.append(f"frame {msg.arbitration_id:#x}: {res}")
    print(f"CHECK frames {len(sent)} sent, decoded ok: {not failures}")
    try:
        open_bus("socketcan", "vcan9")
        failures.append("vcan9 opened")
    except BusOpenError as exc:
        print(f"CHECK missing: {exc}")
        if "ip link add dev vcan9 type vcan" not in str(exc):
            failures.append(f"missing-device message: {exc}")
    try:
        open_bus("socketcan", "can0")
        failures.append("can0 opened")
    except BusOpenError as exc:
        print(f"CHECK missing adapter: {exc}")
        if "is the adapter plugged in" not in str(exc):
            failures.append(f"missing-adapter message: {exc}")
    subprocess.run(["ip", "link", "set", "down", "vcan0"], check=True)
    try:
        open_bus("socketcan", "vcan0").shutdown()
        failures.append("down vcan0 opened")
    except BusOpenError as exc:
        print(f"CHECK down: {exc}")
        if "ip link set up vcan0" not in str(exc):
            failures.append(f"down message: {exc}")
    finally:
        subprocess.run(["ip", "link", "set", "up", "vcan0"], check=True)
    for f in failures:
        print(f"FAIL {f}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
