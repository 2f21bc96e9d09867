"""Fuzzing the TCU's receive path and step in closed loop with the plant.

    python -m tools.fuzz --frames 100000 [--seed N] [--plant-frames N] [--rate R]

An in-process ``plant.restbus.PlantNode`` runs shipped scenarios (full acceleration
first, then kick-down, tip-out, AMT, braking ...) against a ``tcu.node.TcuNode``, one
10 ms cycle at a time, as ``hil.inproc`` does but without a bus: each cycle the
plant's valid frames go to ``TcuNode.receive(msg, now)``, ``TcuNode.step(now, k)``
runs, its three frames go to ``PlantNode.receive``. Fuzz frames are mixed among the
valid ones, so the TCU is fuzzed while it launches and shifts, not only at standstill.

Frame kinds (``KINDS``; TCU side, and the same generator against the plant's receive
path with the TCU's frames as the valid ones):

===============  ====================================================================
random_payload   a known receive identifier with 8 random bytes
bitflip          a valid frame of this cycle with 1..4 bits flipped, CRC left as it was
                 (sometimes instead of the valid frame: corrupted in transit)
bitflip_crc      bits flipped (payload and sometimes the counter) and the CRC recomputed
                 (``dbc.e2e.crc_profile2``), so that it reaches the COUNTER and RANGE checks
forged           random payload with the counter the receiver expects next and a correct
                 CRC, sent just before the genuine frame: reaches RANGE or is accepted
forged_range     the same with the genuine frame's values but one out of its range
wrong_length     a known identifier with 0..7 bytes, 8 bytes but another DLC, or 9..64
                 bytes (every message of the DBC is 8 bytes long)
unknown_id       an 11-bit identifier that is not in the DBC
extended_id      a known identifier (a valid frame's bytes) as a 29-bit identifier
remote           a remote frame of a known identifier
error_frame      an error frame
fd               a valid frame's bytes with the CAN FD flag (8 or more bytes)
burst            8..40 frames of one identifier in one cycle (copies, flips, random)
replay           a valid frame captured 1..500 cycles earlier, re-sent
own_id           the receiver's own transmit identifiers and HIL_Sync (copies of the
                 real frames, forged with valid CRC, random bytes)
===============  ====================================================================

and, in storms, ``drop`` (not a frame: a receive message withheld for 2..12 cycles, so
that it may go STALE and the next frame resynchronises its counter). Time is cut in
windows of ``WINDOW_CYCLES`` (``MODES``): a quiet window sends only kinds that fail
before the E2E checks (they must change nothing at all), a light one adds a few CRC
failures and replays (fewer than the leaky bucket absorbs: the TCU keeps shifting), a
storm every kind for ``STORM_CYCLES`` (E2E faults, LIMP, aborts).

Checks, on every frame and every step; a failed check is a violation (exit 1):

- ``receive`` and ``step`` never raise (the plant's ``receive`` neither);
- each frame's verdict (ok, or the first failed check) equals that of
  ``ReceiverModel``, an independent model of the E2E profile 2 receiver written from
  docs/can.md (cantools' CRC and unpacking; counter +1 modulo 16 against the
  reference, which a repeated counter (REPEATED) or one beyond the window of the cycle
  times elapsed (WRONG_SEQUENCE, an older frame) never moves and a jump inside the window
  (COUNTER, frames lost) re-anchors; resynchronised after a gap over the timeout; leaky
  bucket of ``MAX_BAD_COUNTER``, filled at most once per half cycle time); an accepted
  replay must be in sequence or after a gap;
- a rejected frame leaves the codec's stored values of every message and the
  TcuInputs built at the same ``now`` unchanged (its message's status may only turn
  to E2E, through the bucket, after a CRC or counter failure); a frame of the TCU's own
  identifiers or HIL_Sync never changes the TcuInputs, accepted or not;
- before each step the TcuInputs equal those of the receiver model (values of the
  last frames it accepted, its statuses): the TCU acts on nothing else;
- every TcuOutputs keeps the invariants of ``tcu/invariants.py``, checked here again
  (at most one rail out of neutral; engagement only when allowed; torque request in
  ``invariants.torque_bounds``; ACL in [0, acl.T_cap], clutch in [0, clutch.T_full],
  force in [0, sleeve.F_max]; no tie-up; bus enums in their value tables) and stays in
  the DBC ranges; each of the three frames decodes OK (counter in sequence, ranges) with
  a codec of its own, echoes the cycle and carries the outputs;
- the plant applies a TCU frame to its model's commands if and only if the receiver
  model accepts it, and then exactly its values.

Deterministic per seed (``random.Random(seed)``); the report is the same for the same
arguments. ``tests/robustness/test_fuzz.py`` runs it (CI count, full count on request).
"""
from __future__ import annotations

from canbus import cli
import math
import random
import time
from collections import Counter, deque
from dataclasses import dataclass, field, fields
from typing import Any, Callable, Iterable

import can
import cantools
from cantools.autosar.end_to_end import compute_profile2_crc

from dbc import DBC_PATH, e2e
from dbc.codec import MAX_BAD_COUNTER, TIMEOUT_CYCLES, Codec, Reason
from plant import scenario as scn
from plant.restbus import PlantNode, TCU_FRAMES
from tcu import adapter, invariants
from tcu.node import TcuNode
from tcu.types import (FaultCode, Gear, MsgStatus, RX_MESSAGES, ShiftPhase as P,
                       SleeveTarget as S, Strategy, TcuInputs)

from dbc.protocol import CYCLE_S  # noqa: E402
DEFAULT_FRAMES = 100_000
DEFAULT_SEED = 1
DEFAULT_RATE = 12.0
"""Mean fuzz frames per 10 ms cycle sent to the TCU."""
DEFAULT_PLANT_SHARE = 0.1
"""Fuzz frames sent to the plant, as a share of those sent to the TCU."""
WINDOW_CYCLES = 50
DEFAULT_SCENARIOS = ("full_acceleration", "kickdown", "tip_out", "full_acceleration_amt",
                     "brake_to_stop", "grade_launch", "full_acceleration_mt", "cruise",
                     "fault_speed_dropout", "one_upshift")
SYNC = "HIL_Sync"
MAX_REPORTED = 25
"""Violations kept with their text (all are counted)."""
REPLAY_DEPTH = 500
"""Cycles of valid frames kept for replays."""

KINDS = ("random_payload", "bitflip", "bitflip_crc", "forged", "forged_range", "wrong_length", "unknown_id",
         "extended_id", "remote", "error_frame", "fd", "burst", "replay", "own_id")
QUIET_WEIGHTS = {"wrong_length": 3, "unknown_id": 3, "extended_id": 1, "remote": 1,
                 "error_frame": 1, "fd": 1, "own_id": 2}
"""Kinds that fail before the E2E checks (or are not receive messages at all)."""
LIGHT_WEIGHTS = {**QUIET_WEIGHTS, "bitflip": 0.5, "random_payload": 0.25, "replay": 0.1,
                 "forged_range": 0.1, "drop": 0.005}
"""Quiet kinds and a few E2E failures (fewer than the leaky bucket absorbs); nothing
forged: only a replay can pass, with values its sender once sent."""
STORM_WEIGHTS = {"random_payload": 2, "bitflip": 3, "bitflip_crc": 3, "forged": 2, "forged_range": 0.5,
                 "wrong_length": 2, "unknown_id": 2, "extended_id": 1, "remote": 1,
                 "error_frame": 1, "fd": 1, "burst": 0.3, "replay": 3, "own_id": 1,
                 "drop": 0.5}
MODES = (("quiet", 0.5, QUIET_WEIGHTS), ("light", 0.4, LIGHT_WEIGHTS),
         ("storm", 0.1, STORM_WEIGHTS))
"""Window modes: name, share of the windows, kind weights."""
STORM_CYCLES = 15
"""A storm window is a storm for its first cycles only, then light (a longer storm
always ends in LIMP: the fuzz would then only see LIMP)."""
HARMLESS_EXTRA = {"forged": 0.3, "bitflip_crc": 0.3}
"""Added to every window's weights of a harmless fuzzer: its forged frames are always
rejected (RANGE or COUNTER), so they may come in any window."""
DROP_CYCLES = (2, 12)
"""A withheld message stays away this many cycles (over 5: it goes STALE)."""
REASONS = ("OK", "UNKNOWN_ID", "LENGTH", "CRC", "REPEATED", "WRONG_SEQUENCE", "COUNTER", "RANGE")
_W = max(map(len, REASONS)) + 1          # summary column width
_EPS = 1e-9


# ----------------------------------------------------------- the receiver model
@dataclass
class Verdict:
    name: str | None
    ok: bool
    reason: str | None
    values: dict[str, float] | None = None
    delta: int | None = None
    """Counter steps from the reference (None: no reference or not reached)."""
    resync: bool = False
    """The counter was not compared: first frame, or after a gap over the timeout."""


class _ModelMsg:
    __slots__ = ("db", "name", "length", "data_id", "cycle", "timeout", "signals", "counter",
                 "last_seen", "last_ref", "last_ok", "last_fail", "bucket", "latest")

    def __init__(self, m: Any, timeout_cycles: float):
        self.db = m
        self.name = m.name
        self.length = m.length
        self.data_id = int(m.dbc.attributes["E2EDataID"].value)
        self.cycle = m.cycle_time / 1000.0
        self.timeout = timeout_cycles * self.cycle
        self.signals = tuple((s.name, s.scale, s.offset, s.minimum, s.maximum)
                             for s in m.signals if s.name not in ("CRC", "Counter"))
        self.counter: int | None = None
        self.last_seen = -math.inf
        self.last_ref = -math.inf
        self.last_ok = -math.inf
        self.last_fail = -math.inf
        self.bucket = 0
        self.latest: dict[str, float] | None = None


class ReceiverModel:
    """What an E2E profile 2 receiver of ``aclamt.dbc`` must do with each frame, written
    from docs/can.md independently of ``dbc.codec`` (cantools unpacks, cantools
    computes the CRC). ``judge(msg, now)`` returns the verdict and updates the model's
    receiver state; ``inputs(now)`` the TcuInputs a TCU may build from it."""

    def __init__(self, db: Any = None, timeout_cycles: float = TIMEOUT_CYCLES,
                 max_bad: int = MAX_BAD_COUNTER):
        db = db if db is not None else cantools.database.load_file(str(DBC_PATH))
        self.by_id = {m.frame_id: _ModelMsg(m, timeout_cycles) for m in db.messages}
        self.by_name = {mm.name: mm for mm in self.by_id.values()}
        self.max_bad = max_bad

    def _bad(self, mm: _ModelMsg, now: float) -> None:
        """The leaky bucket takes one E2E failure per half cycle time at most."""
        if now - mm.last_fail >= 0.5 * mm.cycle - _EPS:
            mm.last_fail = now
            mm.bucket = min(mm.bucket + 1, self.max_bad)

    def judge(self, msg: can.Message, now: float) -> Verdict:
        mm = self.by_id.get(msg.arbitration_id)
        if mm is None or msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame \
                or msg.is_fd:
            return Verdict(None, False, "UNKNOWN_ID")
        data = bytes(msg.data)
        if len(data) != mm.length or msg.dlc != mm.length:
            return Verdict(mm.name, False, "LENGTH")
        if compute_profile2_crc(data, mm.data_id) != data[0]:
            self._bad(mm, now)
            return Verdict(mm.name, False, "CRC")
        counter = data[1] & 0x0F
        resync = mm.counter is None or now - mm.last_seen > mm.timeout + _EPS
        delta = None if mm.counter is None else (counter - mm.counter) % 16
        mm.last_seen = now
        if not resync and delta != 1:
            self._bad(mm, now)
            if delta == 0:                       # AUTOSAR REPEATED: the reference stays
                return Verdict(mm.name, False, "REPEATED", None, delta, resync)
            # AUTOSAR MaxDeltaCounter: +1 per cycle since the reference moved, half a
            # cycle early allowed; beyond it an older frame (WRONGSEQUENCE, no resync)
            window = min(15, max(1, math.ceil((now - mm.last_ref) / mm.cycle - 0.5 - 1e-9)))
            if delta > window:
                return Verdict(mm.name, False, "WRONG_SEQUENCE", None, delta, resync)
            mm.counter, mm.last_ref = counter, now          # frames lost: re-anchored
            return Verdict(mm.name, False, "COUNTER", None, delta, resync)
        mm.counter, mm.last_ref = counter, now
        raw = mm.db.decode(data, decode_choices=False, scaling=False)
        values = {}
        for name, scale, offset, lo, hi in mm.signals:
            phys = raw[name] * scale + offset
            tol = abs(scale) * 1e-3
            if (lo is not None and phys < lo - tol) or (hi is not None and phys > hi + tol):
                return Verdict(mm.name, False, "RANGE", None, delta, resync)
            values[name] = phys
        mm.bucket = max(mm.bucket - 1, 0)
        mm.last_ok = now
        mm.latest = values
        return Verdict(mm.name, True, None, values, delta, resync)

    def status(self, name: str, now: float) -> MsgStatus:
        mm = self.by_name[name]
        if mm.bucket >= self.max_bad:
            return MsgStatus.E2E
        if mm.latest is None or now - mm.last_ok > mm.timeout + _EPS:
            return MsgStatus.TIMEOUT
        return MsgStatus.OK

    def latest(self, name: str) -> dict[str, float] | None:
        return self.by_name[name].latest

    def inputs(self, now: float) -> TcuInputs:
        return adapter.to_inputs({m: self.latest(m) for m in RX_MESSAGES},
                                 {m: self.status(m, now) for m in RX_MESSAGES})


def _close(a, b) -> bool:
    """Equal within float rounding; a tuple field (the four wheel speeds) element by element."""
    if isinstance(a, tuple) or isinstance(b, tuple):
        return (isinstance(a, tuple) and isinstance(b, tuple) and len(a) == len(b)
                and all(_close(x, y) for x, y in zip(a, b)))
    return a == b or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-6)


def inputs_differ(a: TcuInputs, b: TcuInputs) -> list[str]:
    """Fields of two TcuInputs that differ (floats to 1e-9 relative, 1e-6 absolute)."""
    return [f.name for f in fields(TcuInputs) if not _close(getattr(a, f.name), getattr(b, f.name))]


def values_differ(a: dict | None, b: dict | None) -> bool:
    if a is None or b is None:
        return a is not b
    return a.keys() != b.keys() or any(not _close(float(a[k]), float(b[k])) for k in a)


# ------------------------------------------------------------ output checker
_ENUMS = (("phase", P), ("fault_code", FaultCode), ("current_gear", Gear),
          ("target_gear", Gear), ("strategy", Strategy))
_ENUM_VALUES = {name: frozenset(int(e) for e in enum) for name, enum in _ENUMS}


def output_violations(out: Any, inp: TcuInputs, prev_T_ACL_req: float, cal) -> list[str]:
    """The invariants of tcu/invariants.py, restated (the pure helpers torque_bounds,
    engagement_allowed and sleeve_engaged are reused; enforce is not)."""
    v = []
    t12, t34 = out.sleeve_target_12, out.sleeve_target_34
    if t12 != S.NEUTRAL and t34 != S.NEUTRAL:
        v.append(f"two rails out of neutral ({t12}, {t34})")
    for rail, tgt in ((12, t12), (34, t34)):
        if tgt not in (S.NEUTRAL, S.LOW, S.HIGH):
            v.append(f"rail {rail} target {tgt} is not a SleeveTarget")
        elif not invariants.engagement_allowed(inp, cal, rail, tgt, out.T_CL_req):
            v.append(f"rail {rail} commanded to {S(tgt).name} out of synchronism")
    lo, hi = invariants.torque_bounds(inp, cal)
    if not (lo - _EPS <= out.tq_req_value <= hi + _EPS):
        v.append(f"torque request {out.tq_req_value} Nm outside [{lo}, {hi}]")
    for what, x, top in (("ACL request", out.T_ACL_req, cal.acl.T_cap),
                         ("clutch request", out.T_CL_req, cal.clutch.T_full),
                         ("shift force", out.F_shift, cal.sleeve.F_max)):
        if not (math.isfinite(x) and 0.0 <= x <= top + _EPS):
            v.append(f"{what} {x} outside [0, {top}]")
    if out.T_ACL_req > cal.acl.release_threshold and invariants.sleeve_engaged(inp, cal):
        if out.phase in (P.DISENGAGE, P.ABORT):
            if out.T_ACL_req > prev_T_ACL_req + _EPS:
                v.append(f"ACL raised {prev_T_ACL_req} -> {out.T_ACL_req} Nm against an "
                         f"engaged gear in {P(out.phase).name}")
        elif out.phase not in (P.HANDOVER, P.RELEASE, P.MOTORING_ASSIST):
            v.append(f"tie-up: ACL {out.T_ACL_req} Nm with a gear engaged in phase {out.phase}")
    for name, allowed in _ENUM_VALUES.items():
        if int(getattr(out, name)) not in allowed:
            v.append(f"{name}={getattr(out, name)} not in the DBC value table")
    if out.limp != int(out.phase == P.LIMP):
        v.append(f"limp flag {out.limp} disagrees with phase {out.phase}")
    return v


# ------------------------------------------------------------------ generator
def _msg(frame_id: int, data: bytes | bytearray, **kw) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=bytearray(data), is_extended_id=False,
                       check=False, **kw)


def _copy(m: can.Message) -> can.Message:
    return can.Message(arbitration_id=m.arbitration_id, data=bytearray(m.data), dlc=m.dlc,
                       is_extended_id=m.is_extended_id, is_remote_frame=m.is_remote_frame,
                       is_error_frame=m.is_error_frame, is_fd=m.is_fd, check=False)


def _poisson(rng: random.Random, lam: float) -> int:
    limit, k, p = math.exp(-lam), 0, rng.random()
    while p > limit:
        k += 1
        p *= rng.random()
    return k


class FrameFuzzer:
    """Random and mutated frames against one receiver.

    ``rx``: the names the receiver acts on (their valid frames are mutated), ``own``:
    names it must ignore (its own transmit identifiers, HIL_Sync). ``harmless``: no frame
    that the receiver could accept with other values than the sender's (``forged`` gets
    a value out of its range, ``bitflip_crc`` a counter out of sequence, no drops), for a
    receiver whose mistakes would end the run (the plant: a forged clutch command stalls
    its engine for good)."""

    def __init__(self, rng: random.Random, rx: Iterable[str], own: Iterable[str],
                 harmless: bool = False):
        self.rng = rng
        self.harmless = harmless
        self.rx = tuple(rx)
        self.own = tuple(own)
        self.gen = Codec()                       # forges frames with valid CRCs
        self.ids = {n: self.gen.frame_id(n) for n in self.gen.messages}
        self.known = frozenset(self.ids.values())
        self.unknown = tuple(i for i in range(0x800) if i not in self.known)
        self.history: dict[str, deque] = {n: deque(maxlen=REPLAY_DEPTH) for n in self.rx}
        self.rangeable = tuple(n for n in self.rx if self._spare(n))
        """Receive messages with a signal that can be out of range (GBX_Speeds cannot)."""
        self.latest_own: dict[str, can.Message] = {}
        self.dropping: dict[str, int] = {}       # name -> last cycle withheld
        self.drops = 0

    def withheld(self, name: str, k: int) -> bool:
        return self.dropping.get(name, -1) >= k

    def remember(self, name: str, msg: can.Message, k: int) -> None:
        if name in self.history:
            self.history[name].append((k, msg))
        elif name in self.own:
            self.latest_own[name] = msg

    # each maker returns a list of frames
    def _random_values(self, name: str) -> dict[str, float]:
        return {s.name: s.to_physical(self.rng.randint(s.raw_min, s.raw_max))
                for s in self.gen.spec(name).signals}

    def _spare(self, name: str) -> list:
        """Signals of ``name`` whose bits can hold a raw value outside their range."""
        return [(sig, start, mask, sign) for sig, _, _, _, _, _, lo, hi, start, mask, sign
                in self.gen.spec(name).layout if lo > (-(mask + 1) // 2 if sign else 0)
                or hi < (mask // 2 if sign else mask)]

    def _out_of_range(self, name: str, base: can.Message) -> bytearray:
        """The genuine frame's bytes with one signal set to a raw value outside its range."""
        sig, start, mask, sign = self.rng.choice(self._spare(name))
        lo_bits, hi_bits = (-(mask + 1) // 2, mask // 2) if sign else (0, mask)
        choices = ([self.rng.randint(sig.raw_max + 1, hi_bits)] if sig.raw_max < hi_bits else []) \
            + ([self.rng.randint(lo_bits, sig.raw_min - 1)] if sig.raw_min > lo_bits else [])
        raw = self.rng.choice(choices)
        word = int.from_bytes(base.data, "little") & ~(mask << start) | ((raw & mask) << start)
        return bytearray(word.to_bytes(len(base.data), "little"))

    def _flip(self, data: bytearray, n: int, counter_too: bool) -> bytearray:
        for _ in range(n):
            byte = self.rng.randrange(1, len(data))
            bit = self.rng.randrange(8)
            if byte == e2e.COUNTER_BYTE and bit < 4 and not counter_too:
                bit += 4
            data[byte] ^= 1 << bit
        return data

    def make(self, kind: str, k: int, valid: dict[str, can.Message]) -> tuple[list, str | None]:
        """Frames of ``kind`` and the receive message they derive from (placed right
        before its genuine frame when ``forged``/``bitflip_crc`` says so, or replacing it)."""
        rng = self.rng
        name = rng.choice(self.rangeable if kind == "forged_range" or
                          (kind == "forged" and self.harmless) else self.rx)
        base = valid.get(name)
        if kind == "random_payload":
            return [_msg(self.ids[name], rng.randbytes(8))], None
        if kind in ("bitflip", "bitflip_crc"):
            derived = name if base is not None else None
            if base is None:                     # not sent this cycle: flip its last frame
                hist = self.history[name]
                base = hist[-1][1] if hist else _msg(self.ids[name], rng.randbytes(8))
            data = self._flip(bytearray(base.data), rng.randint(1, 4),
                              counter_too=kind == "bitflip_crc" and rng.random() < 0.3)
            if kind == "bitflip_crc" and self.harmless:
                counter = (e2e.counter_of(base.data) + rng.randint(2, 15)) % e2e.COUNTER_MODULO
                data[e2e.COUNTER_BYTE] = (data[e2e.COUNTER_BYTE] & 0xF0) | counter
            if kind == "bitflip_crc":
                data[0] = e2e.crc_profile2(data, self.gen.spec(name).data_id)
            elif data[0] == e2e.crc_profile2(data, self.gen.spec(name).data_id):
                data[0] ^= 0x01                  # the flips happened to keep the CRC valid
            return [_msg(base.arbitration_id, data)], derived
        if kind in ("forged", "forged_range"):
            if base is None:
                return [_msg(self.ids[name], rng.randbytes(8))], None
            data = (self._out_of_range(name, base) if self.harmless or kind == "forged_range"
                    else bytearray(rng.randbytes(8)))
            e2e.protect(data, self.gen.spec(name).data_id, e2e.counter_of(base.data))
            return [_msg(base.arbitration_id, data)], name
        if kind == "wrong_length":
            fid = self.ids[rng.choice(self.rx + self.own)]
            src = bytes(base.data) if base is not None else rng.randbytes(8)
            r = rng.random()
            if r < 0.45:
                n = rng.randrange(8)
                return [_msg(fid, src[:n])], None
            if r < 0.75:
                m = _msg(fid, src)
                m.dlc = rng.choice([d for d in range(16) if d != 8])
                return [m], None
            n = rng.randint(9, 64)
            return [_msg(fid, (src + rng.randbytes(n))[:n])], None
        if kind == "unknown_id":
            data = bytes(base.data) if base is not None and rng.random() < 0.5 else rng.randbytes(8)
            return [_msg(rng.choice(self.unknown), data)], None
        if kind == "extended_id":
            src = base if base is not None else self.gen.encode(name, self._random_values(name))
            fid = src.arbitration_id if rng.random() < 0.7 else rng.randrange(1 << 29)
            return [can.Message(arbitration_id=fid, data=bytearray(src.data), is_extended_id=True,
                                check=False)], None
        if kind == "remote":
            fid = self.ids[rng.choice(self.rx + self.own)]
            data = bytes(base.data) if base is not None and rng.random() < 0.3 else b""
            return [can.Message(arbitration_id=fid, data=bytearray(data), dlc=8,
                                is_remote_frame=True, is_extended_id=False, check=False)], None
        if kind == "error_frame":
            fid = rng.choice((self.ids[name], rng.randrange(0x800), 0))
            return [can.Message(arbitration_id=fid, data=bytearray(rng.randbytes(rng.randint(0, 8))),
                                is_error_frame=True, check=False)], None
        if kind == "fd":
            src = bytes(base.data) if base is not None else bytes(self.gen.encode(
                name, self._random_values(name)).data)
            n = rng.choice((8, 8, 12, 16, 24, 32, 48, 64))
            return [can.Message(arbitration_id=self.ids[name], data=bytearray((src + bytes(n))[:n]),
                                is_fd=True, bitrate_switch=rng.random() < 0.5,
                                is_extended_id=False, check=False)], None
        if kind == "replay":
            hist = self.history[name]
            if not hist:
                return [_msg(self.ids[name], rng.randbytes(8))], None
            _, old = hist[rng.randrange(len(hist))]
            return [_copy(old)], None
        if kind == "own_id":
            own = rng.choice(self.own)
            fid = self.ids[own]
            r = rng.random()
            last = self.latest_own.get(own)
            if r < 0.4 and last is not None:
                return [_copy(last)], None
            if r < 0.8:
                return [self.gen.encode(own, self._random_values(own),
                                        counter=rng.randrange(16))], None
            return [_msg(fid, rng.randbytes(8))], None
        if kind == "burst":
            n = rng.randint(8, 40)
            out = []
            for _ in range(n):
                r = rng.random()
                if base is not None and r < 0.5:
                    out.append(_copy(base))
                elif base is not None and r < 0.8:
                    out.append(_msg(base.arbitration_id, self._flip(bytearray(base.data), 1, True)))
                else:
                    out.append(_msg(self.ids[name], rng.randbytes(8)))
            return out, None
        raise ValueError(f"unknown fuzz kind {kind!r}")

    def cycle(self, k: int, valid: list[tuple[str, can.Message]], budget: int,
              weights: dict[str, float], rate: float) -> list[tuple[str | None, can.Message]]:
        """The frames of cycle ``k``: ``valid`` (name, frame) with up to ``budget`` fuzz
        frames among them, as (kind or None for a genuine frame, frame)."""
        rng = self.rng
        seq: list[tuple[str | None, can.Message]] = []
        by_name: dict[str, can.Message] = {}
        for name, m in valid:
            if name in self.rx and self.withheld(name, k):
                self.drops += 1
                continue
            seq.append((None, m))
            by_name[name] = m
        if self.harmless:
            weights = {**weights, **HARMLESS_EXTRA}
        kinds, w = list(weights), list(weights.values())
        n = min(_poisson(rng, rate), budget)
        sent = 0
        while sent < n:
            kind = rng.choices(kinds, w)[0]
            if kind == "drop":
                if self.harmless:
                    continue
                victim = rng.choice(self.rx)
                self.dropping[victim] = k + rng.randint(*DROP_CYCLES)
                continue
            frames, derived = self.make(kind, k, by_name)
            frames = frames[:budget - sent]
            sent += len(frames)
            items = [(kind, f) for f in frames]
            pos = rng.randint(0, len(seq))
            if derived is not None:
                genuine = next((i for i, (kd, m) in enumerate(seq)
                                if kd is None and m is by_name[derived]), None)
                if genuine is not None:
                    r = rng.random()
                    if kind == "bitflip" and r < 0.3:
                        seq[genuine:genuine + 1] = items      # corrupted in transit
                        continue
                    if kind != "bitflip" and (r < 0.6 or self.harmless):
                        pos = genuine                          # just before the genuine frame
            seq[pos:pos] = items
        return seq


# ----------------------------------------------------------------- the report
@dataclass
class FuzzReport:
    seed: int
    frames: int = 0
    """Fuzz frames sent to the TCU."""
    frames_by_kind: Counter = field(default_factory=Counter)
    verdicts: Counter = field(default_factory=Counter)
    """Codec verdicts ("OK" or reason) over every frame the TCU received."""
    verdicts_by_kind: dict[str, Counter] = field(default_factory=dict)
    genuine_frames: int = 0
    withheld_frames: int = 0
    stale: int = 0
    """STALE episodes counted by the TCU's codecs."""
    replays_accepted_in_sequence: int = 0
    replays_accepted_after_gap: int = 0
    forged_accepted: int = 0
    steps: int = 0
    episodes: list[str] = field(default_factory=list)
    phases: Counter = field(default_factory=Counter)
    """Cycles per ShiftPhase name."""
    faults: Counter = field(default_factory=Counter)
    """Onsets per FaultCode name."""
    shifts: int = 0
    guard_corrections: int = 0
    plant_frames: int = 0
    plant_frames_by_kind: Counter = field(default_factory=Counter)
    plant_verdicts: Counter = field(default_factory=Counter)
    plant_applied: int = 0
    violations: int = 0
    violation_kinds: Counter = field(default_factory=Counter)
    examples: list[str] = field(default_factory=list)
    wall_time_s: float = 0.0
    sim_time_s: float = 0.0

    def violation(self, what: str, text: str) -> None:
        self.violations += 1
        self.violation_kinds[what] += 1
        if len(self.examples) < MAX_REPORTED:
            self.examples.append(f"{what}: {text}")

    def summary(self) -> str:
        lines = [f"tools.fuzz seed {self.seed}: {self.frames} fuzz frames to the TCU "
                 f"(+ {self.genuine_frames} genuine, {self.withheld_frames} withheld), "
                 f"{self.plant_frames} to the plant; {self.steps} steps, "
                 f"{self.sim_time_s:.1f} s simulated in {len(self.episodes)} episodes, "
                 f"wall {self.wall_time_s:.1f} s"]
        lines.append("  episodes: " + ", ".join(self.episodes))
        head = f"  {'kind':<15}{'frames':>8}" + "".join(f"{r:>{_W}}" for r in REASONS)
        lines.append(head)
        for kind in KINDS:
            c = self.verdicts_by_kind.get(kind, Counter())
            lines.append(f"  {kind:<15}{self.frames_by_kind[kind]:>8}"
                         + "".join(f"{c[r]:>{_W}}" for r in REASONS))
        c = self.verdicts_by_kind.get("genuine", Counter())
        lines.append(f"  {'(genuine)':<15}{self.genuine_frames:>8}"
                     + "".join(f"{c[r]:>{_W}}" for r in REASONS))
        lines.append("  TCU codec verdicts: " + ", ".join(f"{r} {self.verdicts[r]}" for r in REASONS)
                     + f"; STALE {self.stale}")
        lines.append(f"  accepted: replays in sequence {self.replays_accepted_in_sequence}, "
                     f"after a gap {self.replays_accepted_after_gap}; forged {self.forged_accepted}")
        lines.append("  plant: " + ", ".join(f"{r} {self.plant_verdicts[r]}" for r in REASONS)
                     + f"; commands applied {self.plant_applied}")
        lines.append("  phases (cycles): " + ", ".join(f"{n} {c}" for n, c in self.phases.most_common()))
        lines.append(f"  shifts {self.shifts}; faults raised: "
                     + (", ".join(f"{n} {c}" for n, c in self.faults.most_common()) or "none")
                     + f"; guard corrections {self.guard_corrections}")
        lines.append(f"  VIOLATIONS {self.violations}"
                     + (": " + ", ".join(f"{n} {c}" for n, c in self.violation_kinds.most_common())
                        if self.violations else ""))
        lines.extend("    " + e for e in self.examples[:10])
        return "\n".join(lines)


# ---------------------------------------------------------------- the loop
def _cmd(model: Any) -> tuple:
    c = model.cmd
    return tuple(getattr(c, s) for s in type(c).__slots__)


_PLANT_CMD = {
    "TCU_EngineTorqueReq": (("TqReqType", "tq_req_type"), ("TqReqPath", "tq_req_path"),
                            ("TqReqValue", "tq_req_value")),
    "TCU_ActuatorReq": (("SleeveTarget12", "sleeve_target_12"), ("SleeveTarget34", "sleeve_target_34"),
                        ("ACL_TqReq", "T_ACL_req"), ("CL_TqReq", "T_CL_req"),
                        ("ShiftForceReq", "F_shift")),
}


class _Episode:
    def __init__(self, sc: Any, rng: random.Random, make_tcu: Callable[[Any], Any]):
        self.sc = sc
        self.plant = PlantNode(sc)
        self.tcu = make_tcu(sc)
        self.tcu_model = ReceiverModel()
        self.plant_model = ReceiverModel()
        self.checker = Codec()                       # the TCU's frames, as a receiver sees them
        self.tcu_fuzz = FrameFuzzer(rng, [n for n in RX_MESSAGES], TCU_FRAMES + (SYNC,))
        self.plant_fuzz = FrameFuzzer(rng, TCU_FRAMES, tuple(RX_MESSAGES) + (SYNC,), harmless=True)
        self.last_fault = 0
        self.dbc_ranges = {n: {s.name: (s.minimum, s.maximum, s.scale) for s in self.checker.spec(n).signals}
                           for n in TCU_FRAMES}


def _default_tcu(sc: Any) -> TcuNode:
    return TcuNode(strategy=sc.strategy)


class Fuzz:
    """One run; ``run()`` returns the FuzzReport."""

    def __init__(self, frames: int = DEFAULT_FRAMES, seed: int = DEFAULT_SEED,
                 plant_frames: int | None = None, rate: float = DEFAULT_RATE,
                 scenarios: Iterable[str] = DEFAULT_SCENARIOS,
                 make_tcu: Callable[[Any], Any] = _default_tcu):
        if frames < 0 or rate <= 0:
            raise ValueError("frames must be >= 0 and rate > 0")
        self.target = frames
        self.plant_target = int(frames * DEFAULT_PLANT_SHARE) if plant_frames is None else plant_frames
        self.rate = rate
        self.plant_rate = rate * self.plant_target / frames if frames else 1.0
        self.scenarios = [scn.load(s) for s in scenarios]
        self.rng = random.Random(seed)
        self.make_tcu = make_tcu
        self.report = FuzzReport(seed=seed)

    # -- TCU side
    def _tcu_frame(self, ep: _Episode, kind: str | None, msg: can.Message, now: float) -> None:
        rep, node = self.report, ep.tcu
        codec = node.codec
        before = {m: codec.latest(m) for m in RX_MESSAGES}
        inp_before = adapter.inputs_from_codec(codec, now)
        expected = ep.tcu_model.judge(msg, now)
        label = kind or "genuine"
        try:
            res = node.receive(msg, now)
        except Exception as e:                                     # noqa: BLE001
            rep.violation("receive raised", f"{label} {msg}: {e!r}")
            return
        got = "OK" if res.ok else str(res.reason)
        rep.verdicts[got] += 1
        rep.verdicts_by_kind.setdefault(label, Counter())[got] += 1
        want = "OK" if expected.ok else expected.reason
        if got != want:
            rep.violation("verdict", f"{label} {msg}: codec {got} ({res.detail}), "
                                     f"E2E receiver model {want}")
        after = {m: codec.latest(m) for m in RX_MESSAGES}
        inp_after = adapter.inputs_from_codec(codec, now)
        diff = inputs_differ(inp_before, inp_after)
        if not res.ok:
            if after != before:
                rep.violation("rejected frame stored", f"{label} {got} {msg}")
            allowed = set()
            if res.reason in ("CRC", "REPEATED", "WRONG_SEQUENCE", "COUNTER") \
                    and res.name in adapter.STATUS_FIELD:
                fld = adapter.STATUS_FIELD[res.name]
                if getattr(inp_after, fld) == MsgStatus.E2E:
                    allowed.add(fld)
            if set(diff) - allowed:
                rep.violation("rejected frame changed the inputs",
                              f"{label} {got} {msg}: {sorted(set(diff) - allowed)}")
            return
        if res.name not in RX_MESSAGES:
            if diff or after != before:
                rep.violation("own/sync frame changed the inputs", f"{label} {msg}: {diff}")
        else:
            if values_differ(after[res.name], res.values) or any(
                    after[m] != before[m] for m in RX_MESSAGES if m != res.name):
                rep.violation("accepted frame stored wrongly", f"{label} {msg}")
        if kind == "replay":
            if expected.resync:
                rep.replays_accepted_after_gap += 1
            elif expected.delta == 1:
                rep.replays_accepted_in_sequence += 1
            else:
                rep.violation("replay accepted out of window",
                              f"{msg}: counter delta {expected.delta}")
        elif kind in ("forged", "forged_range", "bitflip_crc") and res.name in RX_MESSAGES:
            rep.forged_accepted += 1

    def _step(self, ep: _Episode, k: int, now: float) -> list[can.Message]:
        rep, node = self.report, ep.tcu
        inputs = adapter.inputs_from_codec(node.codec, now)
        model = ep.tcu_model.inputs(now)
        diff = inputs_differ(inputs, model)
        if diff:
            rep.violation("inputs differ from the E2E receiver model",
                          f"k={k} {ep.sc.name}: {diff}")
        prev = node.state.prev_T_ACL_req
        guard = node.state.guard_count
        try:
            frames = node.step(now, k)
        except Exception as e:                                     # noqa: BLE001
            rep.violation("step raised", f"k={k} {ep.sc.name}: {e!r}")
            return []
        rep.steps += 1
        out = node.outputs
        for text in output_violations(out, inputs, prev, node.cal):
            rep.violation("invariant", f"k={k} {ep.sc.name} phase {out.phase}: {text}")
        rep.guard_corrections += node.state.guard_count - guard
        rep.phases[P(out.phase).name if out.phase in _ENUM_VALUES["phase"] else str(out.phase)] += 1
        if out.fault_code and out.fault_code != ep.last_fault:
            rep.faults[FaultCode(out.fault_code).name if out.fault_code in _ENUM_VALUES["fault_code"]
                       else str(out.fault_code)] += 1
        ep.last_fault = out.fault_code
        expected = adapter.outputs_to_signals(out)
        names = [ep.checker.name_of(f.arbitration_id) for f in frames]
        if sorted(names) != sorted(TCU_FRAMES):
            rep.violation("TCU frames", f"k={k}: sent {names}")
        for f in frames:
            res = ep.checker.decode(f, now)
            if not res.ok:
                rep.violation("TCU frame rejected by a receiver", f"k={k}: {res.detail}")
                continue
            if res.values["SyncEcho"] != k & 0xFFFF:
                rep.violation("SyncEcho", f"k={k} {res.name}: {res.values['SyncEcho']}")
            for sig, v in expected.get(res.name, {}).items():
                lo, hi, step = ep.dbc_ranges[res.name][sig]
                if not lo - _EPS <= v <= hi + _EPS:
                    rep.violation("output outside the DBC range", f"k={k} {res.name}.{sig} = {v}")
                elif abs(res.values[sig] - v) > step / 2 + 1e-6:
                    rep.violation("frame disagrees with the outputs",
                                  f"k={k} {res.name}.{sig}: frame {res.values[sig]}, output {v}")
        return frames

    # -- plant side
    def _plant_frame(self, ep: _Episode, kind: str | None, msg: can.Message, now: float) -> None:
        rep, plant = self.report, ep.plant
        before = _cmd(plant.model)
        expected = ep.plant_model.judge(msg, now)
        try:
            got = plant.receive(msg, now)
        except Exception as e:                                     # noqa: BLE001
            rep.violation("plant receive raised", f"{kind or 'genuine'} {msg}: {e!r}")
            return
        rep.plant_verdicts["OK" if expected.ok else expected.reason] += 1
        after = _cmd(plant.model)
        if expected.ok and expected.name in TCU_FRAMES:
            echo = int(expected.values["SyncEcho"])
            if got != (expected.name, echo):
                rep.violation("plant ignored a valid TCU frame", f"{msg}: returned {got}")
            for sig, attr in _PLANT_CMD.get(expected.name, ()):
                if not _close(float(getattr(plant.model.cmd, attr)), float(expected.values[sig])):
                    rep.violation("plant applied other values",
                                  f"{expected.name}.{sig}: {getattr(plant.model.cmd, attr)} "
                                  f"vs {expected.values[sig]}")
            if expected.name in _PLANT_CMD:
                rep.plant_applied += 1
            elif after != before:
                rep.violation("plant command changed by TCU_Status", f"{msg}")
        else:
            if got is not None:
                rep.violation("plant acted on a frame it must ignore",
                              f"{kind} {msg} ({expected.reason or expected.name}): returned {got}")
            if after != before:
                rep.violation("plant commands changed by a rejected/foreign frame",
                              f"{kind} {msg} ({expected.reason or expected.name})")

    # -- the run
    def run(self) -> FuzzReport:
        rep = self.report
        t0 = time.perf_counter()
        i = 0
        while rep.frames < self.target or rep.plant_frames < self.plant_target:
            sc = self.scenarios[i % len(self.scenarios)]
            i += 1
            self._episode(sc)
        rep.wall_time_s = time.perf_counter() - t0
        return rep

    def _episode(self, sc: Any) -> None:
        rep, rng = self.report, self.rng
        ep = _Episode(sc, rng, self.make_tcu)
        rep.episodes.append(sc.name)
        weights = window = QUIET_WEIGHTS
        k = 0
        for k in range(sc.n_cycles + 1):
            if rep.frames >= self.target and rep.plant_frames >= self.plant_target:
                break
            if k % WINDOW_CYCLES == 0:
                weights = window = rng.choices([m[2] for m in MODES], [m[1] for m in MODES])[0]
            elif window is STORM_WEIGHTS and k % WINDOW_CYCLES == STORM_CYCLES:
                weights = LIGHT_WEIGHTS
            now = k * CYCLE_S
            try:
                valid = ep.plant.frames(k)
            except Exception as e:                                 # noqa: BLE001
                rep.violation("plant raised", f"{sc.name} k={k}: {e!r}")
                break
            named = [(ep.checker.name_of(m.arbitration_id), m) for m in valid]
            seq = ep.tcu_fuzz.cycle(k, named, self.target - rep.frames, weights, self.rate)
            for kind, m in seq:
                if kind is None:
                    rep.genuine_frames += 1
                else:
                    rep.frames += 1
                    rep.frames_by_kind[kind] += 1
                self._tcu_frame(ep, kind, m, now)
            for name, m in named:
                ep.tcu_fuzz.remember(name, m, k)
            frames = self._step(ep, k, now)
            pnamed = [(ep.checker.name_of(f.arbitration_id), f) for f in frames]
            for name, f in pnamed:
                ep.tcu_fuzz.remember(name, f, k)
            pseq = ep.plant_fuzz.cycle(k, pnamed, self.plant_target - rep.plant_frames, weights,
                                       self.plant_rate)
            for kind, f in pseq:
                if kind is not None:
                    rep.plant_frames += 1
                    rep.plant_frames_by_kind[kind] += 1
                self._plant_frame(ep, kind, f, now)
            for name, f in pnamed:
                ep.plant_fuzz.remember(name, f, k)
            for name, m in named:
                ep.plant_fuzz.remember(name, m, k)
        rep.withheld_frames += ep.tcu_fuzz.drops
        rep.shifts += ep.tcu.state.shift_counter
        rep.sim_time_s += k * CYCLE_S
        rep.stale += sum(per.get(Reason.STALE, 0) for per in ep.tcu.codec.failures.values())


def run(frames: int = DEFAULT_FRAMES, seed: int = DEFAULT_SEED, **kw) -> FuzzReport:
    """Fuzz ``frames`` frames into the TCU (and a tenth of that into the plant)."""
    return Fuzz(frames=frames, seed=seed, **kw).run()


def main(argv: list[str] | None = None) -> int:
    ap = cli.ArgumentParser(prog="python -m tools.fuzz", description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=DEFAULT_FRAMES, help="fuzz frames into the TCU")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"random seed (default {DEFAULT_SEED}; the same seed, the same frames)")
    ap.add_argument("--plant-frames", type=int, default=None,
                    help=f"fuzz frames into the plant (default {DEFAULT_PLANT_SHARE:g} x --frames)")
    ap.add_argument("--rate", type=float, default=DEFAULT_RATE,
                    help="mean fuzz frames per 10 ms cycle into the TCU")
    args = ap.parse_args(argv)
    rep = run(args.frames, args.seed, plant_frames=args.plant_frames, rate=args.rate)
    print(rep.summary())
    return 1 if rep.violations else 0


if __name__ == "__main__":
    raise SystemExit(main())
