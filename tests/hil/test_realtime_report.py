"""Honest real-time figures: canbus.rtloop's counters, the line
the nodes print, and the report's verdict."""
from __future__ import annotations

import gc

from canbus import rtloop
from hil.report import realtime_verdict


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_late_cycles_are_counted_and_named_by_their_time():
    st = rtloop.RtStats(Clock())
    st.woke(0.002, 0.10)
    st.woke(0.042, 2.52)              # a 40 ms stall
    st.woke(0.0101, 2.53)
    d = st.as_dict()
    assert (d["cycles"], d["overruns"], d["max_late_ms"]) == (3, 2, 42.0)
    assert d["late_cycles"] == [(2.52, 42.0), (2.53, 10.1)]


def test_a_periodic_frame_overdue_by_more_than_a_period_counts_once():
    clk = Clock()
    st = rtloop.RtStats(clk)
    periods = {"GBX_Speeds": 0.01}
    st.frame("GBX_Speeds", 0.0, 0.01)
    for t in (0.019, 0.024):
        st.check_frames(t, periods)
    assert st.late_frames == 0                    # one tick without a new sample: jitter
    for t in (0.026, 0.03, 0.04):
        st.check_frames(t, periods)
    assert st.late_frames == 1
    st.frame("GBX_Speeds", 0.045, 0.01)
    st.frame("ECU_Engine2", 0.0, 0.02)
    st.frame("ECU_Engine2", 0.04, 0.02)           # 40 ms of a 20 ms frame: less than 45 of 10
    assert (st.as_dict()["worst_frame_gap_ms"], st.worst_frame) == (45.0, "GBX_Speeds")
    st.check_frames(0.075, periods)
    assert st.late_frames == 2


def test_the_line_round_trips_and_prepare_releases_the_collector():
    st = rtloop.RtStats(Clock())
    st.start("test", say=lambda s: None)
    try:
        assert not gc.isenabled() and st.granted["gc_frozen"]
    finally:
        st.stop()
    assert gc.isenabled()
    gc.unfreeze()
    st.woke(0.02, 1.0)
    got = rtloop.parse_line("tcu: " + st.line())
    assert got["overruns"] == 1 and got["late_cycles"] == [[1.0, 20.0]]
    assert rtloop.parse_line("tcu: plant sent STOP") is None


def test_verdict_names_who_and_when():
    ok, why = realtime_verdict({"tcu": {"overruns": 0, "late_frames": 0},
                                "plant": {"overruns": 0, "late_frames": 0}})
    assert ok and why == []
    ok, why = realtime_verdict({
        "tcu": {"overruns": 7, "max_late_ms": 44.0, "late_cycles": [[2.52, 44.0]], "late_frames": 3,
                "worst_frame_gap_ms": 52.0, "worst_frame": "GBX_Speeds"},
        "plant": {"overruns": 0, "late_frames": 0}})
    assert not ok
    assert why[0] == "tcu woke more than one cycle late 7 times (max 44 ms; t=2.52 s (44 ms))"
    assert why[1].startswith("tcu missed a periodic frame for more than 2.5 periods 3 times")
    assert "GBX_Speeds" in why[1]
    assert realtime_verdict(None) == (False, ["no real-time figures from the processes"])
