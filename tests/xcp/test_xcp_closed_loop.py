"""The slave in the closed loop (in one process, lockstep): DAQ never changes a cycle;
a calibration written mid-run takes effect at a cycle boundary; writes need the key."""
import math
import struct
from collections import defaultdict

import pytest

from tcu.xcp import slave as xs
from tools.xcp_demo import SIGNALS

from loop import run
from xcp_helpers import Raw, decode_cycle, pack_odts, start_daq

RPM = 2 * math.pi / 60


def _series(res, odts):
    by_k = defaultdict(list)
    for k, p in res.dto:
        by_k[k].append(p)
    return {k: decode_cycle(odts, pk) for k, pk in sorted(by_k.items())}


def _shift_starts(series):
    """(k, gear from, gear to, engine speed rpm) where the target gear leaves the current one."""
    out, prev = [], None
    for k, (ts, v) in series.items():
        shifting = v["out.target_gear"] != v["out.current_gear"]
        if shifting and not prev and v["out.target_gear"] > v["out.current_gear"]:
            out.append((k, v["out.current_gear"], v["out.target_gear"], v["in.omega_e"] / RPM))
        prev = shifting
    return out


@pytest.fixture(scope="module")
def baseline():
    return run("full_acceleration", with_xcp=False)


@pytest.fixture(scope="module")
def with_daq():
    odts = pack_odts(SIGNALS)

    def step(k, m):
        if k == 0:
            raw = Raw(m)
            raw.connect()
            start_daq(raw, odts)
    return run("full_acceleration", with_xcp=True, master_step=step), odts


def test_daq_of_20_signals_changes_no_frame_of_the_tcu(baseline, with_daq):
    res, odts = with_daq
    assert len(odts) == 9
    assert res.tcu_frames == baseline.tcu_frames         # every TCU frame, byte for byte
    assert len(res.tcu_frames) == 3 * 951               # 9.5 s of full_acceleration


def test_daq_packets_every_cycle_with_simulated_time(with_daq):
    res, odts = with_daq
    series = _series(res, odts)
    ks = sorted(series)
    assert ks == list(range(1, ks[-1] + 1))               # from the cycle after the start, every one
    for k in ks[:50] + ks[-50:]:
        ts, v = series[k]
        assert ts == k * 10_000                            # us of simulated time: cycle k at k x 10 ms
    gears = [v["out.current_gear"] for _, v in series.values()]
    assert max(gears) >= 4                                # the run shifts up to 4th
    starts = _shift_starts(series)
    assert [(a, b) for _, a, b, _ in starts][:3] == [(1, 2), (2, 3), (3, 4)]
    for _, _, _, rpm in starts[:3]:
        assert 3400 < rpm < 3700                          # 3500 rpm at full load (section 6)


def test_upshift_speed_changed_mid_run_moves_the_next_shift(with_daq):
    _, odts = with_daq
    state = {"done": False, "refused": None, "at": None}
    up = next(p for p in xs_image_params() if p.key == "schedule.upshift_rpm")

    def step(k, m):
        raw = Raw(m)
        if k == 0:
            raw.connect()
            start_daq(raw, odts)
            return
        if state["done"] or not m.daq:
            return
        _, v = decode_cycle(odts, [p for kk, p in m.daq if kk == k])
        if v["out.current_gear"] == 2 and v["out.target_gear"] == 2:
            # locked: every write refused, nothing changes
            r = raw.download(up.address, struct.pack("<f", 3000.0))
            state["refused"] = r[1] if r[0] == 0xFE else None
            raw.unlock()
            for i in range(up.count):
                assert raw.download(up.address + 4 * i, struct.pack("<f", 3000.0))[0] == 0xFF
            state["done"], state["at"] = True, k

    res = run("full_acceleration", with_xcp=True, master_step=step)
    assert state["refused"] == xs.ERR_ACCESS_LOCKED
    assert res.node.cal.schedule.upshift_rpm == (3000.0,) * 5
    starts = _shift_starts(_series(res, odts))
    assert starts[0][1:3] == (1, 2) and 3400 < starts[0][3] < 3700       # before the change
    after = [s for s in starts if s[0] > state["at"]]
    assert after[0][1:3] == (2, 3)
    assert 2950 < after[0][3] < 3150, after                              # the next shift at the new speed


def xs_image_params():
    from tcu import calibration as tcal
    from tcu.xcp.image import CalImage
    return CalImage(tcal.load_calibration()).params
