"""The bus's timing in lockstep: how old each frame is when the TCU's cycle reads it,
and when the TCU's commands reach the ECUs (docs/realtime.md).

In real time the plant and the TCU each run their own 10 ms loop. With the TCU's tick
``phase_ms`` after the plant's, a sensor frame sampled at the plant's tick and
delivered after ``delay_ms`` (+ jitter) is read by the TCU at that tick if it has
arrived, else one cycle later; the TCU's commands, sent at its tick, reach the plant
``cmd_delay_ms`` (+ jitter) after it and act from the model step they arrive in.

Lockstep with these keys plays exactly that, deterministically (the jitter is drawn
from ``random.Random(seed)``), in the plant's frame: cycle k's sensor frames are
sampled at the plant's tick; a frame whose delay exceeds the phase is held back and
sent with the next cycle's frames (the TCU sees it one cycle late); the TCU's answer
to cycle k acts from model step ``phase_ms + cmd_delay_ms`` (+ jitter) after the tick,
in 1 ms steps, on into the next cycle when that is 10 ms or more. All zero (the
default) is the classic lockstep: age 0, commands from the first step.

The keys are spelt as the plant's tolerance keys (``bus.phase_ms=3``) so that they can
move into the ``--set`` registry unchanged; until then ``plant --bus-timing`` and
``hil run --bus-timing`` take them (``KEY=VALUE[,KEY=VALUE...]``).
"""
from __future__ import annotations

import dataclasses
import math
import random
from dataclasses import dataclass

from dbc.protocol import CYCLE_S

CYCLE_MS = CYCLE_S * 1e3
PREFIX = "bus."


class BusTimingError(ValueError):
    """A bus timing key or value that is not one."""


@dataclass(frozen=True)
class BusTiming:
    phase_ms: float = 0.0       # TCU tick after the plant's tick, 0 <= phase < 10 ms
    delay_ms: float = 0.0       # sensor frame: plant's tick -> in the TCU's receive queue
    jitter_ms: float = 0.0      # mean of an exponential extra delay, per frame (both ways)
    cmd_delay_ms: float = 0.0   # TCU's tick -> its commands acting in the plant
    seed: int = 0               # of the jitter

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "seed":
                continue
            if not (v >= 0.0) or v != v:
                raise BusTimingError(f"key '{PREFIX}{f.name}': {v!r} is not a time >= 0 ms")
        if self.phase_ms >= CYCLE_MS:
            raise BusTimingError(f"key '{PREFIX}phase_ms': {self.phase_ms:g} is not below the "
                                 f"cycle ({CYCLE_MS:g} ms)")

    @property
    def active(self) -> bool:
        return any((self.phase_ms, self.delay_ms, self.jitter_ms, self.cmd_delay_ms))

    def as_keys(self) -> dict[str, float | int]:
        return {PREFIX + f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def replace(self, **kw) -> "BusTiming":
        return dataclasses.replace(self, **kw)


def parse(text: str | None, base: BusTiming | None = None) -> BusTiming:
    """``"phase_ms=3,jitter_ms=0.5,seed=2"`` (``bus.`` prefix optional) -> BusTiming."""
    base = base or BusTiming()
    if not text:
        return base
    names = {f.name: f for f in dataclasses.fields(BusTiming)}
    kw = {}
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        key, sep, val = item.partition("=")
        key = key.strip()
        name = key[len(PREFIX):] if key.startswith(PREFIX) else key
        if not sep or name not in names:
            known = ", ".join(PREFIX + n for n in names)
            raise BusTimingError(f"{item!r} is not KEY=VALUE with a key of {known}")
        try:
            kw[name] = int(val) if name == "seed" else float(val)
        except ValueError:
            raise BusTimingError(f"key '{PREFIX}{name}': {val.strip()!r} is not a number") from None
    return dataclasses.replace(base, **kw)


class BusClock:
    """The draws of one run: sensor-frame delays and command arrival steps."""

    def __init__(self, timing: BusTiming, dt_s: float):
        self.timing = timing
        self.rng = random.Random(timing.seed)
        self.step_ms = dt_s * 1e3

    def _jitter(self) -> float:
        j = self.timing.jitter_ms
        return self.rng.expovariate(1.0 / j) if j > 0.0 else 0.0

    def frame_late(self) -> bool:
        """A sensor frame arrives after the TCU's tick: read one cycle later."""
        t = self.timing
        return t.delay_ms + self._jitter() > t.phase_ms

    def cmd_step(self) -> int:
        """Model steps after the plant's tick from which the TCU's answer acts."""
        t = self.timing
        ms = t.phase_ms + t.cmd_delay_ms + self._jitter()
        return max(0, math.ceil(ms / self.step_ms - 1e-9))   # acts from the next step boundary
