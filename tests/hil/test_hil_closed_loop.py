"""The closed loop: in one process on python-can ``virtual`` (fast), and end to end with
two real processes over the loopback hub (the targets of issue 5, point 6).

The full-acceleration run over the hub is made once per session (module fixture) and
shared by the tests that read it."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import needs_loop

ROOT = Path(__file__).resolve().parents[2]
UPSHIFT_PHASES = ["HANDOVER", "DISENGAGE", "SYNC", "ENGAGE", "RELEASE"]

pytestmark = needs_loop


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    for k in ("CAN_INTERFACE", "CAN_CHANNEL"):
        env.pop(k, None)
    return env


@pytest.fixture(scope="module")
def hub_run(tmp_path_factory):
    """`python -m hil run` (full acceleration, default) over the hub: two child processes."""
    out = tmp_path_factory.mktemp("full_accel_hub")
    r = subprocess.run([sys.executable, "-m", "hil", "run", "--transport", "hub", "--out", str(out)],
                       cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=240)
    return out, r


def test_hub_run_completes_with_all_files(hub_run):
    out, r = hub_run
    assert r.returncode == 0, r.stdout + r.stderr
    for f in ("trace.log", "report.json", "report.md", "plot.png", "plant.csv", "events.json",
              "plant.log", "tcu.log"):
        assert (out / f).is_file(), f
    rep = json.loads((out / "report.json").read_text())
    assert rep["transport"] == "hub" and rep["mode"] == "lockstep"
    assert rep["scenario"] == "full_acceleration"
    assert rep["exit_codes"] == {"tcu": 0, "plant": 0}
    assert "targets:" in r.stdout            # the one-screen summary


def test_hub_run_upshifts_1_to_4(hub_run):
    out, _ = hub_run
    rep = json.loads((out / "report.json").read_text())
    ups = [(s["from_gear"], s["to_gear"]) for s in rep["shifts"] if s["kind"] == "upshift"]
    assert ups[:3] == [(1, 2), (2, 3), (3, 4)], rep["shifts"]


def test_hub_run_meets_the_targets_of_point_6(hub_run):
    out, _ = hub_run
    rep = json.loads((out / "report.json").read_text())
    ups = [s for s in rep["shifts"] if s["kind"] == "upshift"]
    assert ups
    failed = [c for c in rep["targets"] if not c["pass"]]
    assert not failed, json.dumps(failed, indent=1)
    for s in ups:
        assert s["min_accel_gearless_mps2"] >= 0.7
        assert s["duration_s"] <= 0.6
        assert s["engage_slip_rpm"] <= 30.0
        assert s["clash"] is False


def test_trace_decodes_every_upshift_phase_in_order(hub_run):
    """cantools decode of trace.log (the runner's own recording) shows the ACL upshift
    phases in order."""
    import cantools
    from dbc import DBC_PATH
    from hil.trace import read_frames
    out, _ = hub_run
    db = cantools.database.load_file(str(DBC_PATH))
    status = db.get_message_by_name("TCU_Status")
    phases = []
    for _, fid, data in read_frames(out / "trace.log"):
        if fid == status.frame_id:
            name = str(status.decode(data)["ShiftPhase"])
            if not phases or phases[-1] != name:
                phases.append(name)
    first = phases.index("HANDOVER")
    assert phases[first:first + 6] == UPSHIFT_PHASES + ["DRIVE"], phases[:20]


# ------------------------------------------------------------------ one process
def test_inproc_full_acceleration_and_determinism(tmp_path):
    """The same closed loop in one process on python-can virtual; two runs give identical
    decoded signal sequences (timestamps aside)."""
    from hil import inproc, report, scenario
    from hil.trace import signal_sequence
    sc = scenario.load("one_upshift")
    a = inproc.run(sc, out=tmp_path / "a")
    b = inproc.run(sc, out=tmp_path / "b")
    assert a.sim_time_s == pytest.approx(sc.duration_s)
    sa, sb = signal_sequence(tmp_path / "a" / "trace.log"), signal_sequence(tmp_path / "b" / "trace.log")
    assert len(sa) > 1000
    assert sa == sb
    r = report.build_report(tmp_path / "a")
    assert [(s["from_gear"], s["to_gear"]) for s in r["shifts"] if s["kind"] == "upshift"][:1] == [(1, 2)]


def test_hub_lockstep_is_deterministic_against_inproc(hub_run, tmp_path):
    """The two-process run over the hub decodes to the same signal sequence as the
    one-process run: lockstep makes the transport invisible."""
    from hil import inproc, scenario
    from hil.trace import signal_sequence
    out, r = hub_run
    assert r.returncode == 0
    inproc.run(scenario.load("full_acceleration"), out=tmp_path)
    assert signal_sequence(out / "trace.log") == signal_sequence(tmp_path / "trace.log")
