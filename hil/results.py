"""The report of a run as typed objects, for scripts: :class:`Report` is the content of
report.json (a ``dict``, so ``report["shifts"]`` and ``json.dumps(report)`` work as
before) with typed views: ``report.shifts`` (:class:`Shift`), ``report.targets``
(``hil.expect.Check``), ``report.provenance`` (``hil.provenance.Provenance``),
``report.passed``. ``hil.run(...)`` returns it in ``RunResult.report``;
``Report.load(DIR)`` reads a run's report.json.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from hil.expect import Check
from hil.provenance import Provenance


@dataclass(frozen=True)
class Shift:
    """One shift of the report (docs/hil.md, The report: the definitions)."""
    from_gear: int
    to_gear: int
    kind: str                               # upshift | downshift | abort | to_neutral | ...
    strategy: str
    t_start_s: float
    t_end_s: float
    duration_s: float
    complete: bool
    phases: tuple[str, ...] = ()
    phase_durations_s: dict[str, float] = field(default_factory=dict)
    signal_source: str | None = None        # plant | bus
    n_e_start_rpm: float | None = None      # the shift speed
    load: str | None = None                 # power_on | coast | braking
    gearless_s: float | None = None
    min_accel_gearless_mps2: float | None = None
    mean_accel_gearless_mps2: float | None = None
    min_accel_mps2: float | None = None
    peak_jerk_mps3: float | None = None
    acl_energy_J: float | None = None
    clutch_energy_J: float | None = None
    engage_slip_rpm: float | None = None
    t_engage_s: float | None = None
    clash: bool | None = None

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Shift":
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        kw["phases"] = tuple(kw.get("phases") or ())
        return cls(**kw)


class Report(dict):
    """report.json of one run, with typed views (module docstring)."""

    @classmethod
    def load(cls, run_dir: str | Path) -> "Report":
        return cls(json.loads((Path(run_dir) / "report.json").read_text()))

    @property
    def scenario(self) -> str | None:
        return self.get("scenario")

    @property
    def strategy(self) -> str | None:
        return self.get("strategy")

    @property
    def sim_time_s(self) -> float:
        return float(self.get("sim_time_s") or 0.0)

    @property
    def shifts(self) -> tuple[Shift, ...]:
        return tuple(Shift.from_dict(s) for s in self.get("shifts") or ())

    @property
    def upshifts(self) -> tuple[Shift, ...]:
        """The complete upshifts."""
        return tuple(s for s in self.shifts if s.kind == "upshift" and s.complete)

    @property
    def targets(self) -> tuple[Check, ...]:
        return tuple(Check(c["shift"], c["target"], c["value"], bool(c["pass"])) for c in self.get("targets") or ())

    @property
    def failed(self) -> tuple[Check, ...]:
        return tuple(c for c in self.targets if not c.passed)

    @property
    def passed(self) -> bool:
        """Every target and check of the run passed (what ``hil run --check`` asks)."""
        return not self.failed

    @property
    def provenance(self) -> Provenance | None:
        p = self.get("provenance")
        return Provenance.from_dict(p) if p else None
