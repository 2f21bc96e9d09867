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
    s = state(P.DRIVE, current_gear=1, time_since_shift=0.0, pedal_prev=1.0)   # floored before: no kick-down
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


def test_kickdown_gear_from_the_predicted_speed_gain(cal):
    # 4th at 70 km/h (2490 rpm): 3rd pulls harder for longer than the
    # gap costs -> kick-down; 4th at 3300 rpm: 3rd (4360 rpm) would be back at its upshift
    # line within the horizon, a second gap: it would not gain speed -> no kick-down
    low = driving(cal, 4, 2490, 1.0)
    assert schedule.kickdown_gain(low, 4, 3, cal) > 0.0
    assert schedule.kickdown_target(low, 4, cal) == 3
    high = driving(cal, 4, 3300, 1.0)
    assert schedule.kickdown_gain(high, 4, 3, cal) < 0.0
    assert schedule.kickdown_target(high, 4, cal) == 4
    assert want(cal, 4, 3300, 1.0, kickdown=True) == (4, K.NONE)


def test_kickdown_uses_the_ecu_full_load_torque(cal):
    # ECU_Engine2 says the engine gives half its model's torque now: the same ratio scales
    # every gear's prediction, so the gain halves too
    inp = driving(cal, 4, 2490, 1.0)
    half = replace(inp, T_e_max=0.5 * schedule.full_load(2490, inp, cal))
    assert schedule.predicted_accel(half, 3, cal) < 0.55 * schedule.predicted_accel(inp, 3, cal)


def test_kickdown_armed_during_an_upshift_and_holds_the_power_peak_line(cal):
    s = state(P.HANDOVER, current_gear=3, from_gear=3, target_gear=4, kind=K.ACL_UP, pedal_prev=0.5)
    out, s = step(driving(cal, 3, 3500, 1.0), s, cal)
    assert s.kickdown
    # armed: full throttle goes up near the power peak, not at the 3500 rpm line
    assert want(cal, 3, 3600, 1.0, kickdown=True) == (3, K.NONE)
    assert want(cal, 3, cal.schedule.kickdown_upshift_rpm + 1, 1.0, kickdown=True) == (4, K.ACL_UP)
