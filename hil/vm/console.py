"""The VM's serial console: the marks the guest prints and the host's reader of them.

The initramfs' ``/init`` and the run script print ``ACLAMT-VM: <what> ...`` at each
milestone and ``ACLAMT-VM-FAIL: <reason>`` when a step fails; the host saves the whole
console to a file as it comes and notes when (host clock, since QEMU started) each
milestone was seen.
"""
from __future__ import annotations

import contextlib
import sys
import threading
import time
from pathlib import Path
from typing import IO

MARK = "ACLAMT-VM:"
MARK_FAIL = "ACLAMT-VM-FAIL:"

# the milestones, in the order the guest reaches them
MILESTONES: tuple[str, ...] = ("init start", "modules loaded", "vcan0 up",
                               "candump running", "command end", "poweroff")


def with_marks(script: str) -> str:
    """A guest script with its ``@MARK@`` / ``@MARK_FAIL@`` placeholders filled in."""
    return script.replace("@MARK_FAIL@", MARK_FAIL).replace("@MARK@", MARK)


class ConsoleLog:
    """What the console said: milestone times, failure reasons, the guest's uptime at vcan0."""

    def __init__(self, t0: float):
        self.t0 = t0                                # host monotonic clock when QEMU started
        self.marks: dict[str, float] = {}           # milestone -> host seconds since t0
        self.failures: list[str] = []               # ACLAMT-VM-FAIL reasons, in order
        self.guest_uptime_at_vcan_s: float | None = None

    def feed(self, line: str, now: float | None = None) -> None:
        """Note one console line (without its line end)."""
        if MARK_FAIL in line:
            self.failures.append(line.split(MARK_FAIL, 1)[1].strip())
        elif MARK in line:
            text = line.split(MARK, 1)[1].strip()
            t = (time.monotonic() if now is None else now) - self.t0
            for key in MILESTONES:
                if text.startswith(key) and key not in self.marks:
                    self.marks[key] = t
                    if key == "vcan0 up" and self.guest_uptime_at_vcan_s is None:
                        # "vcan0 up <guest uptime>"
                        with contextlib.suppress(ValueError, IndexError):
                            self.guest_uptime_at_vcan_s = float(text.split()[2])

    @property
    def last_failure(self) -> str | None:
        return self.failures[-1] if self.failures else None

    def boot_s(self) -> float | None:
        """QEMU start to vcan0 up (host clock)."""
        return round(self.marks["vcan0 up"], 3) if "vcan0 up" in self.marks else None

    def command_s(self) -> float | None:
        """Command start to command end (host clock)."""
        if "candump running" in self.marks and "command end" in self.marks:
            return round(self.marks["command end"] - self.marks["candump running"], 3)
        return None


def start_reader(stream: IO[bytes], path: Path, log: ConsoleLog, echo: bool) -> threading.Thread:
    """A daemon thread that copies ``stream`` to ``path`` line by line (flushed, so it
    survives a kill), feeds ``log`` and, with ``echo``, copies it to stderr."""

    def reader() -> None:
        with open(path, "wb") as f:
            for raw in iter(stream.readline, b""):
                f.write(raw)
                f.flush()
                line = raw.decode("utf-8", "replace").rstrip("\r\n")
                if echo:
                    sys.stderr.write("[vm] " + line + "\n")
                    sys.stderr.flush()
                log.feed(line)

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    return th
