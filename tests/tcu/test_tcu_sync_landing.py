"""The ACL upshift's SYNC landing (eq. 24-26 with tcu.core.sync_profile) on a small plant
stand-in: the primary shaft J* d(omega_p)/dt = T_e - T_ACL (eq. 18, gear out, main clutch
closed), the engine's torque the request a dead time later through the fast path's
first-order lag (engine.response_time_fast), the secondary shaft rising with the car.
For every shipped calibration and a dead time of 0, 20 and 40 ms on the fast path: the
shaft lands on (omega_p)_next without undershooting it by more than sync.dw_rpm, and is
within sync.dw_rpm by the planned time (T_sync_plan + land_time / 2 + the dead time the bus
shows) plus 0.03 s."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from tcu import core
from tcu.calibration import load_calibration
from tcu.types import ShiftKind as K, ShiftPhase as P
from tcu_helpers import RPM, driving, shifting

DATA = Path(core.__file__).parent / "data"
CALS = sorted(p.name for p in DATA.glob("calibration*.toml"))
SUB = 10                                  # plant steps per TCU cycle (1 ms)


def sync_upshift(cal, frm: int, to: int, rpm: float, delay: float, sync_L: float = 0.0,
                 acl_true: float = 1.0, a_x: float = 1.0):
    """Run one ACL upshift from its DISENGAGE's last cycle (neutral reached) through SYNC
    into ENGAGE on the stand-in; (undershoot rpm, time in band s, planned s, state)."""
    dt = cal.cycle_time
    h = dt / SUB
    v = cal.vehicle
    w_p = rpm * RPM
    w_s = w_p / cal.tau(frm)
    T_drv = 0.9 * 250.0
    inp0 = driving(cal, frm, rpm, 1.0, T_driver=T_drv, T_e=T_drv, a_x=a_x)
    s = shifting(P.DRIVE, K.ACL_UP, frm, to, sync_L=sync_L)
    c = core.Ctx(inp0, s, cal, core._derive(inp0, s, cal))
    core._plan_acl_shift(c)
    T_acl = s.T_acl_plateau
    s = replace(s, phase=P.DISENGAGE, acl_ramp=T_acl, prev_tq_type=1, prev_tq_value=T_acl)
    T_e, T_tgt = T_acl, T_acl            # the engine holding the ACL at the entry
    queue: list[tuple[float, float]] = []  # (time it acts, request)
    a_lag = 1.0 - math.exp(-h / cal.engine.response_time_fast)
    wdot_s = a_x / v.wheel_radius * v.final_ratio
    t, t_band, under, t_sync0 = 0.0, None, 0.0, None
    for k in range(80):
        inp = driving(cal, 0, rpm, 1.0, x_12=0.0, x_34=0.0, omega_s=w_s, omega_p=w_p, omega_e=w_p,
                      T_ACL_act=T_acl, T_e=T_e, T_driver=T_drv, a_x=a_x,
                      v_veh=w_s * v.wheel_radius / v.final_ratio)
        out, s = core.step(inp, s, cal)
        if s.phase == P.SYNC and t_sync0 is None:
            t_sync0 = t
        if t_sync0 is not None and s.phase not in (P.SYNC, P.ENGAGE):
            break
        if s.phase == P.ENGAGE and t - t_sync0 > 0.1 + (t_band or 1.0):
            break
        queue.append((t + delay, out.tq_req_value))
        for _ in range(SUB):
            while queue and queue[0][0] <= t + 1e-9:
                T_tgt = queue.pop(0)[1]
            T_e += (T_tgt - T_e) * a_lag
            w_p += (T_e - acl_true * T_acl) / cal.J_star * h
            w_s += wdot_s * h
            t += h
            if t_sync0 is not None:
                dw = (w_p - w_s * cal.tau(to)) / RPM
                under = max(under, -dw)
                if t_band is None and abs(dw) <= cal.sync.dw_rpm:
                    t_band = t - t_sync0
    assert t_sync0 is not None, "never entered SYNC"
    n_d = max(round(s.sync_L / dt) - 1, 0)
    planned = s.T_sync_plan + 0.5 * cal.sync.land_time + n_d * dt + cal.engine.response_time_fast
    return under, t_band, planned, s


@pytest.mark.parametrize("name", CALS)
@pytest.mark.parametrize("delay", [0.0, 0.02, 0.04])
@pytest.mark.parametrize("known", [False, True])
def test_sync_lands_without_undershoot_within_the_plan(name, delay, known):
    """1-2 and 2-3 at 90 % of the shift speed: no undershoot beyond sync.dw_rpm, in the band
    by the plan + 0.03 s, at every dead time, the first shift of a drive (the dead time
    measured in this SYNC: known False) as well as the next (known True: sync_L from before)."""
    cal = load_calibration(DATA / name)
    dt = cal.cycle_time
    L = (round(delay / dt) + 1) * dt if known else 0.0
    for frm, to in ((1, 2), (2, 3)):
        under, t_band, planned, s = sync_upshift(cal, frm, to, min(4000.0, 0.55 * cal.engine.max_rpm), delay, sync_L=L)
        assert s.sync_L == pytest.approx((round(delay / dt) + 1) * dt)     # the bus showed it
        assert under <= cal.sync.dw_rpm, f"{name} {frm}-{to} at {delay} s: {under:.0f} rpm under the target"
        assert t_band is not None and t_band <= planned + 0.03, \
            f"{name} {frm}-{to} at {delay} s: in the band after {t_band} s, planned {planned:.3f} s"


def test_sync_lands_with_a_pack_off_its_map():
    """The ACL 10 % stronger or weaker than the TCU's belief (the observer of eq. 18 takes
    it up): still no undershoot beyond sync.dw_rpm at 40 ms, and in the band within the
    plan + 0.05 s."""
    cal = load_calibration()
    for g in (0.9, 1.1):
        under, t_band, planned, _ = sync_upshift(cal, 1, 2, 4000.0, 0.04, sync_L=0.05, acl_true=g)
        assert under <= cal.sync.dw_rpm, f"pack x{g}: {under:.0f} rpm under"
        assert t_band is not None and t_band <= planned + 0.05, f"pack x{g}: {t_band} s vs {planned:.3f}"


def test_sync_profile_shape():
    """sync_profile: dw0 at 0, eq. 24's slope dw0 / T_sync until the landing, zero slope and
    zero relative speed at T_sync + t_land / 2, monotone."""
    dw0, T, tl = 150.0, 0.16, 0.03
    f = core.sync_profile
    assert f(dw0, T, tl, 0.0) == dw0
    assert f(dw0, T, tl, 0.05) == pytest.approx(dw0 - dw0 / T * 0.05)
    end = T + 0.5 * tl
    assert f(dw0, T, tl, end) == pytest.approx(0.0, abs=1e-9)
    assert f(dw0, T, tl, end + 0.1) == 0.0
    h = 1e-5
    assert (f(dw0, T, tl, end - h) - f(dw0, T, tl, end - 2 * h)) / h == pytest.approx(0.0, abs=dw0 / T * 0.01)
    xs = [f(dw0, T, tl, i * 0.001) for i in range(200)]
    assert all(b <= a for a, b in zip(xs, xs[1:]))
    assert f(dw0, T, 0.0, T) == pytest.approx(0.0)            # land_time 0: the bare ramp
