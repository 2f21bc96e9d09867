"""The hub's server process: python-can-remote 0.3's server with a bus tap.

    python -m canbus.hubserver -i virtual -c 0 -H 127.0.0.1 -p PORT [--trace FILE]
                               [--trace-channel NAME] [--deepcopy]

Everything a client sends goes through python-can ``virtual``'s ``send`` inside this
process, so the hub sees every frame of the bus in the one order in which all clients
receive it. Two changes to that ``send`` (the rest is ``python -m can_remote``):

- **the tap** (``--trace FILE``): each frame is also handed to a writer thread that
  writes the candump ``-L`` trace (``canbus.log``'s writer, the same lines a client
  recorder writes: the hub's time stamp, ``R``); the trace costs no third websocket
  client, which doubled the hub's fan-out (docs/performance.md);
- **one message for all receivers**: python-can's ``virtual`` deep-copies every frame
  for every receiving bus and hands it over through a ``queue.Queue`` (a Python
  ``Condition`` per put and get); here the receivers' server threads get the same
  ``can.Message`` (they only read it to serialise it) through a ``queue.SimpleQueue``.
  ``--deepcopy`` keeps python-can's copy per receiver (the A/B of docs/performance.md).

A lock around the hand-over keeps one order for every receiver and the trace (python-can
``virtual`` loops over the receivers without one: two clients sending at once could
reach two receivers in different orders). SIGTERM (``canbus.hub.Hub.stop``) ends the
server and flushes the trace before the process exits.
"""
from __future__ import annotations

import copy
import queue
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

TRACE_PERIOD_S = 0.05
"""The writer thread writes what came in every this many seconds (one wake-up per
period, not per frame: the hub's CPU stays with the relaying)."""


class Tap:
    """Frames in (``put``, under the hand-over lock: a list append, no I/O), candump -L
    lines out (a writer thread, one batch per period)."""

    def __init__(self, path: str | Path, channel: str = "hub0", period_s: float = TRACE_PERIOD_S):
        from canbus import log
        self.path = Path(path)
        self.channel = channel
        self.period_s = period_s
        self.lock = threading.Lock()
        """The hand-over lock of :func:`install` (taken to swap the batch)."""
        self._buf: list = []
        self._writer = log.open_writer(self.path, channel=channel)
        self._file = getattr(self._writer, "file", None)
        self._stop = threading.Event()
        self.frames = 0
        self._thread = threading.Thread(target=self._run, name="hub-tap", daemon=True)
        self._thread.start()

    def put(self, msg: Any) -> None:
        """Called with ``lock`` held."""
        self._buf.append(msg)

    def _drain(self) -> None:
        with self.lock:
            batch, self._buf = self._buf, []
        if not batch:
            return
        ch = self.channel
        if self._file is None:                  # not a .log: the writer formats
            for msg in batch:
                m = copy.copy(msg)              # the receivers may still read the original
                m.channel, m.is_rx = ch, True
                self._writer.on_message_received(m)
        else:
            lines = []
            last = self._writer.last_timestamp
            for msg in batch:
                if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
                    if lines:
                        self._file.write("".join(lines))
                        lines = []
                    m = copy.copy(msg)
                    m.channel, m.is_rx = ch, True
                    self._writer.on_message_received(m)
                    continue
                # CanutilsLogWriter's line for a classic 11-bit data frame, received
                ts = msg.timestamp
                if last is None:
                    last = ts or 0.0
                if ts is None or ts < last:
                    ts = last
                lines.append(f"({ts:f}) {ch} {msg.arbitration_id:03X}#{msg.data.hex().upper()} R\n")
            self._writer.last_timestamp = last
            if lines:
                self._file.write("".join(lines))
        self.frames += len(batch)
        f = self._file
        if f is not None and not f.closed:
            f.flush()

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self._drain()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self._drain()
        self._writer.stop()


def install(tap: Tap | None = None, deepcopy: bool = False) -> None:
    """Patch python-can ``virtual`` in this process: SimpleQueue per bus, one ordered
    hand-over per frame to every other bus (the same message, or a deep copy each with
    ``deepcopy``), and the frame to ``tap``."""
    from can.interfaces import virtual

    init = virtual.VirtualBus.__init__
    order = tap.lock if tap is not None else threading.Lock()

    def fast_init(self, *a: Any, **kw: Any) -> None:
        init(self, *a, **kw)
        with virtual.channels_lock:
            i = next(i for i, q in enumerate(self.channel) if q is self.queue)
            self.queue = queue.SimpleQueue()
            self.channel[i] = self.queue

    def send(self, msg: Any, timeout: float | None = None) -> None:
        self._check_if_open()
        with order:
            msg.timestamp = msg.timestamp if self.preserve_timestamps else time.time()
            msg.channel = self.channel_id
            msg.is_rx = True
            own = self.queue
            for q in self.channel:
                if q is own and not self.receive_own_messages:
                    continue
                q.put(copy.deepcopy(msg) if deepcopy else msg)
            if tap is not None:
                tap.put(msg)

    virtual.VirtualBus.__init__ = fast_init
    virtual.VirtualBus.send = send


def _terminate(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt          # can_remote's main ends serve_forever on it


def main(argv: list[str] | None = None) -> int:
    from canbus import cli
    ap = cli.ArgumentParser(prog="python -m canbus.hubserver",
                            description="python-can-remote's server with a bus tap (the other "
                                        "options, -i -c -H -p ..., are python -m can_remote's)")
    ap.add_argument("--trace", default=None, help="write every frame to this candump -L file")
    ap.add_argument("--trace-channel", default="hub0", help="interface name in the trace")
    ap.add_argument("--deepcopy", action="store_true",
                    help="a copy of each frame per receiver, as python-can virtual does")
    args, rest = ap.parse_known_args(argv)
    tap = Tap(args.trace, args.trace_channel) if args.trace else None
    install(tap, deepcopy=args.deepcopy)
    signal.signal(signal.SIGTERM, _terminate)
    from can_remote.__main__ import main as can_remote_main
    sys.argv = ["can_remote", *rest]
    try:
        can_remote_main()
    except KeyboardInterrupt:
        pass
    finally:
        if tap is not None:
            tap.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
