"""An slcan (Lawicel) CAN adapter on a pseudo-terminal, bridged to another python-can bus.

For trying and testing the real-adapter path without hardware: python-can's ``slcan``
interface opens the pty as it would a CANable's ``/dev/ttyACM0``; this end answers
like the adapter's firmware and carries the frames to and from a peer bus (the
loopback hub, a python-can virtual channel, ...)::

    python -m hil hub --port 54701                                      # terminal 0
    python -m tools.slcan_pty --interface remote --channel ws://127.0.0.1:54701/
    # prints: slcan adapter on /dev/pts/N ...; then, in another terminal:
    python -m tcu --interface slcan --channel /dev/pts/N

What it speaks (the subset python-can uses, as a CANable/Lawicel adapter answers):
``O`` / ``L`` open (normal / listen only), ``C`` close, ``Sn`` bit rate (S0 10k .. S8
1M), ``sXXYY`` BTR registers, ``Yn`` FD data rate, ``V``/``v``/``N`` version and
serial number, ``F`` status flags; ``tIIILDD..`` / ``TIIIIIIIILDD..`` (and ``r``/``R``
remote frames) send a frame, answered ``z``/``Z``. Every command ends in CR; a good
answer ends in CR, a refused one is BEL. Frames from the peer go out as ``t``/``T``
lines while the channel is open. CAN FD frames are not bridged.
"""
from __future__ import annotations

import os
import select
import sys
import threading
import tty
from collections import Counter
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

import can  # noqa: E402

OK = b"\r"
ERROR = b"\a"
# Lawicel bit rate codes (python-can's slcanBus._BITRATES, the firmware's table)
BITRATES = {"S0": 10_000, "S1": 20_000, "S2": 50_000, "S3": 100_000, "S4": 125_000,
            "S5": 250_000, "S6": 500_000, "S7": 750_000, "S8": 1_000_000, "S9": 83_300}


def frame_line(msg: can.Message) -> bytes:
    """The slcan line of a classic frame: t/T (data) or r/R (remote), id, dlc, data, CR."""
    if msg.is_extended_id:
        head = ("R" if msg.is_remote_frame else "T") + f"{msg.arbitration_id:08X}"
    else:
        head = ("r" if msg.is_remote_frame else "t") + f"{msg.arbitration_id:03X}"
    data = "" if msg.is_remote_frame else bytes(msg.data).hex().upper()
    return (head + f"{msg.dlc:d}" + data).encode() + OK


def parse_frame(line: str) -> can.Message:
    """A ``t``/``T``/``r``/``R`` command as a python-can message (ValueError if malformed)."""
    kind = line[0]
    extended = kind in "TR"
    n_id = 8 if extended else 3
    can_id = int(line[1:1 + n_id], 16)
    dlc = int(line[1 + n_id], 16)
    if not 0 <= dlc <= 8:
        raise ValueError(f"dlc {dlc}")
    remote = kind in "rR"
    hexdata = line[2 + n_id:]
    if remote:
        data = b""
    else:
        if len(hexdata) != 2 * dlc:
            raise ValueError(f"{len(hexdata) // 2} data bytes for dlc {dlc}")
        data = bytes.fromhex(hexdata)
    if can_id > (0x1FFFFFFF if extended else 0x7FF):
        raise ValueError(f"identifier {can_id:X}")
    return can.Message(arbitration_id=can_id, is_extended_id=extended, is_remote_frame=remote,
                       dlc=dlc, data=data)


class SlcanPty:
    """One emulated slcan adapter: a pty whose far end python-can opens, bridged to ``peer``.

    ``path`` is the device name to give python-can (``--channel``). ``counts`` counts
    what happened (``to_peer``, ``from_peer``, ``refused``, ``dropped_closed`` and each
    command letter); ``bitrate`` is the last rate set with ``Sn`` (None before), ``open``
    whether the channel is open. Use as a context manager, or ``start()``/``close()``.
    """

    def __init__(self, peer: can.BusABC):
        self.peer = peer
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)           # no echo, no CR->NL: the bytes as a serial port
        self.path = os.ttyname(self._slave)
        self.bitrate: int | None = None
        self.open = False
        self.listen_only = False
        self.counts: Counter[str] = Counter()
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._from_host, name="slcan-host", daemon=True),
                         threading.Thread(target=self._from_peer, name="slcan-peer", daemon=True)]

    # -- life cycle
    def start(self) -> "SlcanPty":
        for t in self._threads:
            t.start()
        return self

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:               # both poll the stop flag every 50 ms
            if t.is_alive():
                t.join(timeout=2.0)
        for fd in (self._slave, self._master):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> "SlcanPty":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the two directions
    def _write(self, data: bytes) -> None:
        with self._write_lock:
            try:
                os.write(self._master, data)
            except OSError:
                self._stop.set()

    def _from_host(self) -> None:
        buf = b""
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.05)
                if not ready:
                    continue
                chunk = os.read(self._master, 4096)
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            while b"\r" in buf:
                line, buf = buf.split(b"\r", 1)
                self._write(self.command(line.decode("ascii", "replace")))

    def _from_peer(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.peer.recv(0.05)
            except Exception:                 # noqa: BLE001 - the peer bus is gone: stop
                self._stop.set()
                return
            if msg is None or msg.is_error_frame or msg.is_fd:
                continue
            if self.open:
                self._write(frame_line(msg))
                self.counts["from_peer"] += 1
            else:
                self.counts["dropped_closed"] += 1

    # -- the firmware
    def command(self, line: str) -> bytes:
        """The adapter's answer to one command line (without its CR)."""
        if not line:
            return OK
        c = line[0]
        self.counts[c] += 1
        if c in "tTrR":
            if not self.open or self.listen_only:
                self.counts["refused"] += 1
                return ERROR
            try:
                msg = parse_frame(line)
            except (ValueError, IndexError):
                self.counts["refused"] += 1
                return ERROR
            try:
                self.peer.send(msg)
            except can.CanError:
                self.counts["refused"] += 1
                return ERROR
            self.counts["to_peer"] += 1
            return (b"Z" if c in "TR" else b"z") + OK
        if c in "OL":
            if self.open:
                return ERROR                   # already open: the firmware refuses
            self.open, self.listen_only = True, c == "L"
            return OK
        if c == "C":
            self.open = False
            return OK
        if c == "S":
            if self.open or line[:2] not in BITRATES:
                return ERROR
            self.bitrate = BITRATES[line[:2]]
            return OK
        if c in "sY":                          # BTR registers / FD data rate: accepted
            return ERROR if self.open else OK
        if c in "Vv":
            return b"V1013" + OK
        if c == "N":
            return b"NA123" + OK
        if c == "F":
            return b"F00" + OK
        return ERROR


def main(argv=None) -> int:
    from canbus import cli
    from canbus.bus import BusOpenError, open_bus_from_args
    ap = cli.ArgumentParser(prog="python -m tools.slcan_pty",
                            description="An emulated slcan CAN adapter on a pty, bridged to "
                                        "another bus (default: python-can's configuration)")
    cli.add_bus_arguments(ap)
    args = ap.parse_args(argv)
    try:
        peer = open_bus_from_args(args)
    except BusOpenError as e:
        print(f"slcan_pty: {e}", file=sys.stderr)
        return 3
    with SlcanPty(peer) as adapter:
        print(f"slcan adapter on {adapter.path}, bridged to {peer.channel_info}; "
              f"open it with --interface slcan --channel {adapter.path} (Ctrl-C ends)", flush=True)
        try:
            while not adapter._stop.wait(1.0):
                pass
        except KeyboardInterrupt:
            pass
        print(f"slcan_pty: {dict(adapter.counts)}", flush=True)
    peer.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
