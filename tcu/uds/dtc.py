"""The fault memory: one DTC per FaultCode, the ISO 14229-1 status byte (annex D), a
counter-based debounce, confirmation over operation cycles, aging and a snapshot at the
first failure; kept in the NVM file (section "dtc").

Each 10 ms cycle :meth:`FaultMemory.monitor` gets the core's fault bits (``faults_active
| faults_latched``, one bit per FaultCode) and the values of a snapshot. Per DTC:

- debounce (ISO 14229-1 D.2, counter based): a failing sample adds ``dtc.fail_step`` to
  the fault detection counter FDC (from 0 if it was negative), a passing one subtracts
  ``dtc.pass_step``; FDC = +127 reports testFailed, -128 testPassed. A shift monitor
  (``kind`` "shift": sleeves, synchronisation, handover, release) only passes when a
  shift completed without its fault (its test did not run otherwise);
- testFailed: TF, TFTOC, TFSLC, pendingDTC set, TNCTOC, TNCSLC cleared; the first
  failure since the last clear stores the snapshot; the first of an operation cycle
  counts one occurrence and one failed cycle (the snapshot holds the values of the first
  failing sample, before the debounce matured); ``confirm_cycles`` failed cycles in a row
  set confirmedDTC (and warningIndicatorRequested for a DTC with the lamp);
- testPassed: TF, TNCTOC, TNCSLC cleared;
- end of an operation cycle (the process ends, the plant starts a new run, ECUReset):
  a DTC tested and not failed in it loses pendingDTC and WIR, its failed-cycle count
  goes to 0 and a confirmed one ages by one; after ``dtc.aging_cycles`` such cycles it is
  forgotten (confirmedDTC cleared, snapshot dropped; TFSLC stays, as the standard
  allows). The next cycle starts with TFTOC cleared and TNCTOC set.

The NVM section is written when a status byte changes, at most once per
``WRITE_PERIOD_S`` of the node's clock, and at once at the end of an operation cycle and
after a clear (so a kill loses at most that last second of updates). A corrupt section
(or file) gives the defaults and sets the DTC of ``NVM_DTC`` (P0603-46). No CAN imports.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from dbc.enums import FaultCode as F

# ISO 14229-1 D.2 status bits
TF, TFTOC, PDTC, CDTC, TNCSLC, TFSLC, TNCTOC, WIR = (1 << i for i in range(8))
STATUS_BITS = (
    (TF, "testFailed"), (TFTOC, "testFailedThisOperationCycle"), (PDTC, "pendingDTC"),
    (CDTC, "confirmedDTC"), (TNCSLC, "testNotCompletedSinceLastClear"),
    (TFSLC, "testFailedSinceLastClear"), (TNCTOC, "testNotCompletedThisOperationCycle"),
    (WIR, "warningIndicatorRequested"),
)
AVAILABILITY_MASK = 0xFF
"""Every status bit is supported."""
STATUS_AFTER_CLEAR = TNCSLC | TNCTOC
FDC_MAX, FDC_MIN = 127, -128
WRITE_PERIOD_S = 1.0
"""Node time between two NVM writes of changed statuses."""
SECTION = "dtc"
FORMAT_VERSION = 1


def dtc_number(code: str) -> int:
    """``"P1701-07"`` -> 0x170107 (SAE J2012: P 00, C 01, B 10, U 11 in the top bits)."""
    letter, rest = code[0], code[1:]
    digits, ftb = rest.split("-")
    top = "PCBU".index(letter) << 14
    return ((top | int(digits[0]) << 12 | int(digits[1:], 16)) << 8) | int(ftb, 16)


def dtc_code(number: int) -> str:
    """0x170107 -> ``"P1701-07"``."""
    hi = number >> 8
    return f"{'PCBU'[hi >> 14]}{(hi >> 12) & 0x3}{hi & 0xFFF:03X}-{number & 0xFF:02X}"


@dataclass(frozen=True)
class DtcDef:
    code: str           # SAE J2012 form with failure type byte
    name: str
    kind: str           # "continuous" (tested every cycle) or "shift" (tested by each shift)
    lamp: bool          # warningIndicatorRequested once confirmed
    fault: int | None   # the FaultCode that sets it (None: set by the TCU itself)
    number: int = 0     # the 3-byte DTC (from code)

    def __post_init__(self):
        object.__setattr__(self, "number", dtc_number(self.code))


# FaultCode -> DTC. Network faults U3001..U3005 per message (FTB 87 missing message,
# 83 signal protection (E2E) incorrect), transmission faults P17xx (FTB 07 mechanical
# failure, 92 performance / incorrect operation, 64 plausibility, 00 no sub type);
# manufacturer-specific codes (second character 1 / 3): this table is the definition.
_T = (
    ("U3001-87", "ECU_Engine1 missing", "continuous", True, F.TIMEOUT_ECU_ENGINE1),
    ("U3002-87", "ECU_Engine2 missing", "continuous", True, F.TIMEOUT_ECU_ENGINE2),
    ("U3003-87", "GBX_Speeds missing", "continuous", True, F.TIMEOUT_GBX_SPEEDS),
    ("U3004-87", "GBX_Actuators missing", "continuous", True, F.TIMEOUT_GBX_ACTUATORS),
    ("U3005-87", "VEH_Dynamics missing", "continuous", False, F.TIMEOUT_VEH_DYNAMICS),
    ("U3001-83", "ECU_Engine1 E2E (CRC / alive counter) wrong", "continuous", True, F.E2E_ECU_ENGINE1),
    ("U3002-83", "ECU_Engine2 E2E (CRC / alive counter) wrong", "continuous", True, F.E2E_ECU_ENGINE2),
    ("U3003-83", "GBX_Speeds E2E (CRC / alive counter) wrong", "continuous", True, F.E2E_GBX_SPEEDS),
    ("U3004-83", "GBX_Actuators E2E (CRC / alive counter) wrong", "continuous", True, F.E2E_GBX_ACTUATORS),
    ("U3005-83", "VEH_Dynamics E2E (CRC / alive counter) wrong", "continuous", False, F.E2E_VEH_DYNAMICS),
    ("P1701-07", "shift sleeve does not move", "shift", False, F.SLEEVE_NOT_MOVING),
    ("P1702-07", "shift sleeve does not reach neutral", "shift", False, F.SLEEVE_NOT_NEUTRAL),
    ("P1703-07", "shift sleeve does not engage", "shift", False, F.SLEEVE_NOT_ENGAGED),
    ("P1710-92", "synchronisation timeout", "shift", False, F.SYNC_TIMEOUT),
    ("P1711-92", "ACL handover timeout", "shift", False, F.HANDOVER_TIMEOUT),
    ("P1712-92", "ACL release timeout", "shift", False, F.RELEASE_TIMEOUT),
    ("P1720-64", "shaft speeds implausible", "continuous", True, F.SPEED_IMPLAUSIBLE),
    ("U3010-92", "engine ignores the torque intervention", "continuous", True, F.TORQUE_INTERVENTION_IGNORED),
    ("P1730-92", "Assist Clutch does not follow its request", "continuous", True, F.ACL_NOT_FOLLOWING),
    ("P1731-92", "main clutch does not follow its request", "continuous", True, F.CLUTCH_NOT_FOLLOWING),
    ("P1740-00", "engine stalled", "continuous", False, F.ENGINE_STALLED),
    ("P0603-46", "NVM content lost (corrupt or foreign file)", "event", False, None),
)
DTCS: tuple[DtcDef, ...] = tuple(DtcDef(*row) for row in _T)
BY_FAULT: dict[int, DtcDef] = {int(d.fault): d for d in DTCS if d.fault is not None}
BY_NUMBER: dict[int, DtcDef] = {d.number: d for d in DTCS}
NVM_DTC = DTCS[-1]
_MONITORS = tuple((int(d.fault), d.number, d.kind == "shift", d) for d in DTCS if d.fault is not None)

# the snapshot record (ReadDTCInformation 0x04, record 0x01): DIDs of tcu/uds/dids.py
SNAPSHOT_RECORD = 0x01
SNAPSHOT_DIDS = (0x0102, 0x0100, 0x0101, 0x0103, 0x0104)
# extended data records (ReadDTCInformation 0x06), one byte each
EXT_OCCURRENCE, EXT_AGING, EXT_FDC = 0x01, 0x02, 0x03
EXT_RECORDS = {EXT_OCCURRENCE: "occurrence counter (failed operation cycles)",
               EXT_AGING: "aging counter (cycles passed since confirmed)",
               EXT_FDC: "fault detection counter (signed)"}


def status_names(status: int) -> list[str]:
    return [name for bit, name in STATUS_BITS if status & bit]


@dataclass
class Record:
    status: int = STATUS_AFTER_CLEAR
    fdc: int = 0
    occurrences: int = 0       # operation cycles in which it failed (saturating at 255)
    failed_cycles: int = 0     # consecutive failed cycles (toward confirmation)
    aging: int = 0             # cycles passed since the last failure of a confirmed DTC
    snapshot: dict | None = None   # DID (hex) -> physical value, at the first failure

    def to_json(self) -> dict:
        return {"status": self.status, "occurrences": self.occurrences,
                "failed_cycles": self.failed_cycles, "aging": self.aging, "snapshot": self.snapshot}

    @classmethod
    def from_json(cls, d: Any) -> "Record":
        if not isinstance(d, dict):
            raise ValueError("record not a table")
        r = cls()
        for k in ("status", "occurrences", "failed_cycles", "aging"):
            v = d.get(k)
            if not isinstance(v, int) or not 0 <= v <= 255:
                raise ValueError(f"{k} {v!r} not a byte")
            setattr(r, k, v)
        snap = d.get("snapshot")
        if snap is not None and not (isinstance(snap, dict) and all(
                isinstance(v, (int, float)) and k in {f"{i:04X}" for i in SNAPSHOT_DIDS}
                for k, v in snap.items())):
            raise ValueError("snapshot not a table of DID values")
        r.snapshot = snap
        return r


@dataclass
class DtcSettings:
    """From the calibration's [dtc] section."""
    fail_step: int = 64
    pass_step: int = 8
    confirm_cycles: int = 1
    confirm_cycles_no_lamp: int = 2
    aging_cycles: int = 40

    @classmethod
    def from_calibration(cls, cal: Any) -> "DtcSettings":
        sec = getattr(cal, "dtc", None)
        if sec is None:
            return cls()
        return cls(**{k: int(getattr(sec, k)) for k in cls.__dataclass_fields__})


@dataclass
class FaultMemory:
    nvm: Any = None                                  # tcu.nvm.Nvm (None: RAM only)
    settings: DtcSettings = field(default_factory=DtcSettings)
    records: dict[int, Record] = field(default_factory=dict)
    operation_cycle: int = 0
    dirty: bool = False
    last_write: float | None = None
    problem: str | None = None                       # why the stored memory was not used
    _shift_counter: int | None = None
    _candidate: dict = field(default_factory=dict)   # snapshot at the first failing sample
    _settled: bool = False                           # every continuous monitor passed, nothing failing

    def __post_init__(self):
        self.records = {d.number: Record() for d in DTCS}
        if self.nvm is not None:
            self._load()
        self._start_cycle()

    # -- persistence ---------------------------------------------------------------
    def _load(self) -> None:
        problem = getattr(self.nvm, "problem", None)
        sec = self.nvm.section(SECTION)
        if problem is None and sec:
            try:
                if sec.get("version") != FORMAT_VERSION:
                    raise ValueError(f"section version {sec.get('version')!r}")
                recs = sec.get("records")
                if not isinstance(recs, dict):
                    raise ValueError("records not a table")
                loaded = {}
                for code, d in recs.items():
                    try:
                        num = dtc_number(code)
                    except (ValueError, IndexError):
                        raise ValueError(f"{code!r} not a DTC") from None
                    if num not in self.records:
                        raise ValueError(f"{code} not a DTC of this TCU")
                    loaded[num] = Record.from_json(d)
                cyc = sec.get("operation_cycle", 0)
                if not isinstance(cyc, int) or cyc < 0:
                    raise ValueError(f"operation_cycle {cyc!r}")
            except ValueError as e:
                problem = f"NVM section dtc: {e}; using the defaults"
            else:
                self.records.update(loaded)
                self.operation_cycle = cyc
        self.problem = problem
        if problem is not None:
            self._fail_event(NVM_DTC, None)

    def to_json(self) -> dict:
        return {"version": FORMAT_VERSION, "operation_cycle": self.operation_cycle,
                "records": {dtc_code(n): r.to_json() for n, r in self.records.items()
                            if r.status != STATUS_AFTER_CLEAR or r.occurrences or r.snapshot}}

    def flush(self, now: float | None = None) -> None:
        """Write the section if anything changed."""
        if self.nvm is not None and self.dirty:
            self.nvm.write(SECTION, self.to_json())
            self.dirty = False
            self.last_write = now

    def _maybe_flush(self, now: float) -> None:
        if self.dirty and (self.last_write is None or now - self.last_write >= WRITE_PERIOD_S
                           or now < self.last_write):
            self.flush(now)

    # -- operation cycles ------------------------------------------------------------
    def _start_cycle(self) -> None:
        self.operation_cycle += 1
        for r in self.records.values():
            r.status = (r.status & ~TFTOC) | TNCTOC
            r.fdc = 0
        self._shift_counter = None
        self._settled = False
        self.dirty = True

    def end_cycle(self, start_next: bool = True) -> None:
        """End the operation cycle (and start the next one); writes the NVM."""
        s = self.settings
        for d in DTCS:
            r = self.records[d.number]
            if not r.status & TNCTOC and not r.status & TFTOC:        # tested, passed
                r.status &= ~(PDTC | WIR)
                r.failed_cycles = 0
                if r.status & CDTC:
                    r.aging = min(255, r.aging + 1)
                    if r.aging >= s.aging_cycles:
                        r.status &= ~CDTC
                        r.aging = 0
                        r.snapshot = None
        self.dirty = True
        if start_next:
            self._start_cycle()
        self.flush()

    # -- monitoring ----------------------------------------------------------------------
    def monitor(self, now: float, fault_bits: int, shift_counter: int,
                snapshot: Callable[[], dict]) -> None:
        """One 10 ms cycle. ``fault_bits``: bit FaultCode set while it is detected;
        ``snapshot()``: DID (hex) -> physical value, called at a first failure."""
        shifted = self._shift_counter is not None and shift_counter != self._shift_counter
        self._shift_counter = shift_counter
        if not fault_bits and not shifted and self._settled:
            if self.dirty:
                self._maybe_flush(now)
            return                                             # the usual cycle: nothing to do
        s = self.settings
        settled = True
        records = self.records
        for code, number, is_shift, d in _MONITORS:
            r = records[number]
            if fault_bits >> code & 1:
                settled = False
                if r.fdc <= 0 and r.snapshot is None:
                    self._candidate[d.number] = snapshot()     # the values when it first showed
                fdc = r.fdc if r.fdc > 0 else 0
                r.fdc = min(FDC_MAX, fdc + s.fail_step)
                if r.fdc >= FDC_MAX and (not r.status & TF or not r.status & TFTOC):
                    self._failed(d, r, self._candidate.pop(d.number, None))
            elif not is_shift or shifted:
                if r.fdc == FDC_MIN and not r.status & (TF | TNCTOC):
                    continue                                   # settled: passed
                fdc = r.fdc if r.fdc < 0 else 0
                r.fdc = FDC_MIN if is_shift else max(FDC_MIN, fdc - s.pass_step)
                if r.fdc <= FDC_MIN:
                    old = r.status
                    r.status &= ~(TF | TNCTOC | TNCSLC)
                    if r.status != old:
                        self.dirty = True
                elif not is_shift:
                    settled = False
        self._settled = settled
        self._maybe_flush(now)

    def _failed(self, d: DtcDef, r: Record, snapshot: Callable[[], dict] | None) -> None:
        first_this_cycle = not r.status & TFTOC
        r.status = (r.status | TF | TFTOC | TFSLC | PDTC) & ~(TNCTOC | TNCSLC)
        if r.snapshot is None and snapshot is not None:
            r.snapshot = snapshot() if callable(snapshot) else snapshot
        if first_this_cycle:
            r.occurrences = min(255, r.occurrences + 1)
            r.failed_cycles = min(255, r.failed_cycles + 1)
            r.aging = 0
            need = self.settings.confirm_cycles if d.lamp else self.settings.confirm_cycles_no_lamp
            if r.failed_cycles >= need:
                r.status |= CDTC
        if r.status & CDTC and d.lamp:
            r.status |= WIR
        self.dirty = True

    def _fail_event(self, d: DtcDef, snapshot) -> None:
        r = self.records[d.number]
        r.fdc = FDC_MAX
        self._failed(d, r, snapshot)
        # an event DTC is tested once, at start-up: passed from now on
        r.status &= ~TF

    # -- the services -----------------------------------------------------------------------
    def clear(self, group: int = 0xFFFFFF) -> bool:
        """ClearDiagnosticInformation: all (0xFFFFFF) or one DTC; False if unknown."""
        if group == 0xFFFFFF:
            nums = list(self.records)
        elif group in self.records:
            nums = [group]
        else:
            return False
        for n in nums:
            self.records[n] = Record()
        self.dirty = True
        self._settled = False
        self.flush()
        return True

    def by_mask(self, mask: int) -> list[tuple[int, int]]:
        """(DTC number, status) of every DTC whose status matches ``mask``, table order."""
        return [(d.number, self.records[d.number].status & AVAILABILITY_MASK) for d in DTCS
                if self.records[d.number].status & mask & AVAILABILITY_MASK]

    def record(self, number: int) -> Record | None:
        return self.records.get(number)

    def ext_data(self, number: int, rec: int) -> int | None:
        r = self.records.get(number)
        if r is None:
            return None
        if rec == EXT_OCCURRENCE:
            return r.occurrences
        if rec == EXT_AGING:
            return r.aging
        if rec == EXT_FDC:
            return r.fdc & 0xFF
        return None
