"""What a real-time 10 ms loop needs around it (docs/realtime.md).

``prepare(name)`` before the loop: the garbage collector's generations frozen and
automatic collection off (``gc.freeze``, ``gc.disable``: a full collection of the
imported world is what stalled the loops for tens of ms), SCHED_FIFO where the
process may have it (else one line saying so), and a CPU of its own where asked
(``ACLAMT_RT_CPU=N``; off by default: on a 2-core machine pinning the nodes can make
it worse). ``ACLAMT_RT_PREPARE=0`` leaves all of that out (to measure what it buys).

``RtStats`` in the loop: per cycle, how late the wake-up was (the scheduler and the
timer), how long the cycle's own work took (ours), the collection pauses (``gc``
callbacks; the young generation is collected in the slack after a cycle's work,
never inside it), the cycles woken more than one cycle late (named by their time) and
the periodic frames of which none came for 2.5 periods (a sample missed, plus half a
cycle of jitter). ``line()`` is the
machine-readable line the node prints at the end (``NAME: realtime {json}``), which
``hil.runner`` reads into report.json.
"""
from __future__ import annotations

import gc
import json
import os
import time
from typing import Any

from dbc.protocol import CYCLE_S

FIFO_PRIORITY = 10           # low among real-time priorities: above every normal process
SLACK_FOR_GC_S = 0.004       # collect the young generation only with this much left
LATE_CYCLES_KEPT = 20        # late cycles named in the report (the count is complete)
LATE_FRAME_PERIODS = 2.5     # a periodic frame is late when none came for this many periods:
                             # one sample missed, plus half a cycle of jitter
MARKER = "realtime "         # "tcu: realtime {...}" / "plant: realtime {...}"


def prepare(name: str, say=print) -> dict[str, Any]:
    """Freeze the heap, stop automatic collection, ask for SCHED_FIFO and (with
    ACLAMT_RT_CPU) a CPU. Returns what was granted; says in one line what was not."""
    granted: dict[str, Any] = {"gc_frozen": False, "fifo": False, "cpu": None}
    if os.environ.get("ACLAMT_RT_PREPARE") == "0":      # for measuring what the measures buy
        return granted
    gc.collect()
    if hasattr(gc, "freeze"):
        gc.freeze()
        granted["gc_frozen"] = True
    gc.disable()
    if hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
            granted["fifo"] = True
        except (PermissionError, OSError) as e:
            say(f"{name}: SCHED_FIFO not permitted ({e.strerror or e}); the normal scheduler "
                f"paces the loop (grant CAP_SYS_NICE or run as root for a steadier period)")
    cpu = os.environ.get("ACLAMT_RT_CPU")
    if cpu:
        try:
            os.sched_setaffinity(0, {int(cpu)})
            granted["cpu"] = int(cpu)
        except (ValueError, OSError) as e:
            say(f"{name}: ACLAMT_RT_CPU={cpu!r} not applied ({e}); running on any CPU")
    return granted


def boost(pid: int, name: str, say=print) -> bool:
    """SCHED_FIFO for another process of ours (the loopback hub that relays every frame
    of a real-time run): all its threads now, the threads it starts later inherit it."""
    if os.environ.get("ACLAMT_RT_PREPARE") == "0" or not hasattr(os, "sched_setscheduler"):
        return False
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        tids = [pid]
    try:
        for tid in tids:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
        return True
    except (PermissionError, OSError) as e:
        say(f"{name}: SCHED_FIFO not permitted ({e.strerror or e}); it relays the frames at "
            f"normal priority (a loaded machine delays them)")
        return False


def release() -> None:
    """Back to a normal process after the loop (files are written at normal priority)."""
    if os.environ.get("ACLAMT_RT_PREPARE") == "0":
        return
    gc.enable()
    if hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass


class RtStats:
    """The real-time figures of one loop."""

    def __init__(self, clock=time.monotonic, period_s: float = CYCLE_S):
        self.clock = clock
        self.period_s = period_s
        self.cycles = 0
        self.overruns = 0                 # cycles woken more than one period late
        self.max_late_s = 0.0
        self.late_cycles: list[tuple[float, float]] = []   # (t_s of the cycle, late ms)
        self.max_work_s = 0.0
        self.gc_pauses = 0
        self.max_gc_s = 0.0
        self.late_frames = 0              # a periodic frame missing for LATE_FRAME_PERIODS
        self.worst_frame_gap_s = 0.0
        self.worst_frame: str | None = None
        self._worst_rel = 0.0
        self.granted: dict[str, Any] = {}
        self._gc_t0 = None
        self._last_rx: dict[str, float] = {}
        self._overdue: set[str] = set()

    # -- gc pauses, measured wherever they happen
    def _gc_cb(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._gc_t0 = self.clock()
        elif self._gc_t0 is not None:
            d = self.clock() - self._gc_t0
            self.gc_pauses += 1
            self.max_gc_s = max(self.max_gc_s, d)
            self._gc_t0 = None

    def start(self, name: str, say=print) -> None:
        """prepare() once (a node calls it before it starts its clock: the full
        collection takes a few hundred ms on a loaded machine)."""
        if self.granted:
            return
        self.granted = prepare(name, say)
        gc.callbacks.append(self._gc_cb)

    def stop(self) -> None:
        if self._gc_cb in gc.callbacks:
            gc.callbacks.remove(self._gc_cb)
        release()

    # -- per cycle
    def woke(self, late_s: float, t_sim: float) -> None:
        self.cycles += 1
        self.max_late_s = max(self.max_late_s, late_s)
        if late_s > self.period_s:
            self.overruns += 1
            if len(self.late_cycles) < LATE_CYCLES_KEPT:
                self.late_cycles.append((round(t_sim, 3), round(late_s * 1e3, 1)))

    def worked(self, t_start: float, next_deadline: float) -> None:
        """After the cycle's work: its duration, then a young collection in the slack."""
        now = self.clock()
        self.max_work_s = max(self.max_work_s, now - t_start)
        if next_deadline - now > SLACK_FOR_GC_S:
            gc.collect(0)

    # -- periodic frames
    def frame(self, name: str, now: float, period: float | None = None) -> None:
        """A frame of ``name`` came; the worst gap is the longest in periods of the frame."""
        last = self._last_rx.get(name)
        if last is not None:
            gap = now - last
            rel = gap / period if period else gap / self.period_s
            if rel > self._worst_rel:
                self._worst_rel = rel
                self.worst_frame_gap_s, self.worst_frame = gap, name
        self._last_rx[name] = now
        self._overdue.discard(name)

    def check_frames(self, now: float, periods: dict[str, float]) -> None:
        """Count each periodic frame once per time none came for LATE_FRAME_PERIODS."""
        for name, last in self._last_rx.items():
            p = periods.get(name)
            if p and now - last > LATE_FRAME_PERIODS * p and name not in self._overdue:
                self._overdue.add(name)
                self.late_frames += 1

    def as_dict(self) -> dict[str, Any]:
        return {"cycles": self.cycles, "overruns": self.overruns,
                "max_late_ms": round(self.max_late_s * 1e3, 2), "late_cycles": self.late_cycles,
                "max_work_ms": round(self.max_work_s * 1e3, 2), "gc_pauses": self.gc_pauses,
                "max_gc_ms": round(self.max_gc_s * 1e3, 2), "late_frames": self.late_frames,
                "worst_frame_gap_ms": round(self.worst_frame_gap_s * 1e3, 1),
                "worst_frame": self.worst_frame, **self.granted}

    def line(self) -> str:
        return MARKER + json.dumps(self.as_dict(), separators=(",", ":"))


def parse_line(line: str) -> dict[str, Any] | None:
    """The dict of a ``NAME: realtime {...}`` line, or None."""
    i = line.find(": " + MARKER)
    if i < 0:
        return None
    try:
        return json.loads(line[i + 2 + len(MARKER):])
    except ValueError:
        return None
