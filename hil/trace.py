"""The bus trace: written in candump -L format, read back and decoded with cantools.

    (1702425600.123456) vcan0 110#A10300A00F000050

In lockstep the time stamps themselves are simulated time (``SimClock``: the run's start
plus the HIL_Sync step x 10 ms), so ``cantools plot`` and ``can.player`` show the true
axis; real-time runs keep the wall clock.

Decoding puts every frame on the simulated time axis of the lockstep protocol: the
sensor frames sent before ``HIL_Sync(k)`` belong to cycle k (t = k x 10 ms); a TCU frame
belongs to the cycle whose counter it echoes (``SyncEcho``, unwrapped from 16 bits).
The same rule holds in real time, where HIL_Sync still counts the plant's cycles.
Diagnostic frames (UDS, dbc/diag.py) are not in the DBC: they are counted (``diag``),
not decoded, and are no undecodable frames.
"""
from __future__ import annotations

import re
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import can
import cantools
import numpy as np

from dbc import DBC_PATH

from dbc.protocol import CYCLE_S  # noqa: E402,F401
SYNC_ID = 0x010
TCU_IDS = (0x0A0, 0x0A8, 0x200)
_LINE = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]{3,8})#([0-9A-Fa-f]*)")
TRACE_LINE = _LINE
"""One candump -L line: (timestamp) interface id#data."""


def load_db():
    return cantools.database.load_file(str(DBC_PATH))


def _echo_fields() -> dict[int, tuple[int, int]]:
    """Frame id -> (start bit, length) of SyncEcho in each TCU frame (dbc.contract)."""
    from dbc.contract import MESSAGES
    from dbc.protocol import SYNC_ECHO_SIGNAL, TCU_FRAMES
    out = {}
    for name in TCU_FRAMES:
        fid, _, _, _, sigs = MESSAGES[name]
        start, length = sigs[SYNC_ECHO_SIGNAL].split("@")[0].split("|")
        out[fid] = (int(start), int(length))
    return out


class SimClock:
    """Lockstep time stamps: every frame at t0 + k x CYCLE_S on the simulated axis, by
    the rule that :func:`decode_trace` decodes with: HIL_Sync(k) at its k, a TCU frame at
    the cycle whose counter it echoes (unwrapped near the latest HIL_Sync), the plant's
    other frames (sensors, sent before their HIL_Sync) at the latest k + 1; a frame
    outside the bus contract (UDS, XCP) at the latest stamp so far; a byte-identical
    repeat (a lockstep retry) keeps the time of the frame it repeats."""

    def __init__(self, t0: float):
        from dbc.contract import MESSAGES
        self.t0 = t0
        self.k = -1                      # the latest HIL_Sync step (INIT / RUN)
        self._echo = _echo_fields()
        self._contract = {m[0] for m in MESSAGES.values()}
        self._last: dict[int, tuple[bytes, float]] = {}
        self._latest = t0

    def stamp(self, msg: can.Message) -> float:
        fid, d = msg.arbitration_id, bytes(msg.data)
        if fid not in self._contract:
            return self._latest
        last = self._last.get(fid)
        if last is not None and last[0] == d:
            return last[1]
        if fid == SYNC_ID and len(d) >= 6:
            k = int.from_bytes(d[2:6], "little")
            if (d[1] >> 6) & 0x3 != 2:   # RunState STOP carries k + 1 and ends nothing
                self.k = k
        elif fid in self._echo and len(d) == 8:
            start, length = self._echo[fid]
            echo = (int.from_bytes(d, "little") >> start) & ((1 << length) - 1)
            base = max(self.k, 0)
            k = base + (((echo - base + 0x8000) & 0xFFFF) - 0x8000)
            if k < 0:
                k = echo
        else:
            k = self.k + 1
        t = self.t0 + k * CYCLE_S
        self._last[fid] = (d, t)
        self._latest = max(self._latest, t)
        return t


class TraceWriter:
    """Every frame to a candump -L file (``canbus.log``'s writer), flushed often enough
    that a crash keeps the trace. ``sim_time`` (lockstep): each frame stamped on the
    simulated axis from the run's start (:class:`SimClock`) instead of the wall clock.
    ``mf4``: the same frames also to an MDF4 bus log (python-can's MF4Writer, asammdf)."""

    def __init__(self, path: str | Path, channel: str = "vcan0", flush_every: int = 200,
                 sim_time: bool = False, mf4: str | Path | None = None, t0: float | None = None):
        import time
        from canbus import log as dbc_log
        self.path = Path(path)
        self.channel = channel
        self._w = dbc_log.open_writer(self.path, channel=channel)
        self._mf4 = None
        if mf4 is not None:
            from can.io.mf4 import MF4Writer
            self._mf4 = MF4Writer(str(mf4))
        # after the MF4 writer: its file starts at or before t0 (a known python-can MF4Writer behaviour, its GitHub #1629:
        # it counts from its own start and clamps anything earlier to it)
        self.clock = SimClock(time.time() if t0 is None else t0) if sim_time else None
        self.n = 0
        self.flush_every = flush_every
        self.lock = threading.Lock()
        self.closed = False

    def write(self, msg: can.Message) -> None:
        with self.lock:
            if self.closed:
                return
            msg.channel = self.channel      # one name per trace, as candump shows it
            if self.clock is not None:
                msg.timestamp = self.clock.stamp(msg)
            self._w.on_message_received(msg)
            if self._mf4 is not None:
                self._mf4.on_message_received(msg)
            self.n += 1
            if self.n % self.flush_every == 0:
                self._flush()

    def _flush(self) -> None:
        f = getattr(self._w, "file", None)
        if f is not None and not f.closed:
            f.flush()

    def flush(self) -> None:
        with self.lock:
            if not self.closed:
                self._flush()

    def close(self) -> None:
        with self.lock:
            if not self.closed:
                self.closed = True
                self._w.stop()
                if self._mf4 is not None:
                    self._mf4.stop()


def restamp(path: str | Path, channel: str = "hub0", sim_time: bool = True,
            mf4: str | Path | None = None) -> int:
    """Rewrite a finished trace (the hub's bus tap stamps frames with its wall clock) as
    :class:`TraceWriter` would have written it: on the simulated axis from its first frame
    with ``sim_time`` (lockstep), and to an MDF4 bus log too with ``mf4``. The frames and
    their order stay; the file is replaced atomically. Returns the frames written."""
    import os
    path = Path(path)
    frames = list(read_frames(path))
    if not frames or (not sim_time and mf4 is None):
        return len(frames)
    tmp = path.with_name(".restamp-" + path.name)        # same suffix: the same log format
    w = TraceWriter(tmp, channel=channel, sim_time=sim_time, mf4=mf4, t0=frames[0][0],
                    flush_every=10 ** 9)
    try:
        for ts, fid, data in frames:
            w.write(can.Message(timestamp=ts, arbitration_id=fid, data=data, is_extended_id=False,
                                is_rx=True))
    finally:
        w.close()
    os.replace(tmp, path)
    return len(frames)


def read_frames(path: str | Path) -> Iterator[tuple[float, int, bytes]]:
    """(wall timestamp, arbitration id, data) per line; malformed lines are skipped
    (a trace cut by a crash may end in half a line)."""
    with open(path, "r", errors="replace") as f:
        for line in f:
            m = _LINE.match(line)
            if not m:
                continue
            try:
                yield float(m.group(1)), int(m.group(3), 16), bytes.fromhex(m.group(4))
            except ValueError:
                continue


@dataclass
class Series:
    """One message's decoded signals on the simulated time axis."""
    t: np.ndarray
    wall: np.ndarray
    values: dict[str, np.ndarray]

    def __getitem__(self, sig: str) -> np.ndarray:
        return self.values[sig]

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class DecodedTrace:
    messages: dict[str, Series] = field(default_factory=dict)
    frames: int = 0
    undecodable: int = 0
    repeats: int = 0
    diag: int = 0                      # UDS frames (dbc/diag.py), not decoded
    sequence: list[tuple[str, tuple]] = field(default_factory=list)
    """(message, decoded signal values in DBC order) per frame, timestamps left out:
    what two lockstep runs must have identical."""

    def get(self, name: str) -> Series | None:
        return self.messages.get(name)


def decode_trace(path: str | Path, db=None, keep_sequence: bool = False,
                 drop_repeats: bool = True) -> DecodedTrace:
    """Decode a trace. ``drop_repeats``: a frame byte-identical to the previous frame of
    its identifier is a lockstep retransmission (genuine consecutive frames differ in the
    alive counter) and is left out, so that a retry never changes a run's decoded view."""
    db = db or load_db()
    last_data: dict[int, bytes] = {}
    rows: dict[str, list] = {}
    walls: dict[str, list] = {}
    times: dict[str, list] = {}
    out = DecodedTrace()
    k_last = -1
    from dbc.diag import DIAG_IDS
    for wall, fid, data in read_frames(path):
        out.frames += 1
        if fid in DIAG_IDS:
            out.diag += 1
            continue
        if drop_repeats:
            if last_data.get(fid) == data:
                out.repeats += 1
                continue
            last_data[fid] = data
        try:
            msg = db.get_message_by_frame_id(fid)
            vals = msg.decode(data, decode_choices=False, scaling=True)
        except Exception:
            out.undecodable += 1
            continue
        name = msg.name
        if fid == SYNC_ID:
            k = int(vals["StepCounter"])
            t = k * CYCLE_S
            if int(vals["RunState"]) != 2:
                k_last = k
        elif fid in TCU_IDS:
            echo = int(vals.get("SyncEcho", 0))
            base = max(k_last, 0)
            # the counter nearest to the latest HIL_Sync whose low 16 bits are echo: the
            # TCU answers the latest cycle, or counts on alone when the plant went silent
            k = base + (((echo - base + 0x8000) & 0xFFFF) - 0x8000)
            if k < 0:
                k = echo
            t = k * CYCLE_S
        else:
            t = (k_last + 1) * CYCLE_S
        rows.setdefault(name, []).append(vals)
        walls.setdefault(name, []).append(wall)
        times.setdefault(name, []).append(t)
        if keep_sequence:
            out.sequence.append((name, tuple(vals[s.name] for s in msg.signals)))
    for name, vs in rows.items():
        keys = list(vs[0].keys())
        out.messages[name] = Series(
            t=np.asarray(times[name], dtype=float), wall=np.asarray(walls[name], dtype=float),
            values={k: np.asarray([v[k] for v in vs], dtype=float) for k in keys})
    return out


def signal_sequence(path: str | Path, db=None) -> list[tuple[str, tuple]]:
    """Decoded signals of every frame in order, timestamps aside (determinism check)."""
    return decode_trace(path, db, keep_sequence=True).sequence
