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
Every check is a :class:`Check` (``to_dict()``: {"shift": "fault", "target": text,
"value": measured, "pass": bool}, the form of the report's targets, so that
``hil run --check`` covers them too); the times are a :class:`Reaction`.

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

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from hil.trace import CYCLE_S, DecodedTrace
from plant.scenario import Expect, Fault, Scenario

EPS = 1e-6
ACL_RELEASED_NM = 2.0            # a killed TCU: the ACL capacity counts as gone under this
ACL_VENTED_BAR = 0.1             # ... and its pressure (one bit of GBX_Actuators.ACL_Pressure)
SENSOR_EVERY = {"ECU_Engine1": 1, "ECU_Engine2": 2, "GBX_Speeds": 1, "GBX_Actuators": 1,
                "VEH_Dynamics": 1}
TCU_MESSAGES = ("TCU_EngineTorqueReq", "TCU_ActuatorReq", "TCU_Status")
MESSAGE_OF_FAULT = {"ECU_ENGINE1": "ECU_Engine1", "ECU_ENGINE2": "ECU_Engine2",
                    "GBX_SPEEDS": "GBX_Speeds", "GBX_ACTUATORS": "GBX_Actuators",
                    "VEH_DYNAMICS": "VEH_Dynamics"}


@dataclass(frozen=True)
class Check:
    """One check of a run, in the form of the report's targets."""
    shift: str                    # "fault" here; the report's own: "1->2", "run"
    target: str
    value: Any
    passed: bool

    def to_dict(self) -> dict[str, Any]:
        return {"shift": self.shift, "target": self.target, "value": self.value, "pass": self.passed}


class _Unset:
    def __repr__(self) -> str:
        return "UNSET"


UNSET: Any = _Unset()             # not measured in this run (left out of to_dict)


@dataclass
class Reaction:
    """What a fault run measured (simulated seconds; the report's ``fault_reaction``).
    A field stays UNSET where the run did not measure it; None where it measured that
    the event did not happen."""
    t_fault_s: Any = UNSET        # a latent fault: when it was injected
    t_ref_s: Any = UNSET          # the clock's start (module docstring)
    t_detect_s: Any = UNSET
    detection_s: Any = UNSET
    t_safe_s: Any = UNSET
    safe_gear: Any = UNSET
    safe_s: Any = UNSET
    t_recovered_s: Any = UNSET
    end_phase: Any = UNSET
    end_gear: Any = UNSET
    t_cleared_s: Any = UNSET
    recovery_s: Any = UNSET
    ecu_release_s: Any = UNSET
    acl_release_s: Any = UNSET
    acl_vented_s: Any = UNSET

    def get(self, name: str) -> Any:
        v = getattr(self, name)
        return None if v is UNSET else v

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not UNSET}


def _check(target: str, value: Any, ok: bool) -> Check:
    if isinstance(value, float):
        value = round(value, 4)
    return Check("fault", target, value, bool(ok))


def _codes():
    from dbc.enums import FaultCode, ShiftPhase
    return FaultCode, ShiftPhase


def _release_threshold(calibration: str | None) -> float:
    """acl.release_threshold of the calibration the run's TCU used (None: the shipped)."""
    from tcu.calibration import load_calibration
    return float(load_calibration(calibration).acl.release_threshold)


@dataclass
class _Run:
    """One run's files and facts, as the checks read them."""
    scenario: Scenario
    expect: Expect                # the scenario's, or Expect() (nothing expected)
    kill: Fault | None
    trace: DecodedTrace
    truth: dict[str, np.ndarray] | None
    events: dict[str, Any]
    shifts: list[dict[str, Any]]
    realtime: bool
    killed: dict[str, Any] | None
    exit_codes: dict[str, Any]
    calibration: str | None

    def times(self, series) -> np.ndarray:
        """The time axis of a series; real time: the TCU echoes the last HIL_Sync it saw,
        so the wall clock is the time axis."""
        if self.realtime:
            return series.wall - series.wall[0] + series.t[0]
        return series.t

    @property
    def status(self):
        """TCU_Status, or None if the TCU sent none."""
        st = self.trace.get("TCU_Status")
        return st if st is not None and len(st) else None


def evaluate(scenario: Scenario, trace: DecodedTrace, truth: dict[str, np.ndarray] | None,
             events: dict[str, Any], shifts: list[dict[str, Any]],
             meta: dict[str, Any] | None = None) -> tuple[list[Check], Reaction]:
    """(checks, reaction) of one run of ``scenario``; ``meta``: the runner's facts of the
    run (mode, killed, exit_codes, calibration)."""
    meta = meta or {}
    measured = Reaction()
    if not scenario.faults and scenario.expect is None:
        return [], measured
    run = _Run(scenario=scenario, expect=scenario.expect if scenario.expect is not None else Expect(),
               kill=scenario.kills[0] if scenario.kills else None, trace=trace, truth=truth,
               events=events, shifts=shifts, realtime=meta.get("mode") == "realtime",
               killed=meta.get("killed"), exit_codes=meta.get("exit_codes") or {},
               calibration=meta.get("calibration"))
    checks = _kill_checks(run)
    t_ref = _t_ref(run, measured)
    measured.t_ref_s = t_ref
    if run.status is not None:
        checks += _reaction_checks(run, t_ref, measured)
    elif run.expect.fault is not None:
        checks.append(_check("TCU_Status on the bus", 0, False))
    if run.expect.upshifts_min is not None:
        n = sum(1 for s in shifts if s["kind"] == "upshift" and s.get("complete"))
        checks.append(_check(f"at least {run.expect.upshifts_min} completed upshift(s)", n,
                             n >= run.expect.upshifts_min))
    if t_ref is not None:
        checks += _ecu_release(run, t_ref, measured) + _acl_release(run, t_ref, measured)
        checks += _killed_tcu_actuators(run, t_ref)
    checks += _common(run)
    return checks, measured


# ------------------------------------------------------------------------ the kill
def _kill_checks(run: _Run) -> list[Check]:
    """A kind = "kill" fault: it happened, and the survivor ended with "peer lost"."""
    k = run.kill
    if k is None:
        return []
    checks = [_check(f"the {k.node} was killed" + (f" in {k.at_phase}" if k.at_phase else ""),
                     (run.killed or {}).get("phase"), run.killed is not None)]
    surv = "plant" if k.node == "tcu" else "tcu"
    if run.exit_codes:
        rc = run.exit_codes.get(surv)
        checks.append(_check(f"the {surv} noticed by itself and ended with exit code 2 (peer lost)",
                             rc, rc == 2))
    return checks


def _t_ref(run: _Run, measured: Reaction) -> float | None:
    """When the clock of the reaction starts (module docstring)."""
    e, st, faults = run.expect, run.status, run.scenario.faults
    if run.kill is not None and st is not None:
        if run.kill.node == "tcu":
            return float(run.times(st)[-1])
        msg = None
        for key, m in MESSAGE_OF_FAULT.items():
            if e.fault and key in e.fault:
                msg = m
        s = run.trace.get(msg) if msg else run.trace.get("HIL_Sync")
        return float(run.times(s)[-1]) if s is not None and len(s) else None
    if not faults:
        return None
    t_ref = float(faults[e.detect_from_fault].t_start_s)
    if e.detect_from_phase and st is not None:
        # a latent fault: the clock starts when the TCU first uses the failed part
        _, ShiftPhase = _codes()
        code = int(ShiftPhase[e.detect_from_phase])
        tt = run.times(st)
        idx = np.nonzero((tt >= t_ref - EPS) & (st["ShiftPhase"].astype(int) == code))[0]
        measured.t_fault_s = t_ref
        t_ref = float(tt[idx[0]]) if len(idx) else None
    return t_ref


# ---------------------------------------------------------------- the TCU's reaction
def _reaction_checks(run: _Run, t_ref: float | None, measured: Reaction) -> list[Check]:
    """From TCU_Status: quiet before, detection, safe state and its recovery, strategy."""
    FaultCode, _ = _codes()
    e, st = run.expect, run.status
    tt = run.times(st)
    fc = st["FaultCode"].astype(int)
    checks = []
    if e.quiet_until_s is not None:
        q = e.quiet_until_s
        early = fc[(tt < q - EPS) & (fc != 0)]
        checks.append(_check(f"no fault code before {q:g} s",
                             FaultCode(int(early[0])).name if len(early) else "NONE", len(early) == 0))
    t_det = None
    if e.fault == "NONE":
        raised = sorted({FaultCode(int(c)).name for c in fc if c != 0})
        checks.append(_check("no fault raised (the TCU tolerates it)", ", ".join(raised) or "NONE",
                             not raised))
    elif e.fault is not None and t_ref is not None:
        hit = np.nonzero((tt >= t_ref - EPS) & (fc == int(FaultCode[e.fault])))[0]
        if len(hit):
            t_det = float(tt[hit[0]])
            measured.t_detect_s = t_det
            measured.detection_s = round(t_det - t_ref, 4)
        lim = e.detect_within_s
        checks.append(_check(f"{e.fault} raised within {lim * 1e3:.0f} ms", measured.get("detection_s"),
                             t_det is not None and t_det - t_ref <= lim + EPS))
    if (e.phase or e.limp is not None) and t_ref is not None:
        checks += _safe_state(run, tt, t_ref, t_det, measured)
    if e.strategy is not None:
        names = {0: "acl", 1: "amt", 2: "mt"}
        end = names.get(int(st["Strategy"][-1]))
        checks.append(_check(f"strategy {e.strategy} in effect after the reaction", end, end == e.strategy))
    return checks


def _safe_state(run: _Run, tt: np.ndarray, t_ref: float, t_det: float | None,
                measured: Reaction) -> list[Check]:
    """The first cycle in the expected phase(s) with LimpMode as expected (LIMP: and the
    TCU's own commands released), its time after the detection, and what came after."""
    _, ShiftPhase = _codes()
    e, st = run.expect, run.status
    phases = list(e.phase)
    ph = st["ShiftPhase"].astype(int)
    limp = st["LimpMode"].astype(int)
    start = t_det if t_det is not None else t_ref
    ok_ph = np.isin(ph, [int(ShiftPhase[p]) for p in phases]) if phases else np.ones(len(ph), bool)
    ok_limp = (limp == int(e.limp)) if e.limp is not None else np.ones(len(ph), bool)
    cond = ok_ph & ok_limp & (tt >= t_ref - EPS)
    if "LIMP" in phases:
        # LIMP: no torque intervention, ACL released (the TCU's own commands)
        cond &= _tcu_released_at(run.trace, tt, run.times, _release_threshold(run.calibration))
    idx = np.nonzero(cond)[0]
    t_safe = float(tt[idx[0]]) if len(idx) else None
    lim = e.safe_within_s
    what = "/".join(phases) + (" with LimpMode" if e.limp else "")
    if "LIMP" in phases:
        what += ", no torque request, ACL released"
    measured.t_safe_s = t_safe
    if t_safe is not None:
        measured.safe_gear = int(st["CurrentGear"][idx[0]])
        measured.safe_s = round(t_safe - start, 4)
    checks = [_check(f"safe state {what} within {lim * 1e3:.0f} ms of the detection",
                     measured.get("safe_s"), t_safe is not None and t_safe - start <= lim + EPS)]
    if t_safe is None:
        return checks
    # recovery: the first cycle after t_safe out of the safe phases (LIMP heals after
    # limp.t_heal while rolling, or at standstill; ABORT ends in a gear)
    out_idx = np.nonzero((tt > t_safe + EPS) & ~ok_ph)[0]
    measured.t_recovered_s = float(tt[out_idx[0]]) if len(out_idx) else None
    measured.end_phase = ShiftPhase(int(ph[-1])).name
    measured.end_gear = int(st["CurrentGear"][-1])
    if "LIMP" in phases and t_det is not None:
        checks += _limp_held_and_healed(run, tt, ph, ok_ph, t_safe, t_det, measured)
    return checks


def _limp_held_and_healed(run: _Run, tt: np.ndarray, ph: np.ndarray, ok_ph: np.ndarray, t_safe: float,
                          t_det: float, measured: Reaction) -> list[Check]:
    """LIMP is held while the fault code stays raised; with recover_within_s, DRIVE is
    back that long after it cleared."""
    FaultCode, ShiftPhase = _codes()
    e = run.expect
    fc = run.status["FaultCode"].astype(int)
    cleared = np.nonzero((tt > t_det + EPS) & (fc != int(FaultCode[e.fault])))[0]
    t_clear = float(tt[cleared[0]]) if len(cleared) else float(tt[-1]) + CYCLE_S
    measured.t_cleared_s = t_clear if len(cleared) else None
    win = (tt >= t_safe - EPS) & (tt < t_clear - EPS)
    held = bool(np.all(ok_ph[win]))
    checks = [_check(f"{'/'.join(e.phase)} held while {e.fault} is raised", held, held)]
    if e.recover_within_s is not None:
        lim = e.recover_within_s
        t_drive = None
        if len(cleared):
            back = np.nonzero((tt >= t_clear - EPS) & (ph == int(ShiftPhase.DRIVE)))[0]
            t_drive = float(tt[back[0]]) if len(back) else None
        measured.recovery_s = None if t_drive is None else round(t_drive - t_clear, 4)
        checks.append(_check(f"back in DRIVE within {lim:g} s of the fault clearing", measured.recovery_s,
                             t_drive is not None and t_drive - t_clear <= lim + EPS))
    return checks


# ------------------------------------------------ a killed TCU: the plant's own timeouts
def _ecu_release(run: _Run, t_ref: float, measured: Reaction) -> list[Check]:
    """The engine ECU drops the TCU's torque intervention, for good."""
    lim = run.expect.ecu_release_within_s
    if lim is None:
        return []
    e1 = run.trace.get("ECU_Engine1")
    t_rel = None
    if e1 is not None and len(e1):
        te = run.times(e1)
        iv = e1["TqIntervState"].astype(int)
        idx = np.nonzero((te >= t_ref - EPS) & (iv == 0))[0]
        if len(idx) and np.all(iv[te >= te[idx[0]] - EPS] == 0):
            t_rel = float(te[idx[0]])
    measured.ecu_release_s = None if t_rel is None else round(t_rel - t_ref, 4)
    return [_check(f"engine ECU drops the torque intervention within {lim * 1e3:.0f} ms, for good",
                   measured.ecu_release_s, t_rel is not None and t_rel - t_ref <= lim + EPS)]


def _acl_release(run: _Run, t_ref: float, measured: Reaction) -> list[Check]:
    """The ACL valve vents: its pressure on the bus, and the capacity in the plant."""
    lim = run.expect.acl_release_within_s
    if lim is None:
        return []
    truth = run.truth
    t_rel = None
    if truth is not None and "T_ACL_cap_Nm" in truth:
        tp, cap = truth["t_s"], truth["T_ACL_cap_Nm"]
        idx = np.nonzero((tp >= t_ref - EPS) & (cap < ACL_RELEASED_NM))[0]
        if len(idx) and np.all(cap[tp >= tp[idx[0]] - EPS] < ACL_RELEASED_NM):
            t_rel = float(tp[idx[0]])
    measured.acl_release_s = None if t_rel is None else round(t_rel - t_ref, 4)
    # the pressure itself, as the gearbox reports it on the bus (GBX_Actuators)
    ga = run.trace.get("GBX_Actuators")
    t_p = None
    if ga is not None and len(ga):
        tg, pr = run.times(ga), ga["ACL_Pressure"]
        idx = np.nonzero((tg >= t_ref - EPS) & (pr <= ACL_VENTED_BAR + EPS))[0]
        if len(idx) and np.all(pr[tg >= tg[idx[0]] - EPS] <= ACL_VENTED_BAR + EPS):
            t_p = float(tg[idx[0]])
    measured.acl_vented_s = None if t_p is None else round(t_p - t_ref, 4)
    return [_check(f"ACL_Pressure on the bus down to {ACL_VENTED_BAR:g} bar within {lim * 1e3:.0f} ms, "
                   f"for good", measured.acl_vented_s, t_p is not None and t_p - t_ref <= lim + EPS),
            _check(f"ACL pressure decays: capacity under {ACL_RELEASED_NM:g} Nm within "
                   f"{lim * 1e3:.0f} ms, for good", measured.acl_release_s,
                   t_rel is not None and t_rel - t_ref <= lim + EPS)]


def _killed_tcu_actuators(run: _Run, t_ref: float) -> list[Check]:
    """The rest of the actuators' unpowered state: the clutch spring closes the main
    clutch, the sleeves stay in their detents (no shift force)."""
    truth = run.truth
    if run.kill is None or run.kill.node != "tcu" or truth is None:
        return []
    tp = truth["t_s"]
    cap = truth["T_CL_cap_Nm"]
    closed = float(cap[-1]) >= 0.9 * float(np.max(cap)) - EPS
    checks = [_check("main clutch closed by its spring at the end (capacity, Nm)", float(cap[-1]), closed)]
    late = tp >= t_ref + 0.1 - EPS
    if np.any(late):
        moved = max(float(np.ptp(truth["x_12_mm"][late])), float(np.ptp(truth["x_34_mm"][late])))
        checks.append(_check("sleeves stay where they are (mm moved)", moved, moved < 0.5))
    return checks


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


# ------------------------------------------------------- what every fault run must show
def _common(run: _Run) -> list[Check]:
    checks = _no_clash(run) + _never_two_gears(run)
    # nothing in the log lost
    trace = run.trace
    checks.append(_check("every trace line decodes", trace.undecodable, trace.undecodable == 0))
    sync = trace.get("HIL_Sync")
    if sync is None or not len(sync):
        checks.append(_check("HIL_Sync on the bus", 0, False))
        return checks
    ks = np.round(sync.t / CYCLE_S).astype(int)
    ran = ks[sync["RunState"].astype(int) != 2]
    k_last = int(ran.max()) if len(ran) else -1
    dropped_sync = _fault_cycles(run.scenario, "HIL_Sync", k_last)
    missing_sync = sorted(set(range(k_last + 1)) - set(ran.tolist()) - dropped_sync)
    checks.append(_check(f"HIL_Sync counts every cycle 0..{k_last}", len(missing_sync), not missing_sync))
    checks += _tcu_answers(run, k_last) + _sensor_frames(run, k_last) + _truth_rows(run, k_last)
    return checks


def _no_clash(run: _Run) -> list[Check]:
    """The plant's clash events; plant.csv's clashes column for a killed plant."""
    clashes = None
    if run.events.get("events") is not None:
        clashes = sum(1 for ev in run.events["events"] if "clash" in str(ev).lower())
    elif run.truth is not None and "clashes" in run.truth and len(run.truth["clashes"]):
        clashes = int(run.truth["clashes"][-1])
    return [_check("no clash", clashes, clashes == 0)]


def _never_two_gears(run: _Run) -> list[Check]:
    """The TCU never commands two rails out of neutral; no two sleeves past their
    blocker rings at once in the plant."""
    act = run.trace.get("TCU_ActuatorReq")
    both_cmd = int(np.sum((act["SleeveTarget12"] != 0) & (act["SleeveTarget34"] != 0))) if act is not None else None
    checks = [_check("never two gears commanded (TCU_ActuatorReq)", both_cmd, both_cmd == 0)]
    truth = run.truth
    if truth is not None:
        xb = float(run.events.get("x_blocker_mm") or 3.0)
        both = int(np.sum((np.abs(truth["x_12_mm"]) >= xb) & (np.abs(truth["x_34_mm"]) >= xb)))
        checks.append(_check("never two sleeves past their blockers (plant)", both, both == 0))
    return checks


def _tcu_answers(run: _Run, k_last: int) -> list[Check]:
    """The TCU answers every cycle up to its last (a killed TCU: up to its death); in
    real time it echoes the latest HIL_Sync it saw, so its frames count on the wall clock."""
    checks = []
    for name in TCU_MESSAGES:
        s = run.trace.get(name)
        if run.realtime:
            n = len(s) if s is not None else 0
            span = float(s.wall[-1] - s.wall[0]) if n > 1 else 0.0
            want = int(span / CYCLE_S) + 1
            checks.append(_check(f"{name} every 10 ms of its {span:.2f} s on the bus (frames / cycles, "
                                 f"real time: >= 95 %)", round(n / want, 3) if want else 0.0,
                                 n >= 0.95 * want and n > 0))
            continue
        got = set(np.round(s.t / CYCLE_S).astype(int).tolist()) if s is not None else set()
        last = max(got) if got else -1
        kill = run.kill is not None
        want_k = set(range(min(last, k_last) + 1)) if kill else set(range(k_last + 1))
        miss = sorted(want_k - got)
        checks.append(_check(f"{name} answers every cycle up to {min(last, k_last) if kill else k_last}",
                             len(miss), not miss))
    return checks


def _sensor_frames(run: _Run, k_last: int) -> list[Check]:
    """Every sensor frame of every cycle, except where an injected fault explains it."""
    lost = {}
    for name, every in SENSOR_EVERY.items():
        s = run.trace.get(name)
        got = set(np.round(s.t / CYCLE_S).astype(int).tolist()) if s is not None else set()
        want = {k for k in range(k_last + 1) if k % every == 0}
        miss = sorted(want - got - _fault_cycles(run.scenario, name, k_last))
        if miss:
            lost[name] = len(miss)
    return [_check("every sensor frame of every cycle is in the trace (but injected losses)",
                   sum(lost.values()), not lost)]


def _truth_rows(run: _Run, k_last: int) -> list[Check]:
    """plant.csv has a row for every cycle up to the plant's last."""
    if run.truth is None:
        return [_check("plant.csv written", None, False)]
    tp = np.round(run.truth["t_s"] / CYCLE_S).astype(int)
    rows_ok = len(tp) > 0 and tp[0] == 0 and bool(np.all(np.diff(tp) == 1)) and tp[-1] >= k_last
    return [_check(f"plant.csv has every cycle 0..{k_last}", int(tp[-1]) if len(tp) else None, rows_ok)]


def _fault_cycles(scenario: Scenario, name: str, k_last: int) -> set[int]:
    """Cycles in which an injected bus fault may explain a missing frame of ``name``:
    the fault's window, plus its delay for a delay fault."""
    out: set[int] = set()
    for f in scenario.faults:
        if f.kind not in ("drop", "delay", "freeze_counter", "crc") or name not in f.messages:
            continue
        k0 = int(round(f.t_start_s / CYCLE_S))
        k1 = k_last + 1 if f.duration_s is None else int(round((f.t_start_s + f.duration_s) / CYCLE_S))
        if f.kind == "delay":
            k1 += int(round(float(f.params.get("delay_s", 0.0)) / CYCLE_S))
        out.update(range(k0, k1 + 1))
    return out
