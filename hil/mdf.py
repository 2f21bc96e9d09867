"""A run as MDF4 files that measurement tools open (asammdf and the commercial ones).

    trace.mf4    the bus itself: every frame as an ASAM MDF4 bus-logging CAN_DataFrame,
                 written while the run goes by python-can's MF4Writer (hil.trace.TraceWriter)
    decoded.mf4  the DBC's signals, one channel group per message with the DBC's units and
                 comments, and the plant's truth channels (plant.csv, one group "plant"),
                 all on the simulated time axis in lockstep (0 = the run's first cycle)

Channel names are the DBC's signal names; a name that several messages share (CRC,
Counter, SyncEcho) is ``Message.Signal``. Truth channels keep plant.csv's names; the unit
is read from the name's suffix (``n_e_rpm`` -> rpm, ``a_mps2`` -> m/s^2).
"""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from hil.trace import decode_trace, load_db

TRUTH_UNITS = (("_rpm", "rpm"), ("_Nm", "Nm"), ("_mm", "mm"), ("_kph", "km/h"), ("_mps2", "m/s^2"),
               ("_mps", "m/s"), ("_bar", "bar"), ("_rad", "rad"), ("_J", "J"), ("_s", "s"),
               ("_C", "degC"), ("_deg", "deg"), ("_kg", "kg"), ("_pct", "%"))
TRUTH_GROUP = "plant"


def truth_unit(name: str) -> str:
    for suffix, unit in TRUTH_UNITS:
        if name.endswith(suffix):
            return unit
    return ""


def write_decoded(run_dir: str | Path, path: str | Path | None = None, dbc: str | Path | None = None) -> Path:
    """DIR/decoded.mf4 from DIR/trace.log (decoded with the DBC) and DIR/plant.csv."""
    from asammdf import MDF, Signal
    import cantools
    from hil.report import load_truth
    run_dir = Path(run_dir)
    path = Path(path) if path is not None else run_dir / "decoded.mf4"
    db = cantools.database.load_file(str(dbc)) if dbc else load_db()
    trace = decode_trace(run_dir / "trace.log", db)
    shared = Counter(s.name for m in db.messages if m.name in trace.messages for s in m.signals)
    mdf = MDF(version="4.10")
    for msg in db.messages:
        series = trace.messages.get(msg.name)
        if series is None or not len(series):
            continue
        sigs = []
        for s in msg.signals:
            name = s.name if shared[s.name] == 1 else f"{msg.name}.{s.name}"
            comment = s.comment if isinstance(s.comment, str) else ""
            sigs.append(Signal(samples=np.asarray(series[s.name], dtype=np.float64),
                               timestamps=np.asarray(series.t, dtype=np.float64), name=name,
                               unit=s.unit or "", comment=comment))
        mdf.append(sigs, acq_name=msg.name, comment=f"{msg.name} (0x{msg.frame_id:03X}), decoded with the DBC")
    truth = load_truth(run_dir / "plant.csv")
    if truth is not None and "t_s" in truth:
        t = np.asarray(truth["t_s"], dtype=np.float64)
        sigs = [Signal(samples=np.asarray(v, dtype=np.float64), timestamps=t, name=k, unit=truth_unit(k),
                       comment="plant truth (plant.csv)")
                for k, v in truth.items() if k != "t_s" and np.asarray(v).dtype.kind in "fiub"]
        if sigs:
            mdf.append(sigs, acq_name=TRUTH_GROUP, comment="the plant's true signals every 10 ms")
    mdf.save(str(path), overwrite=True)
    mdf.close()
    return path
