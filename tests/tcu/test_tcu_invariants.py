"""Invariants of every output (docs/tcu.md), checked by an independent checker
over random input sequences, faults included (hypothesis), from every phase."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from tcu import core, invariants
from tcu.calibration import load_calibration
from tcu.types import (FaultCode, Gear, MsgStatus, ShiftKind as K, ShiftPhase as P,
                       SleeveTarget as S, Strategy, TcuInputs, TcuOutputs)
from tcu_helpers import MM, RPM, driving, shifting, state

CAL = {name: load_calibration(overrides={"strategy": name}) for name in ("acl", "amt", "mt")}
PROPS = settings(max_examples=250, deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def violations(inp: TcuInputs, out: TcuOutputs, prev_T_ACL: float, cal) -> list[str]:
    """Independent restatement of the invariants (not the guard's code)."""
    v = []
    sl = cal.sleeve
    # 1. never two gears
    if out.sleeve_target_12 != S.NEUTRAL and out.sleeve_target_34 != S.NEUTRAL:
        v.append("two rails out of neutral")
    # 2. engagement only near synchronism (or by the synchroniser with the clutch open)
    for rail, tgt, x in ((12, out.sleeve_target_12, inp.x_12), (34, out.sleeve_target_34, inp.x_34)):
        if tgt == S.NEUTRAL:
            continue
        gear = {(12, S.LOW): 1, (12, S.HIGH): 2, (34, S.LOW): 3, (34, S.HIGH): 4}[(rail, tgt)]
        toward = (-x if tgt == S.LOW else x) / MM
        if toward >= sl.blocker_mm:
            continue                                # past the blocker: committed
        dw = abs(inp.omega_p - inp.omega_s * cal.vehicle.gear_ratios[gear - 1]) * 30 / math.pi
        clutch_open = inp.T_CL_cap <= cal.clutch.open_threshold and out.T_CL_req <= cal.clutch.open_threshold
        if not (dw <= sl.engage_dw_max_rpm or (clutch_open and dw <= sl.synchroniser_dw_max_rpm)):
            v.append(f"engagement of gear {gear} commanded at {dw:.0f} rpm")
    # 3. torque request inside the engine's limits
    if not cal.engine.T_min <= out.tq_req_value <= cal.engine.T_max:
        v.append(f"torque {out.tq_req_value} outside the calibration limits")
    if inp.st_ecu_engine2 == MsgStatus.OK:
        lo, hi = max(cal.engine.T_min, inp.T_e_min), min(cal.engine.T_max, inp.T_e_max)
        if lo <= hi and not lo - 1e-9 <= out.tq_req_value <= hi + 1e-9:
            v.append(f"torque {out.tq_req_value} outside the ECU limits [{lo}, {hi}]")
    # 4. actuator ranges
    if not 0.0 <= out.T_ACL_req <= cal.acl.T_cap:
        v.append(f"ACL request {out.T_ACL_req}")
    if not 0.0 <= out.T_CL_req <= cal.clutch.T_full:
        v.append(f"clutch request {out.T_CL_req}")
    if not 0.0 <= out.F_shift <= sl.F_max:
        v.append(f"shift force {out.F_shift}")
    # 5. no tie-up
    engaged = max(abs(inp.x_12), abs(inp.x_34)) / MM >= sl.engaged_mm
    if engaged and out.T_ACL_req > cal.acl.release_threshold:
        if out.phase in (P.DISENGAGE, P.ABORT):
            if out.T_ACL_req > prev_T_ACL + 1e-9:
                v.append(f"ACL raised against an engaged gear in {P(out.phase).name}")
        elif out.phase not in (P.HANDOVER, P.RELEASE, P.MOTORING_ASSIST):
            v.append(f"tie-up: {out.T_ACL_req:.0f} Nm ACL in {P(out.phase).name} with a gear engaged")
    # bus values are in their value tables
    for name, enum in (("phase", P), ("fault_code", FaultCode), ("current_gear", Gear),
                       ("target_gear", Gear), ("strategy", Strategy)):
        if getattr(out, name) not in {int(e) for e in enum}:
            v.append(f"{name}={getattr(out, name)} not in the DBC value table")
    if out.limp != int(out.phase == P.LIMP):
        v.append("limp flag disagrees with the phase")
    if not 0 <= out.shift_counter <= 255:
        v.append("shift counter out of 0..255")
    return v


# ------------------------------------------------------------------ strategies
status = st.sampled_from([MsgStatus.OK] * 6 + [MsgStatus.TIMEOUT, MsgStatus.E2E])
sleeve = st.one_of(st.sampled_from([-8.0, -7.5, -5.0, -3.0, -1.0, 0.0, 0.5, 1.0, 3.0, 5.0, 7.5, 8.0]),
                   st.floats(-12.0, 12.0)).map(lambda mm: mm * MM)
rad_s = st.floats(0.0, 7000.0).map(lambda r: r * RPM)
torque = st.floats(-100.0, 300.0)


@st.composite
def inputs(draw):
    gear = draw(st.integers(0, 5))
    rpm = draw(st.floats(500.0, 6500.0))
    base = driving(CAL["acl"], gear if gear else 2, rpm, draw(st.floats(0.0, 1.0)))
    if gear == 0:
        base = replace(base, x_12=0.0, x_34=0.0)
    # perturb: some fields random, the rest consistent
    kw = {}
    if draw(st.booleans()):
        kw.update(omega_e=draw(rad_s), omega_p=draw(rad_s), omega_s=draw(rad_s))
    if draw(st.booleans()):
        kw.update(x_12=draw(sleeve), x_34=draw(sleeve))
    kw.update(T_e=draw(torque), T_driver=draw(torque), T_ACL_act=draw(st.floats(0.0, 320.0)),
              T_CL_cap=draw(st.sampled_from([0.0, 3.0, 50.0, 380.0])),
              T_e_max=draw(st.floats(0.0, 300.0)), T_e_min=draw(st.floats(-80.0, 20.0)),
              a_x=draw(st.floats(-8.0, 8.0)), acl_state=draw(st.integers(0, 2)),
              cl_state=draw(st.integers(0, 2)), engine_state=draw(st.integers(0, 4)),
              brake_switch=draw(st.integers(0, 1)), brake_pressure=draw(st.floats(0.0, 50.0)),
              v_veh=draw(st.sampled_from([base.v_veh, 0.0, 1.0, 30.0])),
              st_ecu_engine1=draw(status), st_ecu_engine2=draw(status), st_gbx_speeds=draw(status),
              st_gbx_actuators=draw(status), st_veh_dynamics=draw(status))
    return replace(base, **kw)


def start_states():
    out = [core.initial_state(CAL["acl"])]
    out += [state(P.DRIVE, current_gear=g) for g in range(1, 6)]
    for ph in (P.HANDOVER, P.DISENGAGE, P.SYNC, P.ENGAGE, P.RELEASE):
        for kind, frm, to in ((K.ACL_UP, 1, 2), (K.ACL_UP, 4, 5), (K.ACL_DOWN, 3, 2), (K.ACL_DOWN, 5, 4)):
            out.append(shifting(ph, kind, frm, to, acl_ramp=150.0, prev_T_ACL_req=150.0, dw0=30.0))
    for ph in (P.TORQUE_CUT, P.CLUTCH_OPEN, P.DISENGAGE, P.SYNCHRONISER, P.CLUTCH_CLOSE, P.TORQUE_RESUME):
        for kind, frm, to in ((K.CONV_UP, 2, 3), (K.CONV_DOWN, 3, 2), (K.CONV_UP, 4, 5), (K.REENGAGE, 0, 3)):
            out.append(shifting(ph, kind, frm, to, prev_T_CL_req=100.0))
    out += [state(P.MOTORING_ASSIST, current_gear=3, acl_ramp=40.0, exiting=e) for e in (False, True)]
    out += [state(P.LAUNCH, current_gear=1), state(P.CREEP), state(P.NEUTRAL),
            shifting(P.ABORT, acl_ramp=120.0, prev_T_ACL_req=120.0), state(P.LIMP)]
    return out


STARTS = start_states()


@PROPS
@given(start=st.sampled_from(STARTS), seq=st.lists(inputs(), min_size=1, max_size=25),
       strategy=st.sampled_from(["acl", "amt", "mt"]))
def test_invariants_hold_over_random_sequences(start, seq, strategy):
    cal = CAL[strategy]
    s = start
    for inp in seq:
        prev = s.prev_T_ACL_req
        out, s = core.step(inp, s, cal)
        bad = violations(inp, out, prev, cal)
        assert not bad, f"{bad} in {P(out.phase).name}\n{inp}\n{out}"


@PROPS
@given(start=st.sampled_from(STARTS), inp=inputs())
def test_step_is_pure(start, inp):
    cal = CAL["acl"]
    before = replace(start)
    o1, s1 = core.step(inp, start, cal)
    o2, s2 = core.step(inp, start, cal)
    assert start == before                     # the given state is not mutated
    assert o1 == o2 and s1 == s2               # deterministic


@PROPS
@given(seq=st.lists(inputs(), min_size=5, max_size=30))
def test_faulty_messages_never_leave_the_acl_applied_in_limp(seq):
    cal = CAL["acl"]
    s = state(P.DRIVE, current_gear=2)
    for inp in seq:
        out, s = core.step(replace(inp, st_gbx_speeds=MsgStatus.TIMEOUT), s, cal)
        if out.phase == P.LIMP:
            assert out.T_ACL_req == 0.0 and out.tq_req_type == 0
    assert s.phase in (P.LIMP, P.ABORT, P.NEUTRAL)


# ------------------------------------------------------------ the guard itself
def _out(**kw):
    base = dict(phase=P.DRIVE, T_CL_req=380.0)
    base.update(kw)
    return TcuOutputs(**base)


def test_guard_refuses_two_gears(cal):
    inp = driving(cal, 2, 2000, 0.5)
    out, corrected = invariants.enforce(_out(sleeve_target_12=S.HIGH, sleeve_target_34=S.LOW), inp, 0.0, cal)
    assert corrected and (out.sleeve_target_12, out.sleeve_target_34) == (S.HIGH, S.NEUTRAL)


def test_guard_refuses_engagement_out_of_sync(cal):
    inp = driving(cal, 0, 3000, 0.5, omega_s=3000 * RPM / cal.tau(1))
    out, corrected = invariants.enforce(_out(phase=P.ENGAGE, sleeve_target_12=S.HIGH), inp, 0.0, cal)
    assert corrected and out.sleeve_target_12 == S.NEUTRAL
    # the same with the clutch open is the synchroniser's job
    inp_open = replace(inp, T_CL_cap=0.0)
    out, corrected = invariants.enforce(_out(phase=P.SYNCHRONISER, sleeve_target_12=S.HIGH, T_CL_req=0.0),
                                        inp_open, 0.0, cal)
    assert not corrected and out.sleeve_target_12 == S.HIGH


def test_guard_clamps_torque_and_acl(cal):
    inp = driving(cal, 2, 2000, 0.5, T_e_max=180.0, T_e_min=-25.0)
    out, corrected = invariants.enforce(_out(tq_req_type=3, tq_req_value=400.0, T_ACL_req=999.0,
                                             phase=P.SYNC), replace(inp, x_12=0.0), 0.0, cal)
    assert corrected and out.tq_req_value == 180.0 and out.T_ACL_req == cal.acl.T_cap
    out, _ = invariants.enforce(_out(tq_req_type=3, tq_req_value=-400.0), inp, 0.0, cal)
    assert out.tq_req_value == -25.0


def test_guard_refuses_tie_up(cal):
    inp = driving(cal, 2, 2000, 0.5)
    out, corrected = invariants.enforce(_out(T_ACL_req=100.0), inp, 0.0, cal)
    assert corrected and out.T_ACL_req == 0.0
    for ph in (P.HANDOVER, P.RELEASE, P.MOTORING_ASSIST):
        out, corrected = invariants.enforce(_out(phase=ph, T_ACL_req=100.0), inp, 0.0, cal)
        assert not corrected
    out, corrected = invariants.enforce(_out(phase=P.DISENGAGE, T_ACL_req=100.0), inp, 80.0, cal)
    assert corrected and out.T_ACL_req == 80.0


@pytest.mark.parametrize("strategy", ["acl", "amt", "mt"])
def test_checker_agrees_with_guard_on_clean_outputs(strategy):
    """The checker flags what the guard corrects (sanity of the test itself)."""
    cal = CAL[strategy]
    inp = driving(cal, 2, 2000, 0.5)
    bad = _out(T_ACL_req=100.0, sleeve_target_34=S.LOW, sleeve_target_12=S.HIGH)
    assert violations(inp, bad, 0.0, cal)
    fixed, _ = invariants.enforce(bad, inp, 0.0, cal)
    assert not violations(inp, fixed, 0.0, cal)
