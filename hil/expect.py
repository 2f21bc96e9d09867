"""Checks of a fault run against the reaction its scenario expects ([expect], see
plant/scenario.py), and the checks every run with faults must pass.

Inputs are the run's files: trace.log (what was on the bus, decoded on the simulated
time axis of hil/trace.py), plant.csv (the plant's truth, written as it goes: a plant
killed with SIGKILL leaves every row up to its last cycle) and events.json (written at
the plant's end; a killed plant has none: its clash count is in plant.csv too).

Times (measured):
  t_ref      when the fault starts: ``faults[detect_from_fault].t_start_s``, or (a latent
             fault, ``detect_from_phase``) the first TCU cycle in that phase after it; for a kill,
             the simulated time of the last frame the killed node put on the bus (the
             plant: the expected fault's message; the TCU: its last TCU_Status)
  t_detect   the first TCU_Status at t >= t_ref whose FaultCode is the expected one
  t_safe     the first TCU_Status at t >= t_ref in one of the expected phases, with
             LimpMode as expected, and, for LIMP, no torque request and the ACL request
             under ``acl.release_threshold``
Every check is a dict {"shift": "fault", "target": text, "value": measured, "pass": bool},
the form of the report's targets, so that ``hil run --check`` covers them too.

Checks of every run with faults (or a kill):
  - no clash (the plant's clash events; plant.csv's clashes column for a killed plant);
  - never two gears: the TCU never commands two rails out of neutral, and no two
    sleeves are ever past their blocker rings at once in the plant;
  - nothing in the log lost: every trace line decodes; HIL_Sync counts every cycle from
    0 without a gap; the TCU answers every cycle up to its last; every sensor frame of
    every cycle is in the trace, except where an injected fault explains its absence;
    plant.csv has a row for every cycle up to the plant's last.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from hil.trace import CYCLE_S, DecodedTrace

EPS = 1e-6
ACL_RELEASED_NM = 2.0            # a killed TCU: the ACL capacity counts as gone under this
ACL_VENTED_BAR = 0.1             # ... and its pressure (one bit of GBX_Actuators.ACL_Pressure)
SENSOR_EVERY = {"ECU_Engine1": 1, "ECU_Engine2": 2, "GBX_Speeds": 1, "GBX_Actuators": 1,
                "VEH_Dynamics": 1}
TCU_MESSAGES = ("TCU_EngineTorqueReq", "TCU_ActuatorReq", "TCU_Status")
MESSAGE_OF_FAULT = {"ECU_ENGINE1": "ECU_Engine1", "ECU_ENGINE2": "ECU_Engine2",
                    "GBX_SPEEDS": "GBX_Speeds", "GBX_ACTUATORS": "GBX_Actuators",
                    "VEH_DYNAMICS": "VEH_Dynamics"}


def _check(target: str, value: Any, ok: bool) -> dict[str, Any]:
    if isinstance(value, float):
        value = round(value, 4)
    return {"shift": "fault", "target": target, "value": value, "pass": bool(ok)}


def _codes():
    from dbc.enums import FaultCode, ShiftPhase
    return FaultCode, ShiftPhase


def _release_threshold(calibration: str | None) -> float:
    """acl.release_threshold of the calibration the run's TCU used (None: the shipped)."""
    from tcu.calibration import load_calibration
    return float(load_calibration(calibration).acl.release_threshold)


def evaluate(scenario: dict[str, Any], trace: DecodedTrace, truth: dict[str, np.ndarray] | None,
             events: dict[str, Any], shifts: list[dict[str, Any]],
             meta: dict[str, Any] | None = None) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """(checks, measured) for one run; ``scenario`` is Scenario.to_dict()."""
    meta = meta or {}
    faults = scenario.get("faults") or []
    expect = scenario.get("expect") or {}
    kill = next((f for f in faults if f["kind"] == "kill"), None)
    checks: list[dict[str, Any]] = []
    measured: dict[str, Any] = {}
    if not faults and not expect:
        return checks, measured
    FaultCode, ShiftPhase = _codes()
    st = trace.get("TCU_Status")
    realtime = meta.get("mode") == "realtime"

    def times(series):
        # real time: the TCU echoes the last HIL_Sync it saw; the wall clock is the time axis
        if realtime:
            return series.wall - series.wall[0] + series.t[0]
        return series.t

    killed = meta.get("killed")
    if kill is not None:
        checks.append(_check(f"the {kill['node']} was killed"
                             + (f" in {kill['at_phase']}" if kill.get("at_phase") else ""),
                             (killed or {}).get("phase"), killed is not None))
        exit_codes = meta.get("exit_codes") or {}
        surv = "plant" if kill["node"] == "tcu" else "tcu"
        if exit_codes:
            rc = exit_codes.get(surv)
            checks.append(_check(f"the {surv} noticed by itself and ended with exit code 2 (peer lost)",
                                 rc, rc == 2))

    # -- t_ref
    t_ref = None
    fault_name = expect.get("fault")
    if kill is not None and st is not None and len(st):
        if kill["node"] == "tcu":
            t_ref = float(times(st)[-1])
        else:
            msg = None
            for key, m in MESSAGE_OF_FAULT.items():
                if fault_name and key in fault_name:
                    msg = m
            s = trace.get(msg) if msg else trace.get("HIL_Sync")
            if s is not None and len(s):
                t_ref = float(times(s)[-1])
    elif faults:
        t_ref = float(faults[expect.get("detect_from_fault", 0)]["t_start_s"])
        if expect.get("detect_from_phase") and st is not None and len(st):
            # a latent fault: the clock starts when the TCU first uses the failed part
            code = int(ShiftPhase[expect["detect_from_phase"]])
            tt = times(st)
            idx = np.nonzero((tt >= t_ref - EPS) & (st["ShiftPhase"].astype(int) == code))[0]
            measured["t_fault_s"] = t_ref
            t_ref = float(tt[idx[0]]) if len(idx) else None
    measured["t_ref_s"] = t_ref

    # -- detection
    if st is not None and len(st):
        tt = times(st)
        fc = st["FaultCode"].astype(int)
        ph = st["ShiftPhase"].astype(int)
        limp = st["LimpMode"].astype(int)
        if expect.get("quiet_until_s") is not None:
            q = expect["quiet_until_s"]
            early = fc[(tt < q - EPS) & (fc != 0)]
            checks.append(_check(f"no fault code before {q:g} s",
                                 FaultCode(int(early[0])).name if len(early) else "NONE", len(early) == 0))
        t_det = None
        if fault_name == "NONE":
            raised = sorted({FaultCode(int(c)).name for c in fc if c != 0})
            checks.append(_check("no fault raised (the TCU tolerates it)", ", ".join(raised) or "NONE",
                                 not raised))
        elif fault_name is not None and t_ref is not None:
            code = int(FaultCode[fault_name])
            hit = np.nonzero((tt >= t_ref - EPS) & (fc == code))[0]
            if len(hit):
                t_det = float(tt[hit[0]])
                measured["t_detect_s"] = t_det
                measured["detection_s"] = round(t_det - t_ref, 4)
            lim = expect["detect_within_s"]
            checks.append(_check(f"{fault_name} raised within {lim * 1e3:.0f} ms",
                                 measured.get("detection_s"), t_det is not None and t_det - t_ref <= lim + EPS))
        phases = expect.get("phase") or []
        if (phases or expect.get("limp") is not None) and t_ref is not None:
            start = t_det if t_det is not None else t_ref
            ok_ph = np.isin(ph, [int(ShiftPhase[p]) for p in phases]) if phases else np.ones(len(ph), bool)
            ok_limp = (limp == int(expect["limp"])) if expect.get("limp") is not None else np.ones(len(ph), bool)
            cond = ok_ph & ok_limp & (tt >= t_ref - EPS)
            if "LIMP" in phases:
                # LIMP: no torque intervention, ACL released (the TCU's own commands)
                cond &= _tcu_released_at(trace, tt, times, _release_threshold(meta.get("calibration")))
            idx = np.nonzero(cond)[0]
            t_safe = float(tt[idx[0]]) if len(idx) else None
            lim = expect["safe_within_s"]
            what = "/".join(phases) + (" with LimpMode" if expect.get("limp") else "")
            if "LIMP" in phases:
                what += ", no torque request, ACL released"
            measured["t_safe_s"] = t_safe
            if t_safe is not None:
                measured["safe_gear"] = int(st["CurrentGear"][idx[0]])
                measured["safe_s"] = round(t_safe - start, 4)
            checks.append(_check(f"safe state {what} within {lim * 1e3:.0f} ms of the detection",
                                 measured.get("safe_s"), t_safe is not None and t_safe - start <= lim + EPS))
            if t_safe is not None:
                # recovery: the first cycle after t_safe out of the safe phases (LIMP heals
                # after limp.t_heal while rolling, or at standstill; ABORT ends in a gear)
                out_idx = np.nonzero((tt > t_safe + EPS) & ~ok_ph)[0]
                measured["t_recovered_s"] = float(tt[out_idx[0]]) if len(out_idx) else None
                measured["end_phase"] = ShiftPhase(int(ph[-1])).name
                measured["end_gear"] = int(st["CurrentGear"][-1])
            if t_safe is not None and "LIMP" in phases and t_det is not None:
                # held while the fault code stays raised
                code = int(FaultCode[fault_name])
                cleared = np.nonzero((tt > t_det + EPS) & (fc != code))[0]
                t_clear = float(tt[cleared[0]]) if len(cleared) else float(tt[-1]) + CYCLE_S
                measured["t_cleared_s"] = t_clear if len(cleared) else None
                win = (tt >= t_safe - EPS) & (tt < t_clear - EPS)
                held = bool(np.all(ok_ph[win]))
                checks.append(_check(f"{'/'.join(phases)} held while {fault_name} is raised", held, held))
                if expect.get("recover_within_s") is not None:
                    lim = expect["recover_within_s"]
                    t_drive = None
                    if len(cleared):
                        back = np.nonzero((tt >= t_clear - EPS) & (ph == int(ShiftPhase.DRIVE)))[0]
                        t_drive = float(tt[back[0]]) if len(back) else None
                    measured["recovery_s"] = None if t_drive is None else round(t_drive - t_clear, 4)
                    checks.append(_check(f"back in DRIVE within {lim:g} s of the fault clearing",
                                         measured["recovery_s"],
                                         t_drive is not None and t_drive - t_clear <= lim + EPS))
        if expect.get("strategy") is not None:
            names = {0: "acl", 1: "amt", 2: "mt"}
            end = names.get(int(st["Strategy"][-1]))
            checks.append(_check(f"strategy {expect['strategy']} in effect after the reaction", end,
                                 end == expect["strategy"]))
    elif expect.get("fault") is not None:
        checks.append(_check("TCU_Status on the bus", 0, False))
    if expect.get("upshifts_min") is not None:
        n = sum(1 for s in shifts if s["kind"] == "upshift" and s.get("complete"))
        checks.append(_check(f"at least {expect['upshifts_min']} completed upshift(s)", n,
                             n >= expect["upshifts_min"]))

    # -- a killed TCU: the plant's ECUs drop its commands
    if expect.get("ecu_release_within_s") is not None and t_ref is not None:
        e1 = trace.get("ECU_Engine1")
        lim = expect["ecu_release_within_s"]
        t_rel = None
        if e1 is not None and len(e1):
            te = times(e1)
            iv = e1["TqIntervState"].astype(int)
            after = te >= t_ref - EPS
            idx = np.nonzero(after & (iv == 0))[0]
            if len(idx) and np.all(iv[te >= te[idx[0]] - EPS] == 0):
                t_rel = float(te[idx[0]])
        measured["ecu_release_s"] = None if t_rel is None else round(t_rel - t_ref, 4)
        checks.append(_check(f"engine ECU drops the torque intervention within {lim * 1e3:.0f} ms, for good",
                             measured["ecu_release_s"], t_rel is not None and t_rel - t_ref <= lim + EPS))
    if expect.get("acl_release_within_s") is not None and t_ref is not None:
        lim = expect["acl_release_within_s"]
        t_rel = None
        if truth is not None and "T_ACL_cap_Nm" in truth:
            tp, cap = truth["t_s"], truth["T_ACL_cap_Nm"]
            idx = np.nonzero((tp >= t_ref - EPS) & (cap < ACL_RELEASED_NM))[0]
            if len(idx) and np.all(cap[tp >= tp[idx[0]] - EPS] < ACL_RELEASED_NM):
                t_rel = float(tp[idx[0]])
        measured["acl_release_s"] = None if t_rel is None else round(t_rel - t_ref, 4)
        # the pressure itself, as the gearbox reports it on the bus (GBX_Actuators)
        ga = trace.get("GBX_Actuators")
        t_p = None
        if ga is not None and len(ga):
            tg, pr = times(ga), ga["ACL_Pressure"]
            idx = np.nonzero((tg >= t_ref - EPS) & (pr <= ACL_VENTED_BAR + EPS))[0]
            if len(idx) and np.all(pr[tg >= tg[idx[0]] - EPS] <= ACL_VENTED_BAR + EPS):
                t_p = float(tg[idx[0]])
        measured["acl_vented_s"] = None if t_p is None else round(t_p - t_ref, 4)
        checks.append(_check(f"ACL_Pressure on the bus down to {ACL_VENTED_BAR:g} bar within {lim * 1e3:.0f} ms, "
                             f"for good", measured["acl_vented_s"],
                             t_p is not None and t_p - t_ref <= lim + EPS))
        checks.append(_check(f"ACL pressure decays: capacity under {ACL_RELEASED_NM:g} Nm within "
                             f"{lim * 1e3:.0f} ms, for good", measured["acl_release_s"],
                             t_rel is not None and t_rel - t_ref <= lim + EPS))

    if kill is not None and kill["node"] == "tcu" and t_ref is not None and truth is not None:
        # the rest of the actuators' unpowered state: the clutch spring closes the main
        # clutch, the sleeves stay in their detents (no shift force)
        tp = truth["t_s"]
        cap = truth["T_CL_cap_Nm"]
        closed = float(cap[-1]) >= 0.9 * float(np.max(cap)) - EPS
        checks.append(_check("main clutch closed by its spring at the end (capacity, Nm)",
                             float(cap[-1]), closed))
        late = tp >= t_ref + 0.1 - EPS
        if np.any(late):
            moved = max(float(np.ptp(truth["x_12_mm"][late])), float(np.ptp(truth["x_34_mm"][late])))
            checks.append(_check("sleeves stay where they are (mm moved)", moved, moved < 0.5))
    checks += _common(scenario, trace, truth, events, kill, killed, realtime)
    return checks, measured


def _tcu_released_at(trace: DecodedTrace, tt: np.ndarray, times, thr: float) -> np.ndarray:
    """Per TCU_Status sample: the TCU's torque request is NONE and its ACL request under
    the release threshold in the same cycle."""
    out = np.zeros(len(tt), bool)
    tq, act = trace.get("TCU_EngineTorqueReq"), trace.get("TCU_ActuatorReq")
    if tq is None or act is None or not len(tq) or not len(act):
        return out
    none = dict(zip(np.round(times(tq) / CYCLE_S).astype(int), tq["TqReqType"].astype(int) == 0))
    rel = dict(zip(np.round(times(act) / CYCLE_S).astype(int), act["ACL_TqReq"] <= thr + EPS))
    for i, k in enumerate(np.round(tt / CYCLE_S).astype(int)):
        out[i] = bool(none.get(k, False) and rel.get(k, False))
    return out


def _common(scenario: dict[str, Any], trace: DecodedTrace, truth: dict[str, np.ndarray] | None,
            events: dict[str, Any], kill: dict | None, killed: dict | None,
            realtime: bool = False) -> list[dict[str, Any]]:
    checks = []
    # no clash
    clashes = None
    if events.get("events") is not None:
        clashes = sum(1 for ev in events["events"] if "clash" in str(ev).lower())
    elif truth is not None and "clashes" in truth and len(truth["clashes"]):
        clashes = int(truth["clashes"][-1])
    checks.append(_check("no clash", clashes, clashes == 0))
    # never two gears
    act = trace.get("TCU_ActuatorReq")
    both_cmd = int(np.sum((act["SleeveTarget12"] != 0) & (act["SleeveTarget34"] != 0))) if act is not None else None
    checks.append(_check("never two gears commanded (TCU_ActuatorReq)", both_cmd, both_cmd == 0))
    if truth is not None:
        xb = float(events.get("x_blocker_mm") or 3.0)
        both = int(np.sum((np.abs(truth["x_12_mm"]) >= xb) & (np.abs(truth["x_34_mm"]) >= xb)))
        checks.append(_check("never two sleeves past their blockers (plant)", both, both == 0))
    # nothing in the log lost
    checks.append(_check("every trace line decodes", trace.undecodable, trace.undecodable == 0))
    sync = trace.get("HIL_Sync")
    if sync is None or not len(sync):
        checks.append(_check("HIL_Sync on the bus", 0, False))
        return checks
    ks = np.round(sync.t / CYCLE_S).astype(int)
    run = ks[sync["RunState"].astype(int) != 2]
    k_last = int(run.max()) if len(run) else -1
    dropped_sync = _fault_cycles(scenario, "HIL_Sync", k_last)
    missing_sync = sorted(set(range(k_last + 1)) - set(run.tolist()) - dropped_sync)
    checks.append(_check(f"HIL_Sync counts every cycle 0..{k_last}", len(missing_sync), not missing_sync))
    # the TCU answers every cycle up to its last (a killed TCU: up to its death); in real
    # time it echoes the latest HIL_Sync it saw, so count its frames on the wall clock
    for name in TCU_MESSAGES if realtime else ():
        s = trace.get(name)
        n = len(s) if s is not None else 0
        span = float(s.wall[-1] - s.wall[0]) if n > 1 else 0.0
        want = int(span / CYCLE_S) + 1
        checks.append(_check(f"{name} every 10 ms of its {span:.2f} s on the bus (frames / cycles, "
                             f"real time: >= 95 %)", round(n / want, 3) if want else 0.0,
                             n >= 0.95 * want and n > 0))
    for name in TCU_MESSAGES if not realtime else ():
        s = trace.get(name)
        got = set(np.round(s.t / CYCLE_S).astype(int).tolist()) if s is not None else set()
        last = max(got) if got else -1
        want = set(range(min(last, k_last) + 1)) if kill is not None else set(range(k_last + 1))
        miss = sorted(want - got)
        checks.append(_check(f"{name} answers every cycle up to {min(last, k_last) if kill else k_last}",
                             len(miss), not miss))
    # every sensor frame of every cycle, except where an injected fault explains it
    lost = {}
    for name, every in SENSOR_EVERY.items():
        s = trace.get(name)
        got = set(np.round(s.t / CYCLE_S).astype(int).tolist()) if s is not None else set()
        want = {k for k in range(k_last + 1) if k % every == 0}
        excused = _fault_cycles(scenario, name, k_last)
        miss = sorted(want - got - excused)
        if miss:
            lost[name] = len(miss)
    checks.append(_check("every sensor frame of every cycle is in the trace (but injected losses)",
                         sum(lost.values()), not lost))
    if truth is not None:
        tp = np.round(truth["t_s"] / CYCLE_S).astype(int)
        rows_ok = len(tp) > 0 and tp[0] == 0 and bool(np.all(np.diff(tp) == 1)) and tp[-1] >= k_last
        checks.append(_check(f"plant.csv has every cycle 0..{k_last}", int(tp[-1]) if len(tp) else None,
                             rows_ok))
    else:
        checks.append(_check("plant.csv written", None, False))
    return checks


def _fault_cycles(scenario: dict[str, Any], name: str, k_last: int) -> set[int]:
    """Cycles in which an injected bus fault may explain a missing frame of ``name``:
    the fault's window, plus its delay for a delay fault."""
    out: set[int] = set()
    from plant.scenario import SENSOR_MESSAGES
    for f in scenario.get("faults") or []:
        if f["kind"] not in ("drop", "delay", "freeze_counter", "crc"):
            continue
        msgs = f.get("message")
        msgs = list(SENSOR_MESSAGES) if msgs == "*" else ([msgs] if isinstance(msgs, str) else list(msgs or []))
        if name not in msgs:
            continue
        k0 = int(round(f["t_start_s"] / CYCLE_S))
        dur = f.get("duration_s")
        k1 = k_last + 1 if dur is None else int(round((f["t_start_s"] + dur) / CYCLE_S))
        if f["kind"] == "delay":
            k1 += int(round(float((f.get("params") or {}).get("delay_s", 0.0)) / CYCLE_S))
        out.update(range(k0, k1 + 1))
    return out
