"""Bus logs: candump -L (``.log``) by default, Vector ASC (``.asc``) or BLF (``.blf``).

A ``.log`` file is what ``candump -L`` writes (python-can's CanutilsLogWriter), so

    cantools decode dbc/aclamt.dbc < trace.log

prints every frame decoded, with shift phases, gears and fault codes by name, and
``python -m can.player``/``canplayer`` replay it.

    with LogWriter("out/trace.log") as log:
        log.write(codec.encode("TCU_Status", values), timestamp=now)

    with record(bus, "out/trace.log"):         # everything the bus receives
        ...
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import can

FORMATS = {".log": "candump -L (CanutilsLogWriter)", ".asc": "Vector ASC (ASCWriter)",
           ".blf": "Vector BLF (BLFWriter)"}
DEFAULT_CHANNEL = "vcan0"


class LogFormatError(ValueError):
    """The file name asks for a format this bench does not write."""


def log_format(path: str | Path) -> str:
    """The suffix that picks the writer: .log, .asc or .blf (.gz allowed for text)."""
    suffixes = [s.lower() for s in Path(path).suffixes]
    if suffixes and suffixes[-1] == ".gz":
        suffixes = suffixes[:-1]
    suffix = suffixes[-1] if suffixes else ""
    if suffix not in FORMATS:
        raise LogFormatError(f"{Path(path).name}: unknown log format {suffix or '(none)'}; "
                             f"use {', '.join(FORMATS)}")
    return suffix


def open_writer(path: str | Path, channel: str = DEFAULT_CHANNEL,
                **kw: Any) -> can.io.MessageWriter:
    """python-can's writer for ``path``'s suffix (CanutilsLogWriter for .log)."""
    fmt = log_format(path)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if fmt == ".log" and not str(path).lower().endswith(".gz"):
        return can.CanutilsLogWriter(str(path), channel=channel, **kw)
    return can.Logger(str(path), **kw)


class LogWriter:
    """Writes frames to a log; a context manager and a python-can Listener."""

    def __init__(self, path: str | Path, channel: str = DEFAULT_CHANNEL,
                 **kw: Any) -> None:
        self.path = Path(path)
        self.format = log_format(path)
        self.channel = channel
        self._writer = open_writer(path, channel, **kw)
        self.count = 0

    def write(self, msg: can.Message, timestamp: float | None = None) -> None:
        """Log ``msg``; ``timestamp`` [s] (e.g. simulated time) replaces its own."""
        if timestamp is not None and timestamp != msg.timestamp:
            msg = can.Message(timestamp=timestamp, arbitration_id=msg.arbitration_id,
                              is_extended_id=msg.is_extended_id,
                              is_remote_frame=msg.is_remote_frame,
                              is_error_frame=msg.is_error_frame, channel=msg.channel,
                              dlc=msg.dlc, data=msg.data, is_fd=msg.is_fd,
                              is_rx=msg.is_rx, check=False)
        self._writer.on_message_received(msg)
        self.count += 1

    __call__ = write
    on_message_received = write

    def close(self) -> None:
        self._writer.stop()

    stop = close

    def __enter__(self) -> "LogWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class record:  # noqa: N801 - used like a function: ``with record(bus, path):``
    """Log every frame ``bus`` receives to ``path`` until the block ends."""

    def __init__(self, bus: can.BusABC, path: str | Path, **kw: Any) -> None:
        self.writer = LogWriter(path, **kw)
        self.notifier = can.Notifier(bus, [self.writer], timeout=0.1)

    def stop(self) -> None:
        self.notifier.stop()
        self.writer.close()

    def __enter__(self) -> "record":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
