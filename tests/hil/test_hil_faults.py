"""Every fault scenario (plant/scenarios/fault_*.toml) through the real processes: the TCU
and the plant as child processes on the loopback hub, lockstep; a kill is a real SIGKILL
of the child. Each run must show the reaction its [expect] table states (hil/expect.py)
and the checks of every fault run (no clash, never two gears, nothing in the log lost),
and docs/faults.md must say what the run measured."""
from __future__ import annotations

import re
import signal

import pytest

from dbc.protocol import SENSOR_MESSAGES
from hil import runner

from plant import scenario as scn
from tools import fault_table

FAULT_SCENARIOS = fault_table.fault_scenarios()


def test_every_fault_kind_has_a_scenario():
    kinds = {}
    for n in FAULT_SCENARIOS:
        for f in scn.load(n).faults:
            kinds.setdefault(f.kind, set()).add(f.name or f.node or ",".join(f.messages))
    assert {"drop", "delay", "freeze_counter", "crc", "kill", "plant"} <= set(kinds)
    assert kinds["kill"] == {"tcu", "plant"}
    assert {"sleeve_stuck_12", "synchro_glazed_12", "acl_no_pressure",
            "engine_ignores_intervention"} <= kinds["plant"]
    # a burst of every sensor message at once (as many as the contract has)
    assert any(set(scn.load(n).faults[0].messages) == set(SENSOR_MESSAGES) for n in FAULT_SCENARIOS)


def _doc_rows() -> dict[str, str]:
    text = fault_table.DOC.read_text()
    table = text[text.index(fault_table.BEGIN):text.index(fault_table.END)]
    return {m.group(1): line for line in table.splitlines()
            if (m := re.match(r"\| `([a-z0-9_]+)` \|", line))}


def test_the_doc_table_has_one_row_per_fault_scenario():
    assert sorted(_doc_rows()) == sorted(FAULT_SCENARIOS)


@pytest.mark.parametrize("name", FAULT_SCENARIOS)
def test_fault_scenario_reaction(name, tmp_path):
    sc = scn.load(name)
    nvm = tmp_path / "tcu-nvm.json"
    # the UDS tester reads the running TCU's fault memory at 10 Hz throughout the run
    res, by_tester = fault_table.run_with_tester(runner.RunOptions(
        scenario=name, transport="hub", out=str(tmp_path), quiet=True, nvm=str(nvm)))
    assert res.report is not None, res.message
    checks = [c for c in res.report["targets"] if c["shift"] == "fault"]
    failed = [f"{c['target']}: {c['value']}" for c in checks if not c["pass"]]
    assert checks and not failed, f"{name}: " + "; ".join(failed)
    assert res.code == 0, res.message
    m = res.report["fault_reaction"]
    if sc.kills:
        k = sc.kills[0]
        victim = k.node
        assert res.report["exit_codes"][victim] == -signal.SIGKILL      # really killed
        assert res.report["killed"]["phase"] == k.at_phase
    # the DTC of the expected fault: read by the tester while the TCU ran, and in the
    # fault memory the TCU left in its NVM file (tools/fault_table.memory_after)
    dtcs = fault_table.memory_after(nvm)
    want = fault_table.expected_dtc(sc.expect.fault)
    if sc.kills and sc.kills[0].node == "tcu":
        from tcu import nvm as tnvm           # SIGKILL in the middle of the run: the file is whole
        assert nvm.exists() and tnvm.Nvm.open(nvm).problem is None
    else:
        if want is None:
            assert dtcs == [] and by_tester == {}, f"{name}: no fault expected: {dtcs}, tester {by_tester}"
        else:
            assert want in [d["code"] for d in dtcs], f"{name}: {want} not in {dtcs}"
            assert want in by_tester, f"{name}: the tester saw {by_tester}, not {want}"
    # the doc's row says what this run measured (lockstep: the same to the cycle)
    row = _doc_rows()[name]
    rerow = fault_table.table([{
        "scenario": name, "description": sc.description, "expect": sc.expect.to_dict(),
        "kill": sc.kills[0].to_dict() if sc.kills else None, "measured": m, "dtcs": dtcs,
        "checks": len(checks), "failed": [], "ok": True}]).splitlines()[-1]
    cells, recells = row.split(" | "), rerow.split(" | ")
    # scenario, fault, rule, detected as, DTC, detection time, reaction; recovery may differ
    # in a kill run by when the kill landed (the phase is the same, the cycle may not be)
    n = 7 if not sc.kills else 5
    assert cells[:n] == recells[:n], f"docs/faults.md is stale for {name}: run python -m tools.fault_table --write"


def _killed_at_a_time(name: str, tmp_path, t_s: float = 2.5) -> str:
    """A copy of the kill scenario ``name`` whose kill comes at the first frame at or
    after ``t_s`` simulated, whatever the TCU's phase (no at_phase)."""
    text = scn.resolve(name).read_text()
    assert 'at_phase = "SYNC"\n' in text and "t_start_s = 1.0\n" in text
    text = text.replace('at_phase = "SYNC"\n', "").replace("t_start_s = 1.0\n", f"t_start_s = {t_s}\n")
    path = tmp_path / f"{name}_at_{t_s:g}s.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("name", ["fault_kill_plant", "fault_kill_tcu"])
def test_a_kill_in_real_time(name, tmp_path):
    """The same kills with both processes on their own wall clocks (--realtime): the
    survivor notices by its own timeouts and reaches its safe state. The times are wall
    times on a shared machine, so here only what does not depend on the machine's load is
    asserted (the lockstep runs above assert the times). The kill comes at a simulated
    time (2.5 s, the bus's HIL_Sync), not at a phase: in real time on a loaded machine
    the TCU need not reach SYNC (a frame late by more than its 50 ms timeout puts it in
    LIMP before the shift), and a kill that never comes would fail for the machine's sake."""
    res = runner.run(runner.RunOptions(scenario=_killed_at_a_time(name, tmp_path), transport="hub",
                                       realtime=True, out=str(tmp_path / "out"), quiet=True))
    assert res.report is not None, res.message
    assert res.code == 0, res.message
    checks = [c for c in res.report["targets"] if c["shift"] == "fault"]
    timed = [c for c in checks if "within" in c["target"] or "every 10 ms" in c["target"]]
    failed = [f"{c['target']}: {c['value']}" for c in checks if not c["pass"] and c not in timed]
    assert len(checks) - len(timed) >= 8 and not failed, "; ".join(failed)
    assert res.report["killed"]["t_s"] >= 2.5
    m = res.report["fault_reaction"]
    if name == "fault_kill_plant":
        assert m.get("t_detect_s") is not None and m.get("t_safe_s") is not None
    else:
        assert m.get("ecu_release_s") is not None and m.get("acl_release_s") is not None


def test_the_recorder_says_its_kill_before_the_signal_goes(monkeypatch):
    """The supervisor that sees a child's SIGKILL exit must find that it was the
    scenario's kill: the recorder sets ``killed`` before it signals (set after it, a
    thread switch in between made a real-time fault_kill_tcu run report "tcu died")."""
    from types import SimpleNamespace
    rec = runner.Recorder(bus=None, writer=None)
    seen = []
    monkeypatch.setattr(runner.os, "kill", lambda pid, sig: seen.append((pid, sig, rec.killed)))
    fault = SimpleNamespace(t_start_s=2.5, at_phase=None, node="tcu")
    rec.kill_plan = (fault, {"tcu": SimpleNamespace(proc=SimpleNamespace(pid=4242)), "plant": None})
    rec.k = 249
    rec._maybe_kill()
    assert seen == [] and rec.killed is None               # before its time: nothing
    rec.k = 250
    rec._maybe_kill()
    assert len(seen) == 1 and seen[0][:2] == (4242, signal.SIGKILL)
    assert seen[0][2] is not None and seen[0][2]["node"] == "tcu" and seen[0][2]["t_s"] == 2.5

    def gone(pid, sig):
        raise ProcessLookupError
    rec2 = runner.Recorder(bus=None, writer=None)
    rec2.kill_plan, rec2.k = rec.kill_plan, 250
    monkeypatch.setattr(runner.os, "kill", gone)
    rec2._maybe_kill()
    assert rec2.killed is None                              # nothing was killed: nothing said
