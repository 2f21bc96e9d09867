"""Measurement files : lockstep traces on the simulated time axis,
``--log-format mf4`` (the bus through python-can's MF4Writer, and a decoded MDF4 with the
DBC's signals and the plant's truth), each read back."""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import can
import numpy as np
import pytest

from hil import runner
from hil.report import load_truth
from hil.trace import CYCLE_S, SimClock, decode_trace

pytest.importorskip("asammdf")


def _run(tmp_path: Path, transport: str) -> Path:
    out = tmp_path / transport
    res = runner.run(runner.RunOptions(scenario="one_upshift", transport=transport, out=str(out),
                                       quiet=True, plot=False, log_format="mf4"))
    assert res.code == 0, res.message
    return out


def _check_time_axis(out: Path) -> float:
    """Every frame of trace.log at t0 + its decoded simulated time; returns t0."""
    frames = list(can.LogReader(str(out / "trace.log")))
    t0 = frames[0].timestamp
    ts = np.array([m.timestamp for m in frames])
    assert np.all(np.diff(ts) >= 0)
    # the span is the simulated time (3 s and the STOP cycle), not the wall time of the run
    assert ts[-1] - t0 == pytest.approx(3.0 + CYCLE_S, abs=1e-4)
    dec = decode_trace(out / "trace.log", drop_repeats=False)
    by_id = defaultdict(list)
    for m in frames:
        by_id[m.arbitration_id].append(m.timestamp - t0)
    from hil.trace import load_db
    db = load_db()
    for fid, times in by_id.items():
        series = dec.messages[db.get_message_by_frame_id(fid).name]
        assert np.allclose(times, series.t, atol=1e-5), hex(fid)
    return t0


def test_virtual_run_writes_mdf4_files_that_read_back(tmp_path):
    out = _run(tmp_path, "virtual")
    _check_time_axis(out)
    # trace.mf4: the same frames, the same time stamps (python-can's reader)
    log = list(can.LogReader(str(out / "trace.log")))
    mf4 = list(can.MF4Reader(str(out / "trace.mf4")))
    assert len(mf4) == len(log) > 2000
    for a, b in zip(log, mf4):
        assert (a.arbitration_id, bytes(a.data)) == (b.arbitration_id, bytes(b.data))
        assert b.timestamp == pytest.approx(a.timestamp, abs=1e-5)
    # decoded.mf4: the DBC's signals with units, the plant's truth with units
    from asammdf import MDF
    dec = decode_trace(out / "trace.log")
    truth = load_truth(out / "plant.csv")
    with MDF(str(out / "decoded.mf4")) as mdf:
        groups = [g.channel_group.acq_name for g in mdf.groups]
        assert "TCU_Status" in groups and "plant" in groups
        sp = mdf.get("EngineSpeed")
        assert sp.unit == "rpm"
        assert np.allclose(sp.samples, dec.messages["ECU_Engine1"]["EngineSpeed"])
        assert np.allclose(sp.timestamps, dec.messages["ECU_Engine1"].t)
        ph = mdf.get("ShiftPhase")
        assert set(np.unique(ph.samples).astype(int)) >= {0, 1, 3}          # DRIVE, HANDOVER, SYNC
        echo = mdf.get("TCU_Status.SyncEcho")                               # shared names: Message.Signal
        assert np.allclose(echo.samples, dec.messages["TCU_Status"]["SyncEcho"])
        ne = mdf.get("n_e_rpm")
        assert ne.unit == "rpm" and np.allclose(ne.samples, truth["n_e_rpm"])
        assert mdf.get("a_mps2").unit == "m/s^2"
        assert ne.timestamps[-1] == pytest.approx(3.0)


def test_a_run_over_the_hub_is_stamped_with_simulated_time_too(tmp_path):
    out = _run(tmp_path, "hub")
    _check_time_axis(out)
    assert len(list(can.MF4Reader(str(out / "trace.mf4")))) == len(list(can.LogReader(str(out / "trace.log"))))


def _sync(k: int, state: int = 1) -> can.Message:
    d = bytearray(8)
    d[1] = state << 6
    d[2:6] = k.to_bytes(4, "little")
    d[7] = k & 0xFF                    # frames of different cycles differ
    return can.Message(arbitration_id=0x010, data=bytes(d), is_extended_id=False)


def _status(echo: int) -> can.Message:
    d = bytearray(8)
    d[6:8] = (echo & 0xFFFF).to_bytes(2, "little")
    return can.Message(arbitration_id=0x200, data=bytes(d), is_extended_id=False)


def _sensor(k: int) -> can.Message:
    return can.Message(arbitration_id=0x110, data=bytes([k & 0xFF] * 8), is_extended_id=False)


def test_the_sim_clock_follows_the_decoder_rule():
    c = SimClock(100.0)
    t = [c.stamp(m) for m in (_sensor(0), _sync(0, 0), _status(0), _sensor(1), _sync(1), _status(1))]
    assert t == pytest.approx([100.0, 100.0, 100.0, 100.01, 100.01, 100.01])
    # a lockstep retry (cycle 1 sent again byte for byte) keeps its time: no step back
    assert c.stamp(_sensor(1)) == pytest.approx(100.01)
    # the TCU on its own clock after the plant went silent: its echo counts on
    assert c.stamp(_status(5)) == pytest.approx(100.05)
    # 16-bit echo wrap near a large step counter
    c2 = SimClock(0.0)
    c2.stamp(_sync(70000))
    assert c2.stamp(_status(70000)) == pytest.approx(700.0)
    # STOP (carries k + 1) is stamped at its counter and moves nothing
    assert c2.stamp(_sync(70001, 2)) == pytest.approx(700.01)
    assert c2.stamp(_sensor(3)) == pytest.approx(700.01)
    # a frame outside the contract (a UDS response) at the latest stamp: never a step back
    c3 = SimClock(0.0)
    c3.stamp(_sync(4))
    uds = can.Message(arbitration_id=0x7E9, data=bytes(8), is_extended_id=False)
    assert c3.stamp(uds) == pytest.approx(0.04)
    assert c3.stamp(_status(4)) == pytest.approx(0.04)
