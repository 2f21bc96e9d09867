"""The calibration as a byte-addressable image, laid out from ``tcu.calibration.SCHEMA``.

Every key of the schema gets a 4-byte aligned slot, in schema order, from ``CAL_BASE``:

=================  ==================  =============================================
schema kind        A2L type            bytes (little endian, XCP's Intel byte order)
=================  ==================  =============================================
float              FLOAT32_IEEE        4
int                SLONG               4
bool               UBYTE (0/1)         1 + 3 zero padding
str:a|b|c          UBYTE (index)       1 + 3 zero padding
floats:n, floats:* FLOAT32_IEEE x n    4 n (n of the reference calibration)
=================  ==================  =============================================

Two pages of the one segment: page 0 the working page (RAM, writable), page 1 the
reference page (FLASH, read-only: the calibration the TCU started with). A write goes to
the working page only and is checked first: every parameter it touches is decoded and
the whole calibration validated as ``tcu.calibration`` would load it (limits, cross
checks); a refused write changes nothing (``ImageError`` names the key and the reason).

Values: a float parameter that was written is in effect as the shortest decimal that
gives the same float32 (3200.0, 0.35), so the calibration in effect, its TOML and the
bytes on the bus agree; a parameter never written keeps its exact value from the file
(the float32 on the page is only its image), so attaching the slave changes nothing.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

from tcu import calibration as tcal

CAL_BASE = 0x0001_0000
"""Address of the calibration segment (both pages)."""
WORKING_PAGE, REFERENCE_PAGE = 0, 1


class ImageError(ValueError):
    """A write the image refuses: ``key`` (or None), ``reason``; ``code`` says which XCP error."""

    def __init__(self, key: str | None, reason: str, code: str = "range"):
        super().__init__(f"{key}: {reason}" if key else reason)
        self.key, self.reason, self.code = key, reason, code


@dataclass(frozen=True)
class Param:
    """One calibration key in the image."""
    key: str             # "schedule.upshift_rpm", "strategy"
    section: str         # "" for the top level
    name: str
    kind: str            # the schema's kind
    lo: float | None
    hi: float | None
    text: str            # the schema's unit / meaning
    offset: int          # from CAL_BASE
    count: int           # elements (1 for a scalar)
    dtype: str           # "f32", "i32", "u8"

    @property
    def size(self) -> int:
        return 4 * self.count

    @property
    def address(self) -> int:
        return CAL_BASE + self.offset

    @property
    def choices(self) -> list[str]:
        return self.kind[4:].split("|") if self.kind.startswith("str:") else []


def _value(cal: tcal.Calibration, section: str, name: str) -> Any:
    return getattr(cal if not section else getattr(cal, section), name)


def layout(cal: tcal.Calibration) -> list[Param]:
    """The parameters in image order (the lengths of ``floats:*`` from ``cal``)."""
    out, offset = [], 0
    for section, keys in tcal.SCHEMA.items():
        for name, (kind, lo, hi, text) in keys.items():
            key = f"{section}.{name}" if section else name
            if kind.startswith("floats:"):
                count, dtype = len(_value(cal, section, name)), "f32"
            elif kind == "float":
                count, dtype = 1, "f32"
            elif kind == "int":
                count, dtype = 1, "i32"
            else:                                   # bool, str:...
                count, dtype = 1, "u8"
            out.append(Param(key, section, name, kind, lo, hi, text, offset, count, dtype))
            offset += 4 * count
    return out


def shortest_f32(x: float) -> float:
    """The shortest decimal whose float32 is the float32 of ``x`` (``3200.0``, ``0.35``)."""
    if not math.isfinite(x):
        return x
    want = struct.pack("<f", x)
    for digits in range(1, 10):
        v = float(f"{x:.{digits}g}")
        if struct.pack("<f", v) == want:
            return v
    return x                                        # pragma: no cover (9 digits always do)


def _encode(p: Param, value: Any) -> bytes:
    if p.dtype == "f32":
        vals = value if p.count > 1 else (value,)
        return b"".join(struct.pack("<f", _f32_clamped(float(v))) for v in vals)
    if p.dtype == "i32":
        return struct.pack("<i", int(value))
    raw = p.choices.index(value) if p.choices else int(bool(value))
    return bytes((raw, 0, 0, 0))


def _f32_clamped(v: float) -> float:
    lim = 3.4028234663852886e38
    return v if not math.isfinite(v) or abs(v) <= lim else math.copysign(lim, v)


def _decode(p: Param, b: bytes) -> Any:
    """Bytes of one parameter -> its value as the calibration holds it; ImageError if
    the bytes are no value of this parameter at all (an index or a bool out of range)."""
    if p.dtype == "f32":
        vals = tuple(shortest_f32(struct.unpack_from("<f", b, 4 * i)[0]) for i in range(p.count))
        return vals if p.kind.startswith("floats:") else vals[0]
    if p.dtype == "i32":
        return struct.unpack_from("<i", b)[0]
    if any(b[1:4]):
        raise ImageError(p.key, "bytes 1..3 of a one-byte parameter must stay 0")
    if p.choices:
        if b[0] >= len(p.choices):
            raise ImageError(p.key, f"{b[0]} is not one of 0..{len(p.choices) - 1} "
                                    f"({', '.join(p.choices)})")
        return p.choices[b[0]]
    if b[0] > 1:
        raise ImageError(p.key, f"{b[0]} is not a bool (0 or 1)")
    return bool(b[0])


def to_raw(cal: tcal.Calibration) -> dict[str, Any]:
    """A Calibration as the nested dict ``tcal.validate`` takes (lists for tuples)."""
    raw: dict[str, Any] = {}
    for section, keys in tcal.SCHEMA.items():
        table = raw if not section else raw.setdefault(section, {})
        for name in keys:
            v = _value(cal, section, name)
            table[name] = list(v) if isinstance(v, tuple) else v
    return raw


class CalImage:
    """The two pages of the calibration segment of ``reference`` (a Calibration)."""

    def __init__(self, reference: tcal.Calibration):
        self.reference_cal = reference
        self.params = layout(reference)
        self.size = sum(p.size for p in self.params)
        self.reference = bytes(b"".join(_encode(p, _value(reference, p.section, p.name))
                                        for p in self.params))
        self.working = bytearray(self.reference)
        self.working_cal = reference
        self.writes = 0                 # accepted writes
        self.refused = 0

    def page(self, page: int) -> bytes:
        return bytes(self.working) if page == WORKING_PAGE else self.reference

    def calibration(self, page: int) -> tcal.Calibration:
        return self.working_cal if page == WORKING_PAGE else self.reference_cal

    def contains(self, address: int, n: int) -> bool:
        return CAL_BASE <= address and address + n <= CAL_BASE + self.size

    def read(self, page: int, address: int, n: int) -> bytes:
        off = address - CAL_BASE
        return (self.working if page == WORKING_PAGE else self.reference)[off:off + n]

    def params_at(self, offset: int, n: int) -> list[Param]:
        return [p for p in self.params if p.offset < offset + n and offset < p.offset + p.size]

    def write(self, address: int, data: bytes) -> tcal.Calibration:
        """Write ``data`` at ``address`` of the working page if the result is a valid
        calibration; return the calibration it makes. Raises ImageError (nothing written)."""
        if not self.contains(address, len(data)):
            raise ImageError(None, f"{len(data)} bytes at {address:#x} are outside the calibration "
                                   f"segment {CAL_BASE:#x}..{CAL_BASE + self.size - 1:#x}", "range")
        off = address - CAL_BASE
        new = bytearray(self.working)
        new[off:off + len(data)] = data
        try:
            cal = self._calibration_of(new, self.params_at(off, len(data)))
        except ImageError:
            self.refused += 1
            raise
        self.working, self.working_cal = new, cal
        self.writes += 1
        return cal

    def _calibration_of(self, page: bytes, touched: list[Param]) -> tcal.Calibration:
        """The calibration of ``page``: the decoded values of the parameters whose bytes
        differ from the reference page, the exact reference values of the others."""
        raw = to_raw(self.working_cal)
        ref = self.reference
        for p in self.params:
            chunk = bytes(page[p.offset:p.offset + p.size])
            if p in touched or chunk != ref[p.offset:p.offset + p.size]:
                value = (_decode(p, chunk) if chunk != ref[p.offset:p.offset + p.size]
                         else _value(self.reference_cal, p.section, p.name))
                if isinstance(value, float) and not math.isfinite(value):
                    raise ImageError(p.key, f"must be finite, got {value!r}")
                if isinstance(value, tuple):
                    if not all(math.isfinite(v) for v in value):
                        raise ImageError(p.key, "every entry must be finite")
                    value = list(value)
                (raw if not p.section else raw[p.section])[p.name] = value
        try:
            return tcal.validate(raw, source=self.reference_cal.source)
        except tcal.CalibrationError as e:
            raise ImageError(e.key, e.reason, "range") from None

    def copy_reference_to_working(self) -> None:
        self.working = bytearray(self.reference)
        self.working_cal = self.reference_cal

    def to_toml(self, page: int = WORKING_PAGE) -> str:
        """The page as a calibration TOML that ``load_calibration`` (``hil run
        --calibration``) takes: every key, with the schema's text as a comment."""
        return to_toml(self.calibration(page), header=(
            "TCU calibration saved from the XCP working page (tcu.xcp); "
            f"started from {self.reference_cal.source or 'the shipped calibration'}"
            if page == WORKING_PAGE else "TCU calibration: the XCP reference page"))


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    return str(int(v))


def to_toml(cal: tcal.Calibration, header: str = "") -> str:
    """Any Calibration as TOML in schema order (``load_calibration`` gives it back equal)."""
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    for section, keys in tcal.SCHEMA.items():
        if section:
            lines += ["", f"[{section}]"]
        for name, (_, _, _, text) in keys.items():
            lines.append(f"{name} = {_toml_value(_value(cal, section, name))}"
                         + (f"    # {' '.join(text.split())}" if text else ""))
    return "\n".join(lines) + "\n"
