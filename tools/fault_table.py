"""The fault table of docs/faults.md, measured: every ``fault_*`` scenario run through the
real processes (``hil run``: TCU and plant as child processes on the loopback hub, or
vcan0 where it exists, lockstep), its expected reaction checked (hil/expect.py), and one
row per scenario: fault, detection, detection time measured, reaction, recovery, and the
DTCs the TCU's fault memory holds after the run (``hil run --nvm``: the NVM file read
after the TCU ended; tcu/uds/dtc.py, docs/diag.md). During each run the UDS tester
(tools.diag) reads the running TCU's memory at 10 Hz: a row fails unless the tester saw
the expected fault's DTC and the file holds it.

    python -m tools.fault_table [--out DIR] [--write] [--transport auto|hub|socketcan]
                                [--only NAME ...]

``--write`` replaces the table between the markers in docs/faults.md. Exit 1 if a
scenario's expectation fails (its row says FAIL).
"""
from __future__ import annotations

from canbus import cli
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "faults.md"
BEGIN = "<!-- BEGIN FAULT TABLE (python -m tools.fault_table --write) -->"
END = "<!-- END FAULT TABLE -->"

# how the TCU (or, for a killed TCU, the plant's ECUs) notices each fault: the rule, not
# the measurement (that is the next column)
DETECTION = {
    "TIMEOUT": "no valid frame of the message for 5 cycle times (50 ms; codec STALE)",
    "E2E": "E2E profile 2 counter/CRC failures, 5 in the leaky bucket (codec INVALID)",
    "SLEEVE_NOT_MOVING": "sleeve still in gear `supervision.t_sleeve_move` after the disengage command",
    "SYNC_TIMEOUT": "speed difference not under the engage threshold within the synchronisation time",
    "ACL_NOT_FOLLOWING": "ACL torque differs from its first-order expected response by `acl_tol` for `acl_time`",
    "TORQUE_INTERVENTION_IGNORED": "engine torque or the ECU's TqIntervState does not follow the request",
    "ECU": "plant: TCU_EngineTorqueReq / TCU_ActuatorReq stale for 5 cycle times (50 ms)",
    "NONE": "none needed: under the 50 ms message timeout the TCU uses the latest valid frame",
}


def _detection_rule(fault: str | None, kill_tcu: bool) -> str:
    if kill_tcu:
        return DETECTION["ECU"]
    if not fault:
        return "-"
    for key in ("TIMEOUT", "E2E"):
        if fault.startswith(key):
            return DETECTION[key]
    return DETECTION.get(fault, "-")


def expected_dtc(fault: str | None) -> str | None:
    """The DTC code the expected FaultCode sets (tcu/uds/dtc.py), None for none."""
    from tcu.uds import dtc as M
    if not fault or fault == "NONE":
        return None
    return M.BY_FAULT[int(M.F[fault])].code


def memory_after(nvm_path: Path) -> list[dict]:
    """The DTCs failed since the last clear in the NVM file a run left: code, name, status."""
    from tcu import nvm as tnvm
    from tcu.uds import dtc as M
    m = tnvm.Nvm.open(nvm_path)
    recs = m.section("dtc").get("records", {}) if m.problem is None else {}
    out = []
    for d in M.DTCS:
        r = recs.get(d.code)
        if r and r.get("status", 0) & M.TFSLC:
            out.append({"code": d.code, "name": d.name, "status": r["status"],
                        "bits": M.status_names(r["status"])})
    return out


AFTER_RUN_READ_S = 300.0   # generous: the tester's last read after the run, on a loaded machine


def run_with_tester(opts) -> tuple:
    """``runner.run(opts)`` while the UDS tester (tools.diag) reads the running TCU's fault
    memory at 10 Hz on the same bus (the hub of the run, or vcan0); the run's result and
    {DTC code: last status the tester saw}. The last read is made after the plant's end,
    while the TCU stays on the bus in its after-run (``RunOptions.after_run``): a fault of
    the run's last cycles is seen however fast the lockstep run went."""
    import threading
    from canbus.bus import choose_transport
    from canbus.hub import free_port
    from hil import runner
    from tcu.uds import dtc as M
    from tools import diag
    kind, cfg = choose_transport(opts.transport)
    if kind == "virtual":
        return runner.run(opts), {}
    if kind == "hub":
        opts.port = opts.port or free_port()
        iface, chan = "remote", f"ws://127.0.0.1:{opts.port}/"
    else:
        iface, chan = cfg.interface, cfg.channel
    import time
    ended, read_after_end = threading.Event(), threading.Event()
    t_end = [float("inf")]

    def after_run(tcu_alive) -> None:       # the runner's thread, once the plant has ended
        t_end[0] = time.monotonic()
        ended.set()
        while tcu_alive() and not read_after_end.wait(0.1):
            if time.monotonic() - t_end[0] > AFTER_RUN_READ_S:
                return

    def read_done(t_sent: float) -> None:
        if t_sent >= t_end[0]:
            read_after_end.set()

    opts.after_run = after_run
    box = {}
    th = threading.Thread(target=lambda: box.update(res=runner.run(opts)), name="fault-run")
    th.start()
    try:
        seen = diag.poll_dtcs(iface, chan, lambda: th.is_alive() and not read_after_end.is_set(),
                              read_done=read_done)
    finally:
        th.join()
    return box["res"], {M.dtc_code(n): st for n, st in seen.items()}


def _dtc_cell(row: dict) -> str:
    if row["kill"] and row["kill"]["node"] == "tcu":
        return "- (the TCU was killed)"
    found = row.get("dtcs") or []
    if not found:
        return "none"
    parts = []
    for d in found:
        st = d["status"]
        kind = "confirmed" if st & 0x08 else "pending" if st & 0x04 else "stored"
        parts.append(f"{d['code']} {kind}" + (", lamp" if st & 0x80 else ""))
    return "; ".join(parts)


def _ms(v) -> str:
    return "-" if v is None else f"{v * 1e3:.0f} ms"


def fault_scenarios() -> list[str]:
    from plant import scenario as scn
    return [n for n in scn.list_scenarios() if n.startswith("fault_")
            and scn.load(n).expect is not None]


def run_all(out: Path, transport: str = "auto", only: list[str] | None = None,
            quiet: bool = False) -> list[dict]:
    from hil import runner
    from plant import scenario as scn
    rows = []
    for name in only or fault_scenarios():
        sc = scn.load(name)
        nvm = out / name / "tcu-nvm.json"
        nvm.unlink(missing_ok=True)                     # a fresh fault memory for each run
        res, by_tester = run_with_tester(runner.RunOptions(scenario=name, transport=transport,
                                                           out=str(out / name), quiet=True, nvm=str(nvm)))
        r = res.report or {}
        checks = [c for c in r.get("targets", []) if c.get("shift") == "fault"]
        failed = [c for c in checks if not c["pass"]]
        dtcs = memory_after(nvm)
        want = expected_dtc(sc.expect.fault if sc.expect else None)
        if want and not (sc.kills and sc.kills[0].node == "tcu"):
            if want not in [d["code"] for d in dtcs]:
                failed.append({"target": f"DTC {want} in the fault memory", "value": [d["code"] for d in dtcs]})
            if want not in by_tester:
                failed.append({"target": f"DTC {want} read by the tester", "value": sorted(by_tester)})
        row = {"scenario": name, "description": sc.description, "code": res.code,
               "expect": sc.expect.to_dict() if sc.expect else {},
               "kill": sc.kills[0].to_dict() if sc.kills else None,
               "measured": r.get("fault_reaction") or {}, "checks": len(checks),
               "failed": [f"{c['target']} ({c['value']})" for c in failed], "dtcs": dtcs,
               "ok": res.code == 0 and bool(checks) and not failed}
        rows.append(row)
        if not quiet:
            print(f"{name:28} {'PASS' if row['ok'] else 'FAIL'}  {len(checks) - len(failed)}/{len(checks)} checks"
                  + ("" if not failed else "; " + "; ".join(row["failed"][:3])), flush=True)
    return rows


def _reaction(row: dict) -> str:
    e = row["expect"]
    m = row["measured"]
    if row["kill"] and row["kill"]["node"] == "tcu":
        return (f"engine ECU back to the driver's torque after {_ms(m.get('ecu_release_s'))}; ACL under 2 Nm "
                f"after {_ms(m.get('acl_release_s'))}, its pressure vented after {_ms(m.get('acl_vented_s'))}; main clutch closed by its spring, sleeves stay (checked)")
    if e.get("fault") == "NONE":
        return "none: the shifts complete on the late / missing frames"
    parts = []
    if e.get("phase"):
        parts.append("/".join(e["phase"]) + (" (LimpMode)" if e.get("limp") else "")
                     + f" after {_ms(m.get('safe_s'))}")
    if "LIMP" in (e.get("phase") or []):
        parts.append("no torque request, ACL released, " + (
            f"gear {m['safe_gear']} held" if m.get("safe_gear") else "neutral (the shift was interrupted)"))
    if e.get("strategy"):
        parts.append(f"then conventional {e['strategy'].upper()} shifts")
    return "; ".join(parts) or "-"


def _recovery(row: dict) -> str:
    m = row["measured"]
    e = row["expect"]
    if row["kill"]:
        return "none: the run is over (the survivor ends with exit code 2, peer lost)"
    if e.get("fault") == "NONE":
        return "-"
    t_rec, t_clr = m.get("t_recovered_s"), m.get("t_cleared_s")
    end = f"ends in {m.get('end_phase')}, gear {m.get('end_gear')}"
    if t_rec is None:
        return f"held to the end of the run ({end})"
    s = f"left the safe state at {t_rec:.2f} s"
    if t_clr is not None:
        s += f" (fault cleared at {t_clr:.2f} s)"
    if m.get("recovery_s") is not None:
        s += f"; DRIVE {_ms(m['recovery_s'])} after the clearing"
    return s + f"; {end}"


def table(rows: list[dict]) -> str:
    L = ["| scenario | fault injected | detection | detected as | DTC (fault memory after the run) "
         "| detection time (measured) | reaction (measured) | recovery | checks |",
         "|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        e, m = row["expect"], row["measured"]
        kill_tcu = bool(row["kill"] and row["kill"]["node"] == "tcu")
        det_as = "plant ECU / GBX timeouts" if kill_tcu else (e.get("fault") or "-")
        if kill_tcu:
            det_t = _ms(m.get("ecu_release_s"))
        elif e.get("fault") == "NONE":
            det_t = "-"
        else:
            det_t = _ms(m.get("detection_s"))
            if e.get("detect_within_s") is not None:
                det_t += f" (limit {_ms(e['detect_within_s'])})"
        checks = f"{row['checks'] - len(row['failed'])}/{row['checks']}" + ("" if row["ok"] else " FAIL")
        L.append(f"| `{row['scenario']}` | {row['description']} | {_detection_rule(e.get('fault'), kill_tcu)} "
                 f"| {det_as} | {_dtc_cell(row)} | {det_t} | {_reaction(row)} | {_recovery(row)} | {checks} |")
    return "\n".join(L)


def write_doc(rows: list[dict], doc: Path = DOC) -> None:
    text = doc.read_text()
    i, j = text.index(BEGIN) + len(BEGIN), text.index(END)
    doc.write_text(text[:i] + "\n" + table(rows) + "\n" + text[j:])


def main(argv: list[str] | None = None) -> int:
    ap = cli.ArgumentParser(prog="python -m tools.fault_table", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="hil-out/faults", help="run directories (default hil-out/faults)")
    ap.add_argument("--write", action="store_true", help="replace the table in docs/faults.md")
    ap.add_argument("--transport", choices=("auto", "hub", "socketcan"), default="auto",
                    help="auto: vcan0 if it exists, else the loopback hub (the kills need two processes)")
    ap.add_argument("--only", nargs="*", default=None, metavar="NAME", help="these scenarios only")
    args = ap.parse_args(argv)
    from plant import scenario as scn
    for n in args.only or []:
        try:
            scn.load(n)
        except scn.ScenarioError as e:
            print(f"fault_table: {e}", file=sys.stderr)
            return 2
    out = Path(args.out)
    rows = run_all(out, args.transport, args.only)
    out.mkdir(parents=True, exist_ok=True)
    (out / "faults.json").write_text(json.dumps(rows, indent=1) + "\n")
    print(table(rows))
    if args.write:
        write_doc(rows)
        print(f"wrote {DOC.relative_to(ROOT)}")
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
