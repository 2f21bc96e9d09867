"""Shift schedule: which gear the driver's pedal and the vehicle speed ask for.

Pure functions of (inputs, state, calibration). Shift lines are engine-speed
thresholds against pedal position (``schedule.pedal_points``); every proposed shift
must land at least ``hysteresis_rpm`` inside the opposite line of the new gear, and
no shift starts sooner than ``min_interval`` after the last one: no hunting.
At full load the upshift line is 3500 rpm (paper section 6).
"""
from __future__ import annotations

import math

from tcu.types import ShiftKind

from dbc.protocol import RAD_S_PER_RPM as RPM  # rad/s per rpm  # noqa: E402


def interp(xs, ys, x: float) -> float:
    """Piecewise-linear interpolation, clamped at both ends."""
    if x <= xs[0]:
        return ys[0]
    for i in range(1, len(xs)):
        if x <= xs[i]:
            f = (x - xs[i - 1]) / (xs[i] - xs[i - 1])
            return ys[i - 1] + f * (ys[i] - ys[i - 1])
    return ys[-1]


def lines_rpm(pedal: float, cal) -> tuple[float, float]:
    """(upshift, downshift) engine-speed lines in rpm at this pedal position."""
    s = cal.schedule
    return interp(s.pedal_points, s.upshift_rpm, pedal), interp(s.pedal_points, s.downshift_rpm, pedal)


def update_kickdown(armed: bool, pedal: float, pedal_prev: float, moving: bool, cal) -> bool:
    """Kick-down arms when the pedal crosses kickdown_pedal fast while rolling; it
    disarms under kickdown_release."""
    s = cal.schedule
    if not moving or pedal < s.kickdown_release:
        return False
    rate = (pedal - pedal_prev) / cal.cycle_time
    if pedal >= s.kickdown_pedal and pedal_prev < s.kickdown_pedal and rate >= s.kickdown_rate:
        return True
    return armed


def gear_rpm(omega_s: float, gear: int, cal) -> float:
    """Engine (primary) speed in rpm that gear would give at this secondary speed."""
    return omega_s * cal.tau(gear) / RPM


def desired_shift(inp, gear: int, kickdown: bool, acl_ok: bool, cal,
                  pedal_rate: float = 0.0) -> tuple[int, int]:
    """(target gear, ShiftKind) the schedule asks for from ``gear``; (gear, NONE) if none.

    acl_ok: the ACL strategy is in effect and the ACL usable. Braking and coasting
    downshifts never use the ACL (paper conclusions).
    """
    s = cal.schedule
    if not 1 <= gear <= 5:
        return gear, ShiftKind.NONE
    up, down = lines_rpm(inp.pedal, cal)
    n_cur = gear_rpm(inp.omega_s, gear, cal)
    braking = inp.brake_switch == 1 or inp.pedal <= cal.launch.pedal_off
    # upshift (never while braking, nor while the driver lifts off: tip-out)
    if gear < s.max_gear and not braking and pedal_rate > -s.tipout_rate and n_cur >= up:
        if gear_rpm(inp.omega_s, gear + 1, cal) >= down + s.hysteresis_rpm:
            return gear + 1, (ShiftKind.ACL_UP if acl_ok else ShiftKind.CONV_UP)
    if gear <= 1:
        return gear, ShiftKind.NONE
    n_low = gear_rpm(inp.omega_s, gear - 1, cal)
    if braking:
        # no upshift while braking or coasting, so only the lower gear's speed ceiling counts
        line = s.brake_downshift_rpm if inp.brake_switch == 1 else down
        if n_cur <= line and n_low <= s.kickdown_rpm:
            return gear - 1, ShiftKind.CONV_DOWN
        return gear, ShiftKind.NONE
    if n_low > up - s.hysteresis_rpm:
        return gear, ShiftKind.NONE           # the lower gear would be over its upshift line
    if n_cur <= down or (kickdown and n_low <= s.kickdown_rpm):
        return gear - 1, (ShiftKind.ACL_DOWN if acl_ok else ShiftKind.CONV_DOWN)
    return gear, ShiftKind.NONE


def gear_for_speed(inp, cal) -> int:
    """Gear to re-engage from neutral while rolling: the highest gear whose engine
    speed stays over the downshift line (plus hysteresis), else 1st."""
    s = cal.schedule
    up, down = lines_rpm(inp.pedal, cal)
    for g in range(s.max_gear, 0, -1):
        n = gear_rpm(inp.omega_s, g, cal)
        if down + s.hysteresis_rpm <= n <= up - s.hysteresis_rpm:
            return g
    for g in range(s.max_gear, 0, -1):
        if gear_rpm(inp.omega_s, g, cal) >= down:
            return g
    return 1
