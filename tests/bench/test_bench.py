"""tools.bench on a tiny budget: bench.json has every headline value, each of
them positive and sane (never a speed threshold: this machine is shared and noisy)."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from tools import bench

ROOT = Path(__file__).resolve().parents[2]


def _positive(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    proc = subprocess.run([sys.executable, "-m", "tools.bench", "--tiny", "--out", str(out)],
                          cwd=str(ROOT), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return json.loads((out / "bench.json").read_text()), proc.stdout


def test_table_printed(result):
    _, stdout = result
    for name in ("plant_only_rt", "lockstep_inproc_rt", "lockstep_hub_rt", "realtime period dev",
                 "busload measured", "RSS start"):
        assert name in stdout


def test_named_values_present_and_positive(result):
    res, _ = result
    s = res["summary"]
    for key in ("plant_only_rt", "lockstep_inproc_rt", "lockstep_inproc_local_rt", "lockstep_hub_rt",
                "lockstep_hub_norec_rt",
                "rss_mb_start", "rss_mb_end"):
        assert _positive(s[key]), key
    j = s["realtime_jitter_ms"]
    for key in ("p50", "p99", "max"):
        assert isinstance(j[key], float) and 0 <= j[key] < 1000, (key, j)
    assert j["p50"] <= j["p99"] <= j["max"]
    assert isinstance(j["overruns"], int) and j["overruns"] >= 0
    assert isinstance(j["late_frames"], int) and j["late_frames"] >= 0
    for k, v in s["round_trip_ms"].items():
        assert _positive(v), k
        assert _positive(s["round_trip_limit_rt"][k]), k
    assert set(s["round_trip_ms"]) == {"virtual_without_recorder", "virtual_with_recorder",
                                       "local_without_recorder", "local_with_recorder",
                                       "hub_without_recorder", "hub_with_recorder"}


def test_runs_ended_cleanly(result):
    res, _ = result
    for key in ("with_recorder", "without_recorder"):
        assert all(codes == [0, 0] for codes in res["lockstep_hub"][key]["exit_codes"])
    assert res["realtime"]["exit_codes"] == [0, 0]
    assert res["realtime"]["tcu_cycles"] > 0.8 * res["realtime"]["duration_s"] / 0.01
    # every frame sent in real time was received, up to the last one the receiver got
    # (the answers after the plant's STOP, cut off by its end, are the tail: by frame order)
    for way in ("frames_plant_to_tcu", "frames_tcu_to_plant"):
        f = res["realtime"][way]
        assert f["frames"] > 0.8 * res["realtime"]["duration_s"] / 0.01, (way, f)
        assert f["not_received"] == 0, (way, f)


def test_busload_measured_close_to_computed(result):
    res, _ = result
    bl = res["busload"]
    assert bl["measured_pct"] is not None
    # the trace carries exactly the DBC's frames at the DBC's rates
    assert abs(bl["measured_pct"] - bl["computed_pct"]) < 2.0
    assert 0 < bl["measured_exact_stuffing_pct"] <= bl["measured_pct"]
    for name, m in bl["per_message"].items():
        assert m["measured_per_s"] == pytest.approx(m["dbc_per_s"], rel=0.1), name


def test_machine_recorded(result):
    res, _ = result
    assert res["machine"]["nproc"] >= 1
    assert res["machine"]["python"]


def test_exact_frame_bits_bounds():
    from tools.busload import frame_bits
    # stuffing is never more than the worst case, never less than none
    for fid, data in ((0x010, bytes(8)), (0x7FF, b"\xff" * 8), (0x123, bytes(range(8))),
                      (0x000, b"\x00\xff" * 4)):
        bits = bench.exact_frame_bits(fid, data)
        assert frame_bits(8, stuffing=False) <= bits <= frame_bits(8)
    # all zeros: the stuff bit after every 5 equal bits (a long run of dominant bits)
    assert bench.exact_frame_bits(0x000, bytes(8)) > frame_bits(8, stuffing=False) + 10


def test_drive_scenario_loads():
    from plant import scenario
    sc = scenario.from_dict(__import__("tomllib").loads(bench.drive_scenario_toml(65.0)))
    assert sc.duration_s == 65.0
    assert sc.pedal(5.0) == 1.0 and sc.pedal(20.0) == 0.0      # pedal 0..1
    assert sc.brake_pressure_bar(20.0) > 0 and sc.brake_pressure_bar(35.0) == 0.0


def test_inproc_buses_give_the_same_trace(result):
    res, _ = result
    assert res["lockstep_inproc"]["trace_identical"] is True
    assert res["lockstep_inproc"]["frames_per_run"] > 0


def test_lost_frames_are_judged_by_frame_order_not_by_time():
    """A frame sent after the last one the receiver got is the tail (cut off by its end),
    however late it arrived; one missing before it is lost."""
    from tools.bench import _late_frames
    cyc = {1: 0.01, 2: 0.01}
    tx = [(0.00, 1), (0.00, 2), (0.01, 1), (0.01, 2), (0.02, 1), (0.02, 2)]
    everything_but_the_last_cycle = [(0.001, 1), (0.001, 2), (0.011, 1), (0.011, 2)]
    r = _late_frames(tx, everything_but_the_last_cycle, cyc)
    assert (r["not_received"], r["tail"], r["frames"], r["late"]) == (0, 2, 4, 0)
    # id 2 of the second cycle never came, id 1 of the third did (late): that one is lost,
    # id 2 of the third cycle, sent after the last frame received, is the tail
    r = _late_frames(tx, [(0.001, 1), (0.001, 2), (0.011, 1), (0.035, 1)], cyc)
    assert (r["not_received"], r["tail"], r["late"]) == (1, 1, 1)
