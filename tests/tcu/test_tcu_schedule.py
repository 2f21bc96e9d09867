"""Shift schedule: lines against pedal with hysteresis, kick-down, no hunting."""
from __future__ import annotations

from dataclasses import replace

from tcu import schedule
from tcu.types import ShiftKind as K, ShiftPhase as P
from tcu_helpers import driving, state, step


def want(cal, gear, rpm, pedal, kickdown=False, acl=True, rate=0.0, **kw):
    return schedule.desired_shift(driving(cal, gear, rpm, pedal, **kw), gear, kickdown, acl, cal, rate)


def test_full_load_upshift_at_3500(cal):
    for g in (1, 2, 3):
        assert want(cal, g, 3490, 1.0) == (g, K.NONE)
        assert want(cal, g, 3500.5, 1.0) == (g + 1, K.ACL_UP)
    assert want(cal, 1, 3500.5, 1.0, acl=False) == (2, K.CONV_UP)


def test_part_load_upshifts_earlier(cal):
    up_half, _ = schedule.lines_rpm(0.5, cal)
    assert up_half < 3500
    assert want(cal, 2, up_half + 10, 0.5)[1] == K.ACL_UP


def test_no_hunting_after_an_upshift(cal):
    """At the upshift point of every gear and pedal, the new gear wants no downshift."""
    for pedal in (0.1, 0.3, 0.5, 0.8, 1.0):
        up, _ = schedule.lines_rpm(pedal, cal)
        for g in (1, 2, 3, 4):
            tgt, kind = want(cal, g, up + 1, pedal)
            if kind == K.NONE:
                continue
            rpm_new = (up + 1) * cal.tau(tgt) / cal.tau(g)
            assert want(cal, tgt, rpm_new, pedal) == (tgt, K.NONE), (pedal, g)


def test_no_hunting_after_a_downshift(cal):
    for pedal in (0.1, 0.3, 0.5, 0.8, 1.0):
        _, down = schedule.lines_rpm(pedal, cal)
        for g in (2, 3, 4, 5):
            tgt, kind = want(cal, g, down - 1, pedal)
            if kind == K.NONE:
                continue
            rpm_new = (down - 1) * cal.tau(tgt) / cal.tau(g)
            assert want(cal, tgt, rpm_new, pedal)[1] == K.NONE, (pedal, g)


def test_power_downshift_uses_the_acl_braking_does_not(cal):
    assert want(cal, 3, 1200, 0.5) == (2, K.ACL_DOWN)
    assert want(cal, 3, 1300, 0.0, brake_switch=1) == (2, K.CONV_DOWN)
    assert want(cal, 3, 1500, 0.0, brake_switch=1) == (3, K.NONE)


def test_kickdown_arms_on_a_fast_pedal_and_downshifts(cal):
    armed = schedule.update_kickdown(False, 1.0, 0.5, True, cal)
    assert armed
    assert not schedule.update_kickdown(False, 1.0, 0.99, True, cal)    # slow pedal
    assert not schedule.update_kickdown(True, 0.5, 1.0, True, cal)      # released
    assert not schedule.update_kickdown(False, 1.0, 0.5, False, cal)    # not rolling
    # 4th at 2400 rpm, full pedal: no normal downshift, kick-down -> 3rd
    assert want(cal, 4, 2400, 1.0) == (4, K.NONE)
    assert want(cal, 4, 2400, 1.0, kickdown=True) == (3, K.ACL_DOWN)
    # but never into a gear over its upshift line
    assert want(cal, 2, 2400, 1.0, kickdown=True) == (2, K.NONE)


def test_tip_out_suppresses_the_upshift(cal):
    assert want(cal, 3, 2600, 0.2)[1] == K.ACL_UP
    assert want(cal, 3, 2600, 0.2, rate=-3.0) == (3, K.NONE)


def test_min_interval_between_shifts(cal):
    inp = driving(cal, 1, 3600, 1.0)
    s = state(P.DRIVE, current_gear=1, time_since_shift=0.0)
    out, s = step(inp, s, cal)
    assert out.phase == P.DRIVE
    s = replace(s, time_since_shift=cal.schedule.min_interval)
    out, s = step(inp, s, cal)
    assert out.phase == P.HANDOVER


def test_kickdown_through_step(cal):
    s = state(P.DRIVE, current_gear=4)
    out, s = step(driving(cal, 4, 2400, 0.5), s, cal)
    assert out.phase == P.DRIVE and not s.kickdown
    out, s = step(driving(cal, 4, 2400, 1.0), s, cal)
    assert out.phase == P.HANDOVER and s.kind == K.ACL_DOWN and s.target_gear == 3


def test_gear_for_speed(cal):
    inp = driving(cal, 3, 2500, 0.3)
    g = schedule.gear_for_speed(inp, cal)
    up, down = schedule.lines_rpm(0.3, cal)
    n = schedule.gear_rpm(inp.omega_s, g, cal)
    assert down < n < up
