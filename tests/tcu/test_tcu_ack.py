"""TORQUE_INTERVENTION_IGNORED from the ECU's own acknowledgement (TqIntervState): an
EXACT request the ECU reports as NONE for ``supervision.ack_time`` is an ignored
intervention (the torque-deviation check stays for LIMIT_DOWN and RAISE, which the
ECU only reports while they bite)."""
from __future__ import annotations

from dataclasses import replace

from tcu import supervision
from tcu.types import FaultCode as F, ShiftPhase as P, TqReqType as Q
from tcu_helpers import driving, shifting, step


def _run(cal, interv, cycles):
    s = shifting(P.SYNC, prev_tq_type=Q.EXACT, prev_tq_value=120.0, T_ACL_expected=150.0,
                 prev_T_ACL_req=150.0)
    inp = driving(cal, 0, 3000, 1.0, x_12=0.0, T_ACL_act=150.0, interv_state=interv)
    for _ in range(cycles):
        out, s = step(inp, s, cal)
    return out, s


def test_an_unacknowledged_exact_request_is_ignored_after_ack_time(cal):
    n = round(cal.supervision.ack_time / 0.01)
    out, s = _run(cal, Q.NONE, n - 1)
    assert not s.faults_latched & supervision.bit(F.TORQUE_INTERVENTION_IGNORED)
    out, s = step(driving(cal, 0, 3000, 1.0, x_12=0.0, T_ACL_act=150.0, interv_state=Q.NONE),
                  s, cal)
    assert s.faults_latched & supervision.bit(F.TORQUE_INTERVENTION_IGNORED)
    assert out.fault_code == F.TORQUE_INTERVENTION_IGNORED


def test_an_acknowledged_exact_request_is_no_fault(cal):
    out, s = _run(cal, Q.EXACT, 20)
    assert not s.faults_latched & supervision.bit(F.TORQUE_INTERVENTION_IGNORED)
    assert s.ack_miss_time == 0.0


def test_one_missing_acknowledgement_resets(cal):
    n = round(cal.supervision.ack_time / 0.01)
    out, s = _run(cal, Q.NONE, n - 1)
    ok = driving(cal, 0, 3000, 1.0, x_12=0.0, T_ACL_act=150.0, interv_state=Q.EXACT)
    out, s = step(ok, replace(s, phase=P.SYNC), cal)
    assert s.ack_miss_time == 0.0
    out, s = _run(cal, Q.NONE, n - 1)
    assert not s.faults_latched & supervision.bit(F.TORQUE_INTERVENTION_IGNORED)
