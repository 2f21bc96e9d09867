"""The ACL upshift's handover and release under a time budget (docs/comfort.md): the plateau
the ACL can reach, the engine's dead time timed on the bus and led, the budget's terms,
the eq. 9 tail without the anti-jerk's correction in its ramp."""
from __future__ import annotations

from dataclasses import replace

import pytest

from tcu import core
from tcu.types import ShiftKind as K, ShiftPhase as P

from tcu_helpers import driving, shifting


def _ctx(cal, inp, s):
    return core.Ctx(inp, s, cal, core._derive(inp, s, cal))


def _handover(cal, **kw):
    """Entering the 1->2 handover at full throttle, 3500 rpm in 1st."""
    inp = driving(cal, gear=1, rpm=3500.0, pedal=1.0, T_e=250.0, T_driver=250.0, a_x=4.6)
    s = shifting(P.HANDOVER, kind=K.ACL_UP, frm=1, to=2, **kw)
    s.prev_tq_limit = 250.0
    return inp, s


def test_handover_plateau_capped_at_what_a_weak_acl_reaches(cal):
    # a learned gain of 0.75: the request cap acl.T_cap carries 0.75 T_cap of true torque
    inp, s = _handover(cal, T_acl_plateau=280.0, acl_gain=0.75, T_sync_plan=0.15)
    core._plan_handover(_ctx(cal, inp, s))
    reach = 0.75 * cal.acl.T_cap * (1.0 - cal.planning.acl_margin)
    assert s.T_acl_plateau == pytest.approx(reach)
    assert s.T_acl_ho <= reach + 1e-9
    # the nominal ACL keeps its plateau
    inp, s = _handover(cal, T_acl_plateau=180.0, acl_gain=1.0, T_sync_plan=0.15)
    core._plan_handover(_ctx(cal, inp, s))
    assert s.T_acl_plateau == pytest.approx(180.0)


def test_time_budget_takes_the_engines_dead_time_off_the_ramps(cal):
    inp, s = _handover(cal, T_acl_plateau=200.0, T_sync_plan=0.16)
    core._plan_handover(_ctx(cal, inp, s))
    j0 = s.traj_jerk
    cf = cal.comfort
    assert j0 > 0.0
    inp, s = _handover(cal, T_acl_plateau=200.0, T_sync_plan=0.16, sync_L=0.05)
    core._plan_handover(_ctx(cal, inp, s))
    # the same two steps in 50 ms less: the jerk that fits rises by budget / (budget - L)
    budget = (cf.shift_time_max - cf.time_margin - 0.16 - cf.t_between - 2.0 * cf.corner_time)
    assert s.traj_jerk == pytest.approx(j0 * budget / (budget - 0.05), rel=1e-6)
    assert s.traj_lead == pytest.approx(0.05 - cal.cycle_time)
    # a dead time within the loop's own latency is not led
    inp, s = _handover(cal, T_acl_plateau=200.0, T_sync_plan=0.16, sync_L=cal.sync.dead_time_min)
    core._plan_handover(_ctx(cal, inp, s))
    assert s.traj_lead == 0.0 and s.traj_jerk == pytest.approx(j0)


def _run_handover(cal, delay_cycles: int, n: int = 12):
    """The handover's output function cycle by cycle with an engine whose torque is its
    request of delay_cycles cycles before (the bus and a spark dead time)."""
    inp, s = _handover(cal, T_acl_plateau=200.0, T_sync_plan=0.16)
    core._enter(_ctx(cal, inp, s), P.HANDOVER)
    reqs, T_e = [], 250.0
    for k in range(n):
        s.phase_time = k * cal.cycle_time
        if k >= delay_cycles:
            T_e = reqs[k - delay_cycles]
        inp = replace(inp, T_e=T_e)
        o = core.Out()
        core.o_handover(_ctx(cal, inp, s), o)
        reqs.append(o.tq_value)
    return s, reqs


@pytest.mark.parametrize("cycles", [1, 3, 5])
def test_handover_times_the_engines_dead_time_on_its_first_step(cal, cycles):
    s, reqs = _run_handover(cal, cycles)
    assert abs(reqs[0] - 250.0) >= cal.sync.dead_time_step      # the trajectory's first step
    assert s.traj_L == pytest.approx(cycles * cal.cycle_time)
    c = _ctx(cal, driving(cal), s)
    if cycles * cal.cycle_time > cal.sync.dead_time_min:
        assert core.engine_dead_time(c) == pytest.approx(cycles * cal.cycle_time)
        # timed in this handover: the lead grows in at half the time since, up to L - a cycle
        assert s.traj_lead == pytest.approx(-(cycles - 1) * cal.cycle_time)
        s.phase_time = s.ho_t0 + 0.01
        assert core.engine_lead(c) == pytest.approx(0.005)
        s.phase_time = s.ho_t0 + 1.0
        assert core.engine_lead(c) == pytest.approx((cycles - 1) * cal.cycle_time)
    else:
        assert core.engine_dead_time(c) == 0.0 and core.engine_lead(c) == 0.0


def test_engine_lead_puts_the_delayed_engine_torque_on_its_trajectory(cal):
    """A dead time D: the engine's torque at t is its request of t - D. With the lead
    (D less the cycle _traj_engine allows) the torque that arrives is the trajectory's,
    without it the trajectory's of D earlier."""
    inp, s = _handover(cal, T_acl_plateau=200.0, T_sync_plan=0.16)
    c = _ctx(cal, inp, s)
    core._plan_handover(c)
    D, dt = 0.05, cal.cycle_time
    A, g = s.T_acl_ho, s.from_gear

    def req(t, lead):
        s.traj_lead = lead
        # an ACL on its plan: its measured torque that of one cycle before
        cc = _ctx(cal, replace(inp, T_ACL_act=core._traj(cc0, t - dt, g, False) * A), s)
        return core._traj_engine(cc, t, g, s.traj_T0, s.traj_T1, -1.0)

    cc0 = c
    err = {0.0: 0.0, D - dt: 0.0}
    for lead in err:
        for k in range(5, int(s.traj_time / dt)):
            t = k * dt
            arrived = req(t - D + dt, lead)        # the request made D - dt earlier
            wanted = req(t, 0.0)                   # what the trajectory wants now
            err[lead] = max(err[lead], abs(arrived - wanted))
    assert err[0.0] > 10.0                     # Nm: a dead time the trajectory does not lead shows
    assert err[D - dt] < 1.0, err              # led: the torque that arrives is the one wanted


def test_eq9_tail_ramps_from_the_request_without_the_antijerk(cal):
    """After the trajectory the engine ramps toward eq. 9's torque from the last request
    less the anti-jerk's correction (which acts on top: ramping from it integrated it)."""
    inp, s = _handover(cal, T_acl_plateau=200.0, T_sync_plan=0.16)
    c = _ctx(cal, inp, s)
    core._plan_handover(c)
    s.phase_time = s.traj_time + cal.comfort.corner_time + 0.05
    s.prev_tq_type, s.prev_tq_value, s.aj_T = core.Q.EXACT, 240.0, 20.0
    s.acl_ramp = s.T_acl_ho
    o = core.Out()
    core.o_handover(_ctx(cal, replace(inp, a_x=1.3, T_ACL_act=s.T_acl_ho), s), o)
    assert o.tq_value <= 220.0 + 1e-9


# ------------------------------------------------ the planned trajectory's jerk bound, the budget
def _rate(f, t, h=1e-5):
    return (f(t + h) - f(t - h)) / (2.0 * h)


@pytest.mark.parametrize("T0,t_c", [(0.18, 0.05), (0.05, 0.05), (0.3, 0.0), (0.02, 0.05)])
def test_s_curve_rate_never_exceeds_its_plateau(T0, t_c):
    """The progress rate of the S-curve (without the mode's inverse or a lead) is at most
    1/T0 and the curve takes T0 + min(t_c, T0): the trajectory's jerk is at most the one it
    was planned at, the time the one trajectory_time and the corner give."""
    f = lambda t: core.s_curve(t, T0, t_c)
    T = T0 + min(t_c, T0)
    ts = [T * k / 400.0 for k in range(1, 400)]
    assert max(_rate(f, t) for t in ts) <= (1.0 / T0) * (1.0 + 1e-4)
    assert f(0.0) == 0.0 and f(T) == 1.0 and f(T - 1e-3) < 1.0


def test_planned_handover_jerk_is_its_planned_jerk(cal):
    """The wheel-torque change the handover plans, dW along the S-curve, moves the car at
    no more than jerk_max (the planned jerk: here the budget's), and reaches it."""
    inp, s = _handover(cal, T_acl_plateau=200.0, T_sync_plan=0.16)
    c = _ctx(cal, inp, s)
    core._plan_handover(c)
    v, i = cal.vehicle, cal.tau(1)
    dW = abs(s.traj_T0 * i - (s.traj_T1 * i - s.T_acl_ho * (i - cal.tau(5))))
    k = v.final_ratio / (v.wheel_radius * core.m_eq(cal, 1))
    f = lambda t: core._traj(c, t, 1, False)
    T = s.traj_time + cal.comfort.corner_time
    jerk = max(abs(_rate(f, T * n / 300.0)) * dW * k for n in range(1, 300))
    assert jerk == pytest.approx(core.jerk_max(c, 1), rel=2e-3)


def test_budget_plans_both_steps_at_one_jerk(cal):
    """The handover plans its own step and the release's in the budget (shift_time_max less
    the margin, the planned sync, t_between and both corners) at one jerk: each step's ramp
    takes time in proportion to its size."""
    inp, s = _handover(cal, T_acl_plateau=200.0, T_sync_plan=0.16)
    c = _ctx(cal, inp, s)
    core._plan_handover(c)
    cf, v, i, j = cal.comfort, cal.vehicle, cal.tau(1), cal.tau(2)
    budget = cf.shift_time_max - cf.time_margin - 0.16 - cf.t_between - 2.0 * cf.corner_time
    da_ho = abs(s.traj_T0 * i - (s.traj_T1 * i - s.T_acl_ho * (i - cal.tau(5)))) * v.final_ratio \
        / (v.wheel_radius * core.m_eq(cal, 1))
    da_rel = abs(c.T_drv() * j - s.T_acl_ho * cal.tau(5)) * v.final_ratio / (v.wheel_radius * core.m_eq(cal, 2))
    assert s.traj_jerk == pytest.approx((da_ho + da_rel) / budget, rel=1e-9)
    # the handover's ramp is its share of the budget
    assert s.traj_time == pytest.approx(budget * da_ho / (da_ho + da_rel), rel=1e-9)
    # a longer planned sync leaves less: a higher jerk
    inp, s2 = _handover(cal, T_acl_plateau=200.0, T_sync_plan=0.2)
    core._plan_handover(_ctx(cal, inp, s2))
    assert s2.traj_jerk > s.traj_jerk


def test_release_replans_on_what_is_left_up_to_jerk_fit_max(cal):
    """The release plans its step in what shift_time_max (less the margin and its corner)
    leaves after the phases before; where that is too little the jerk rises only up to
    comfort.jerk_fit_max at the pedal."""
    def release(shift_time):
        inp = driving(cal, gear=2, rpm=2300.0, pedal=1.0, T_e=215.0, T_driver=250.0,
                      a_x=1.3, T_ACL_act=200.0)
        s = shifting(P.RELEASE, kind=K.ACL_UP, frm=1, to=2)
        s.prev_tq_type, s.prev_tq_value, s.acl_ramp, s.shift_time = core.Q.EXACT, 215.0, 200.0, shift_time
        c = _ctx(cal, inp, s)
        core._plan_release(c)
        return c, s
    cf = cal.comfort
    c, s = release(0.30)                                          # room: at jerk_max, early
    assert core.jerk_max(c, 2) == pytest.approx(cf.jerk_max[-1])
    assert s.traj_time < cf.shift_time_max - cf.time_margin - 0.30 - cf.corner_time
    c, s = release(0.60)                                          # the jerk that fits: on time
    left = cf.shift_time_max - cf.time_margin - 0.60 - cf.corner_time
    assert cf.jerk_max[-1] < core.jerk_max(c, 2) < cf.jerk_fit_max[-1]
    assert s.traj_time == pytest.approx(left, rel=1e-9)
    c, s = release(0.74)                                          # a late SYNC: little left
    assert core.jerk_max(c, 2) == pytest.approx(cf.jerk_fit_max[-1])
    assert s.traj_time > cf.shift_time_max - cf.time_margin - 0.74 - cf.corner_time


def test_handover_lead_leads_the_engines_share_only(cal):
    """comfort.handover_lead: the handover's wheel-torque command q = p + lead p' (+ the
    mode's inverse), in [0, 1], ending when p ends; the ACL's share (ff False) and the
    release keep p."""
    lead = 0.03
    T0, t_c = 0.2, 0.05
    for t in (0.0, 0.01, 0.1, 0.2, 0.249, 0.25, 0.3):
        q = core.s_curve(t, T0, t_c, 0.0, lead)
        p = core.s_curve(t, T0, t_c)
        assert 0.0 <= q <= 1.0
        assert q == pytest.approx(min(p + lead * _rate(lambda x: core.s_curve(x, T0, t_c), t), 1.0), abs=1e-6) \
            or t in (0.0, 0.25)
    assert core.s_curve(0.1, T0, t_c, 0.0, lead) - core.s_curve(0.1, T0, t_c) == pytest.approx(lead / T0)
    assert core.s_curve(T0 + t_c, T0, t_c, 0.0, lead) == 1.0
    cf = replace(cal.comfort, handover_lead=[lead, 0.0, 0.0, 0.0, 0.0])
    cal2 = replace(cal, comfort=cf)
    inp, s = _handover(cal2, T_acl_plateau=200.0, T_sync_plan=0.16)
    c = _ctx(cal2, inp, s)
    core._plan_handover(c)
    t = 0.5 * s.traj_time
    c0 = _ctx(cal, inp, s)
    assert core._traj(c, t, 1) - core._traj(c0, t, 1) == pytest.approx(lead / s.traj_time, rel=1e-3)
    assert core._traj(c, t, 1, False) == core._traj(c0, t, 1, False)     # the ACL's share: p
    s.phase = P.RELEASE
    assert core._traj(c, t, 1) == core._traj(c0, t, 1)                    # the release: no lead
