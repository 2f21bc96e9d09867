"""The TCU core: one pure, fixed-step function per 10 ms cycle.

    outputs, state = step(inputs, state, cal)

No I/O, no clock, no globals that change: the cycle time is ``cal.cycle_time``, all
memory is in ``TcuState`` (scalars only) and every tunable comes from ``cal``. A
cycle runs, in this order:

1. ``_derive``: measured gear, speed differences (eq. 1-4), primary acceleration.
2. ``supervision.evaluate``: message statuses, plausibility, actuator and engine
   following -> active and latched fault masks.
3. The transition table ``TRANSITIONS`` (data: source phase, destination, guard,
   action): the first row of the current phase whose guard holds fires (at most one
   per cycle), its action runs and the entry action of the new phase.
4. The output function of the (new) phase: ``_OUTPUT[phase]``.
5. ``invariants.enforce``: the last line of defence (never two gears, no engagement
   above the speed limit, torque and ACL requests inside their limits, no tie-up).

Phases and numbers are the DBC's ShiftPhase table. The ACL upshift is HANDOVER
(eq. 9) -> DISENGAGE -> SYNC (eq. 24-26) -> ENGAGE -> RELEASE; the conventional
AMT / MT shift is TORQUE_CUT -> CLUTCH_OPEN -> DISENGAGE -> SYNCHRONISER ->
CLUTCH_CLOSE -> TORQUE_RESUME.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

from tcu import adaptation, antijerk, downshift, invariants, launch, planning, schedule, supervision, wheelslip
from tcu.supervision import bit
from tcu.types import (ClutchState, EngineState, FaultCode as F, Gear, MsgStatus, ShiftKind as K,
                       ShiftPhase as P, SleeveTarget as S, Strategy, TcuInputs, TcuOutputs,
                       TcuState, TqLimit, TqReqPath, TqReqType as Q)

from dbc.protocol import RAD_S_PER_RPM as RPM  # rad/s per rpm  # noqa: E402
MM = 1.0e-3            # m per mm


# --------------------------------------------------------------------------- helpers
def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def ramp(prev: float, target: float, rate: float, dt: float) -> float:
    """Move prev toward target by at most rate*dt; lands exactly on target."""
    d = rate * dt
    if target > prev + d:
        return prev + d
    if target < prev - d:
        return prev - d
    return target


def rail_of(gear: int) -> int:
    """12 for gears 1, 2; 34 for gears 3, 4; 0 otherwise."""
    return 12 if gear in (1, 2) else 34 if gear in (3, 4) else 0


def side_of(gear: int) -> int:
    return S.LOW if gear in (1, 3) else S.HIGH if gear in (2, 4) else S.NEUTRAL


def rails_for(gear: int) -> tuple[int, int]:
    """(sleeve_target_12, sleeve_target_34) that engage gear (5 and 0: both neutral)."""
    if gear in (1, 2):
        return side_of(gear), S.NEUTRAL
    if gear in (3, 4):
        return S.NEUTRAL, side_of(gear)
    return S.NEUTRAL, S.NEUTRAL


def gear_of(rail: int, target: int) -> int:
    if target == S.NEUTRAL:
        return 0
    return (1 if target == S.LOW else 2) if rail == 12 else (3 if target == S.LOW else 4)


@dataclass
class Sig:
    """Quantities derived from the inputs once per cycle."""
    gear_meas: int        # gear engaged by sleeve position (5 = ACL locked, both neutral), 15 undefined
    neutral12: bool
    neutral34: bool
    tau_cur: float
    wdot_p: float         # rad/s^2 primary acceleration in the current gear (from a_x)
    wdot_p_f: float       # rad/s^2 the same from the low-passed a_x (the handover's eq. 9)
    wdot_pm_f: float      # rad/s^2 the primary shaft's own acceleration (its speed), low-passed
    clutch_open: bool
    slip_cl: float        # rad/s omega_e - omega_p
    T_lo: float           # Nm torque request floor
    T_hi: float           # Nm torque request ceiling
    engine_running: bool


class Ctx:
    """Everything a guard, action or output function sees in one cycle."""
    __slots__ = ("inp", "s", "cal", "sig", "need_limp", "abort_req", "stalled")

    def __init__(self, inp: TcuInputs, s: TcuState, cal, sig: Sig):
        self.inp, self.s, self.cal, self.sig = inp, s, cal, sig
        self.need_limp = False
        self.abort_req = False
        self.stalled = False

    # small vocabulary used by guards and outputs -----------------------------------
    def x(self, gear: int) -> float:
        """Sleeve position [mm] of the rail carrying gear, signed toward it (+ = toward)."""
        r = rail_of(gear)
        if r == 0:
            return 0.0
        x = (self.inp.x_12 if r == 12 else self.inp.x_34) / MM
        return -x if side_of(gear) == S.LOW else x

    def engaged(self, gear: int) -> bool:
        if gear == 5:
            return self.sig.gear_meas == 5
        return 1 <= gear <= 4 and self.x(gear) >= self.cal.sleeve.engaged_mm

    def dw(self, gear: int) -> float:
        """omega_p - omega_s tau_gear [rad/s]: what synchronisation must remove."""
        return self.inp.omega_p - self.inp.omega_s * self.cal.tau(gear)

    def dw_rpm(self, gear: int) -> float:
        return abs(self.dw(gear)) / RPM

    def strategy(self) -> int:
        if self.s.acl_inhibit and self.cal.strategy_id == Strategy.ACL_AMT:
            return Strategy.AMT
        return self.cal.strategy_id

    def conv(self):
        """Timings of the conventional sequence in effect (MT driver or AMT)."""
        return self.cal.mt if self.strategy() == Strategy.MT else self.cal.amt

    def T_drv(self) -> float:
        return clamp(self.inp.T_driver, self.sig.T_lo, self.sig.T_hi)


def torque_limits(inp: TcuInputs, cal) -> tuple[float, float]:
    """(floor, ceiling) of a torque request: the calibration's engine limits, narrowed
    by the ECU's own (ECU_Engine2) when those are valid and consistent (invariant 3)."""
    return invariants.torque_bounds(inp, cal)


# ------------------------------------------------ jerk-limited torque trajectories
# Every torque ramp of a shift is planned from the longitudinal
# jerk it gives: a wheel torque W changing at dW/dt moves the car at
# jerk = dW/dt * tau_f / (R m_eq), with m_eq = m + J* (tau tau_f / R)^2 the mass the
# wheels drive while the engine is coupled through gear tau (J* = J_e + J_p, sec. 5.1).
# W is referred to the primary side: W = T_g tau_gear + T_ACL tau_V (eq. 5).
def m_eq(cal, gear: int) -> float:
    """kg, equivalent translational mass with the engine coupled through gear (0: none)."""
    v = cal.vehicle
    k = cal.tau(gear) * v.final_ratio / v.wheel_radius
    return v.mass + cal.J_star * k * k


def jerk_max(c: Ctx, gear: int = 0) -> float:
    """m/s^3, the calibrated jerk limit at this pedal (load); the same in every gear (the
    trajectories are shaped so that the car's jerk is the planned one: s_curve)."""
    cf = c.cal.comfort
    j = schedule.interp(cf.pedal_points, cf.jerk_max, c.inp.pedal)
    if c.s.kind == K.ACL_UP and c.s.traj_jerk > j:
        # this shift's, planned to fit comfort.shift_time_max (_plan_handover, _plan_release)
        return min(c.s.traj_jerk, max(j, schedule.interp(cf.pedal_points, cf.jerk_fit_max, c.inp.pedal)))
    return j


def trajectory_time(c: Ctx, dW: float, gear: int) -> float:
    """s a change dW [Nm, primary side times ratio] of wheel torque takes at jerk_max
    (the ramp's part at full jerk; s_curve adds comfort.corner_time)."""
    v = c.cal.vehicle
    return abs(dW) * v.final_ratio / (v.wheel_radius * jerk_max(c, gear) * m_eq(c.cal, gear))


def jerk_rate(c: Ctx, gear: int, d_tau: float) -> float:
    """Nm/s of a torque acting through the ratio d_tau that keeps the jerk at jerk_max
    (no limit, 1e9 Nm/s, when the torque does not reach the wheels: d_tau = 0)."""
    v = c.cal.vehicle
    if d_tau == 0.0:
        return 1.0e9
    return jerk_max(c, gear) * m_eq(c.cal, gear) * v.wheel_radius / (v.final_ratio * abs(d_tau))


def shuffle_omega(cal, gear: int) -> float:
    """rad/s, the shuffle mode with the engine coupled through gear (0: none known)."""
    return 2.0 * math.pi * cal.comfort.shuffle_hz[gear - 1] if 1 <= gear <= 5 else 0.0


def s_curve(t: float, T0: float, t_c: float, omega: float = 0.0, lead: float = 0.0) -> float:
    """0..1 along a jerk-limited S-curve: the progress rate rises over t_c to 1/T0 on a
    half cosine (so the snap is continuous), holds, and falls the same way (a trapezoid of
    jerk at the car with rounded corners; total T0 + t_c). With omega > 0 the shuffle
    mode's inverse is added, q = p + p''/omega^2, so that a lightly damped mode
    a'' + 2 zeta omega a' + omega^2 a = omega^2 a_cmd (+ 2 zeta omega a_cmd') follows p
    itself (to first order in zeta the damping terms cancel) instead of ringing at the
    corners: the command leads at the start and eases off before the end. With lead > 0
    a first-order lead is added too, q += lead p' (a driveline that answers like a lag of
    about that time constant: the car's acceleration follows p instead of p delayed by
    lead; comfort.handover_lead). p' <= 1/T0 everywhere: the planned jerk bound."""
    if T0 <= 0.0:
        return 1.0
    t_c = min(t_c, T0)
    T = T0 + t_c
    v = 1.0 / T0
    if t <= 0.0:
        return 0.0
    if t >= T:
        return 1.0
    if t_c <= 0.0:
        return min(t * v + (lead * v if lead > 0.0 else 0.0), 1.0)
    k = math.pi / t_c
    if t < t_c:
        p, rate, acc = (0.5 * v * (t - math.sin(k * t) / k), 0.5 * v * (1.0 - math.cos(k * t)),
                        0.5 * v * k * math.sin(k * t))
    elif t < T0:
        p, rate, acc = v * (t - 0.5 * t_c), v, 0.0
    else:
        r = T - t
        p, rate, acc = (1.0 - 0.5 * v * (r - math.sin(k * r) / k), 0.5 * v * (1.0 - math.cos(k * r)),
                        -0.5 * v * k * math.sin(k * r))
    if omega > 0.0:
        p += acc / (omega * omega)
    if lead > 0.0:
        p += lead * rate
    return clamp(p, 0.0, 1.0)


def _traj_acl(c: Ctx, t: float, gear: int, lead: float = 0.0) -> float:
    """The ACL's share of the trajectory: the S-curve without the mode's inverse (the
    engine's fast path makes that, _traj_engine), its pressure lag inverted, p + lead p'
    (first order, acl.lead_time; p' of the planned profile itself, so no chatter)."""
    h = 0.5 * c.cal.cycle_time
    t = t + lead                          # the request acts that much later (bus, valve, fill)
    dp = (_traj(c, t + h, gear, False) - _traj(c, t - h, gear, False)) / (2.0 * h)
    return _traj(c, t, gear, False) + c.cal.acl.lead_time * dp


def _traj_engine(c: Ctx, t: float, gear: int, T0: float, T1: float, acl_sign: float) -> float:
    """Nm engine request along the trajectory: the wheel torque W = T_e tau_g - T_ACL
    (tau_g - tau_V) on the progress q with the mode's inverse, the engine (fast path)
    making whatever the ACL does not: T_e = T0 + q (T1 - T0) -+ (ACL planned on q - ACL
    predicted) (tau_g - tau_V) / tau_g. The ACL predicted is the measured one plus its
    planned rise over the two cycles until this request acts (so its fill, lag and
    tolerance are the engine's to make up, not the car's to feel). acl_sign -1: a rising
    ACL from 0 to T_acl_ho (handover); +1: a falling one from traj_acl0 (release)."""
    cal, s = c.cal, c.s
    L = engine_lead(c)
    q = _traj(c, t + L, gear)
    tg = cal.tau(gear)
    if gear == 5 or tg <= 0.0:
        return T0 + q * (T1 - T0)
    share = (tg - cal.tau(5)) / tg
    dt = cal.cycle_time
    if acl_sign < 0.0:
        A = s.T_acl_ho
        plan_q = q * A
        rise = (_traj(c, t + dt + L, gear, False) - _traj(c, t - dt, gear, False)) * A
        return T0 + q * (T1 - T0) - (plan_q - (c.inp.T_ACL_act + rise)) * share
    A = s.traj_acl0
    plan_q = (1.0 - q) * A
    fall = (_traj(c, t + dt + L, gear, False) - _traj(c, t - dt, gear, False)) * A
    return T0 + q * (T1 - T0) + (c.inp.T_ACL_act - fall - plan_q) * share


def engine_dead_time(c: Ctx) -> float:
    """s the engine's dead time on the fast path as timed on the bus (the handover's first
    step, _handover_dead_time, or the SYNC entry's, _sync_dead_time: the cycle ECU_Engine1's
    actual torque covered half of a requested step); 0 up to sync.dead_time_min (the bus
    and the cycle: what the trajectories already allow for)."""
    L = max(c.s.traj_L, c.s.sync_L)
    return L if L > c.cal.sync.dead_time_min else 0.0


def engine_lead(c: Ctx) -> float:
    """s the engine's trajectory request leads the ACL's: its dead time less the cycle
    _traj_engine's two cycles of latency already hold (fixed at the phase's entry)."""
    s = c.s
    if s.traj_lead >= 0.0:
        return s.traj_lead
    # timed in this handover (< 0: _handover_dead_time): the lead grows at half the time
    # since, so that the engine's request runs through its trajectory 1.5 times as fast, not a step
    return min(-s.traj_lead, 0.5 * max(s.phase_time - s.ho_t0, 0.0))


def _handover_dead_time(c: Ctx, T_req: float) -> None:
    """Times the engine on the handover's first request (the step of the trajectory's
    start, at least sync.dead_time_step) like _sync_dead_time: kept in traj_L for the
    release and the next shifts (the first shift of a drive knows no dead time before)."""
    s, k = c.s, c.cal.sync
    if s.phase_time == 0.0:
        s.ho_Te0, s.ho_step, s.ho_t0 = c.inp.T_e, T_req - c.inp.T_e, -1.0
        if abs(s.ho_step) < k.dead_time_step:
            s.ho_t0 = 0.0
        return
    if s.ho_t0 >= 0.0 or s.ho_step == 0.0:      # answered, or never stepped (entered elsewhere)
        return
    if (c.inp.T_e - s.ho_Te0) / s.ho_step >= 0.5 or s.phase_time >= k.dead_time_max:
        s.ho_t0 = s.phase_time
        s.traj_L = min(s.phase_time, k.dead_time_max)
        if s.traj_lead == 0.0:          # not known at the entry: the lead comes in now (engine_lead)
            s.traj_lead = -max(engine_dead_time(c) - c.cal.cycle_time, 0.0)


def _traj(c: Ctx, t: float, gear: int, ff: bool = True) -> float:
    """Progress of the planned trajectory of this phase at time t into it (s_curve with
    the calibration's corners and, ff, the shuffle mode of the coupled gear)."""
    cf = c.cal.comfort
    w = shuffle_omega(c.cal, gear) if (cf.mode_ff and ff) else 0.0
    # the handover's wheel-torque command leads by the driveline's lag in the gear it leaves
    # (comfort.handover_lead; the engine's share: the ACL moves on p, ff False)
    lead = (cf.handover_lead[gear - 1] if (ff and c.s.phase == P.HANDOVER and 1 <= gear <= 5)
            else 0.0)
    return s_curve(t, c.s.traj_time, cf.corner_time, w, lead)


def _derive(inp: TcuInputs, s: TcuState, cal) -> Sig:
    sl = cal.sleeve
    x12, x34 = inp.x_12 / MM, inp.x_34 / MM
    n12, n34 = abs(x12) <= sl.neutral_band_mm, abs(x34) <= sl.neutral_band_mm
    e12 = 1 if x12 <= -sl.engaged_mm else 2 if x12 >= sl.engaged_mm else 0
    e34 = 3 if x34 <= -sl.engaged_mm else 4 if x34 >= sl.engaged_mm else 0
    if e12 and e34:
        g = Gear.UNDEFINED
    elif e12 or e34:
        g = e12 or e34
    elif (n12 and n34 and inp.acl_state == ClutchState.LOCKED
          and abs(inp.omega_p - inp.omega_s * cal.tau(5)) <= cal.acl.lock_slip_rpm * RPM):
        g = 5
    else:
        g = 0
    tau_cur = cal.tau(s.current_gear)
    v = cal.vehicle
    tf = cal.upshift.ax_filter
    k = cal.cycle_time / (tf + cal.cycle_time)
    s.a_x_f += k * (inp.a_x - s.a_x_f)
    # the driven wheels' acceleration is the body's (a_x) plus the rate of their slip
    # speed (tcu.wheelslip): with tyre slip omega_dot_p is not a_x's alone (eq. 9)
    v_drv, v_ref = wheelslip.axle_speeds(inp, cal)
    dv = v_drv - v_ref
    if s.cycle > 1:
        s.slip_rate_f += k * ((dv - s.slip_dv) / cal.cycle_time - s.slip_rate_f)
    s.slip_dv = dv
    # the primary shaft's own acceleration: with the half-shafts' twist the shaft the gear
    # holds does not move as the body does (a_x), and eq. 9 is the torque balance of that shaft
    if s.wp_prev >= 0.0:
        s.wdot_pm_f += k * ((inp.omega_p - s.wp_prev) / cal.cycle_time - s.wdot_pm_f)
    s.wp_prev = inp.omega_p
    wdot = inp.a_x / v.wheel_radius * v.final_ratio * tau_cur
    lo, hi = torque_limits(inp, cal)
    return Sig(
        gear_meas=int(g), neutral12=n12, neutral34=n34, tau_cur=tau_cur, wdot_p=wdot,
        wdot_p_f=(s.a_x_f + s.slip_rate_f) / v.wheel_radius * v.final_ratio * tau_cur,
        wdot_pm_f=s.wdot_pm_f,
        clutch_open=inp.T_CL_cap <= cal.clutch.open_threshold,
        slip_cl=inp.omega_e - inp.omega_p, T_lo=lo, T_hi=hi,
        engine_running=inp.engine_state in (EngineState.RUNNING, EngineState.IDLE_CONTROL,
                                            EngineState.REV_LIMIT))


# ------------------------------------------------------------------- the transitions
@dataclass(frozen=True)
class Transition:
    src: int
    dst: int
    name: str
    guard: Callable[[Ctx], bool]
    action: Callable[[Ctx], None] | None = None
    fault: int = F.NONE          # fault latched when the row fires (documentation + action)

    @property
    def id(self) -> str:
        return f"{P(self.src).name}->{P(self.dst).name}:{self.name}"


def _latch(c: Ctx, code: int) -> None:
    c.s.faults_latched |= bit(code)


# guards ------------------------------------------------------------------------------
def _timeout(key: str) -> Callable[[Ctx], bool]:
    def g(c: Ctx) -> bool:
        return c.s.phase_time >= getattr(c.cal.supervision, key)
    g.__name__ = f"timeout_{key}"
    return g


def _want(kind_set) -> Callable[[Ctx], bool]:
    def g(c: Ctx) -> bool:
        tgt, kind = _schedule(c)
        if kind in kind_set and c.s.tc_active and not wheelslip.regripped(c.inp, c.cal):
            c.s.tc_regrip = True        # wheels spinning: regrip first (tcu.wheelslip), then shift
            return False
        return kind in kind_set
    return g


def _schedule(c: Ctx) -> tuple[int, int]:
    s, inp, cal = c.s, c.inp, c.cal
    if (c.abort_req or s.time_since_shift < cal.schedule.min_interval
            or inp.v_veh < cal.launch.creep_speed_max or not c.sig.engine_running
            or s.current_gear != c.sig.gear_meas):
        return s.current_gear, K.NONE
    acl_ok = c.strategy() == Strategy.ACL_AMT
    return schedule.desired_shift(inp, s.current_gear, s.kickdown, acl_ok, cal, s.pedal_rate)


def _start_shift(c: Ctx) -> None:
    s = c.s
    tgt, kind = _schedule(c)
    s.from_gear, s.target_gear, s.kind = s.current_gear, tgt, kind
    s.shift_time = 0.0
    # braking / coasting downshift: the engine's speed matched by a RAISE (tcu.downshift)
    s.coast_down = (kind == K.CONV_DOWN and c.strategy() != Strategy.MT
                    and downshift.wanted(c.inp, c.cal))
    # kick-down stays armed through its downshift and any upshift: the
    # upshift line stays near the power peak until the pedal comes back under kickdown_release
    lo, hi = c.sig.T_lo, c.sig.T_hi
    # ramps start at the engine, without the anti-jerk's cut of the last cycle (it acts on top)
    s.prev_tq_limit = clamp(min(c.inp.T_driver, c.inp.T_e - s.aj_T), lo, hi)
    adaptation.start(s)
    if kind in (K.ACL_UP, K.ACL_DOWN):
        _plan_acl_shift(c)


def _plan_acl_shift(c: Ctx) -> None:
    """ACL plateau and sync time from the car (tcu.planning: eq. 22-24, the map of Fig. 7
    with the engine's range of the moment and a margin for the sync control)."""
    s, inp = c.s, c.inp
    L = s.sync_L if s.sync_L > c.cal.sync.dead_time_min else 0.0   # a slow engine (SYNC)
    # the ACL's capacity in true torque as the TCU knows it (learned gain, kiss offset)
    cap = acl_reachable(c)
    up = s.kind == K.ACL_UP
    # an upshift's engine ceiling where the sync ends (the engine at n_e tau_next / tau_i):
    # the full-load curve scaled by ECU_Engine2, never over engine.T_max
    T_hi_end = None
    if up and 1 <= s.from_gear <= 4 and 1 <= s.target_gear <= 5:
        n_end = inp.omega_e / RPM * c.cal.tau(s.target_gear) / c.cal.tau(s.from_gear)
        T_hi_end = min(schedule.full_load(n_end, inp, c.cal), c.cal.engine.T_max)
    p = planning.plan(c.cal, up, inp.omega_s, s.from_gear, s.target_gear,
                      inp.T_driver, _fast_floor(c), c.sig.T_hi, dead_time=L, T_acl_cap=cap,
                      T_hi_end=T_hi_end)
    s.T_acl_plateau, s.T_sync_plan = p.T_acl, p.sync_time


def g_need_limp(c: Ctx) -> bool:
    return c.need_limp


def g_abort(c: Ctx) -> bool:
    return c.abort_req


def g_stalled(c: Ctx) -> bool:
    return c.stalled


def g_engine_off(c: Ctx) -> bool:
    return not c.sig.engine_running


def g_drive_low_speed(c: Ctx) -> bool:
    return c.inp.omega_e < c.cal.launch.open_rpm * RPM


def g_gear_lost(c: Ctx) -> bool:
    g = c.s.current_gear
    if g == 5:
        return c.inp.acl_state == ClutchState.OPEN and c.sig.gear_meas != 5
    return c.x(g) < c.cal.sleeve.blocker_mm


def g_tip_out(c: Ctx) -> bool:
    m, inp = c.cal.motoring, c.inp
    return (m.enable and c.strategy() == Strategy.ACL_AMT and not c.abort_req
            and m.gear_min <= c.s.current_gear <= 4 and inp.pedal <= m.pedal_max
            and inp.T_driver <= 0.0 and inp.v_veh >= m.speed_min and inp.brake_switch == 0
            and c.s.current_gear == c.sig.gear_meas and assist_pays(c))


def assist_pays(c: Ctx) -> bool:
    """Tip-out assist only where it pays for its heat (docs/comfort.md). The ACL at
    T_acl between the primary (gear i) and 5th adds the deceleration
    a = T_acl (tau_i - tau_V) tau_f / (R m_eq) and dissipates P = T_acl omega_s (tau_i - tau_V)
    (eq. 8), so a / P = tau_f / (R m_eq omega_s): assist when a >= motoring.decel_min and
    a / P >= motoring.decel_per_kw_min."""
    m, cal, v = c.cal.motoring, c.cal, c.cal.vehicle
    g = c.s.current_gear
    d_tau = cal.tau(g) - cal.tau(5)
    a = m.T_acl * d_tau * v.final_ratio / (v.wheel_radius * m_eq(cal, g))
    P_kw = m.T_acl * max(c.inp.omega_s, 0.0) * d_tau * 1.0e-3     # kW
    return a >= m.decel_min and (P_kw <= 0.0 or a / P_kw >= m.decel_per_kw_min)


def _unloaded_torque(c: Ctx) -> float:
    """Torque left on the engaged gear, eq. 5 / 9: T_g = T_e - T_ACL - J* omega_dot_p, with
    the primary shaft's own acceleration (its speed's rate)."""
    return c.inp.T_e - c.inp.T_ACL_act - c.cal.J_star * c.sig.wdot_pm_f


def _handover_tols(c: Ctx) -> tuple[float, float]:
    """Nm, the gear torque (eq. 9) and the ACL's distance from its handover torque that count
    as unloaded. The gear's release leaves the car the step a = T_g tau_i tau_f / (R m_eq)
    (and an ACL short of its plateau the gap that much lower: tau_V for tau_i), so besides
    upshift.handover_tol each is held to what moves the car by upshift.handover_accel_tol:
    20 Nm left on the 100 Nm city car's 1st is 1.1 m/s^2, more than the gap's whole
    acceleration. Only for upshift.handover_wait past the planned trajectory: then
    handover_tol alone (the handover ends, it never times out on the finer tolerance)."""
    s, cal, sec = c.s, c.cal, c.cal.upshift
    tol = sec.handover_tol
    if (sec.handover_accel_tol <= 0.0 or not 1 <= s.from_gear <= 4 or s.traj_time <= 0.0
            or s.phase_time > s.traj_time + cal.comfort.corner_time + sec.handover_wait):
        return tol, tol
    v = cal.vehicle
    per_nm = v.final_ratio / (v.wheel_radius * m_eq(cal, 0))      # m/s^2 per Nm per unit ratio
    return (min(tol, sec.handover_accel_tol / (per_nm * cal.tau(s.from_gear))),
            min(tol, sec.handover_accel_tol / (per_nm * cal.tau(5))))


def g_handover_done(c: Ctx) -> bool:
    s = c.s
    if s.from_gear == 5:
        return s.acl_ramp <= s.T_acl_plateau
    tol_g, tol_acl = _handover_tols(c)
    return (abs(_unloaded_torque(c)) <= tol_g and abs(c.inp.T_ACL_act - s.T_acl_ho) <= tol_acl
            and s.acl_ramp == s.T_acl_ho)


def g_neutral_reached(c: Ctx) -> bool:
    ok = c.sig.neutral12 and c.sig.neutral34
    if c.s.from_gear == 5 and c.s.kind in (K.CONV_UP, K.CONV_DOWN):
        ok = ok and c.inp.T_ACL_act <= c.cal.acl.release_end and c.s.acl_ramp == 0.0
    return ok


def g_neutral_acl(c: Ctx) -> bool:
    return c.s.kind in (K.ACL_UP, K.ACL_DOWN) and g_neutral_reached(c)


def g_neutral_conv(c: Ctx) -> bool:
    return c.s.kind not in (K.ACL_UP, K.ACL_DOWN) and g_neutral_reached(c)


def g_sleeve_stuck(c: Ctx) -> bool:
    """The sleeve has not left the engaged position within t_sleeve_move."""
    g = c.s.from_gear
    return (1 <= g <= 4 and c.s.phase_time >= c.cal.supervision.t_sleeve_move
            and c.x(g) >= c.cal.sleeve.engaged_mm)


def g_synchronous(c: Ctx) -> bool:
    return c.s.sync_count >= c.cal.sync.cycles


def g_engaged_target(c: Ctx) -> bool:
    t = c.s.target_gear
    if t == 5:
        return (c.s.acl_ramp >= _acl_lock(c)
                and c.dw_rpm(5) <= c.cal.acl.lock_slip_rpm)
    return c.engaged(t)


def g_lost_sync(c: Ctx) -> bool:
    t = c.s.target_gear
    return (1 <= t <= 4 and c.dw_rpm(t) > c.cal.sleeve.engage_dw_max_rpm
            and c.x(t) < c.cal.sleeve.blocker_mm)


def g_released(c: Ctx) -> bool:
    s = c.s
    acl_ok = (s.target_gear == 5) or (s.acl_ramp == 0.0
                                      and c.inp.T_ACL_act <= c.cal.acl.release_end)
    return acl_ok and s.prev_tq_type == Q.NONE


def g_torque_cut(c: Ctx) -> bool:
    if c.s.coast_down:      # the engine's drag taken off the gear (tcu.downshift)
        return c.s.prev_tq_value >= 0.0 and c.inp.T_e >= -c.cal.braking.unload_tol
    return c.inp.T_e <= c.conv().cut_threshold


def g_clutch_opened(c: Ctx) -> bool:
    return c.sig.clutch_open and c.s.prev_T_CL_req == 0.0


def g_engaged_low_speed(c: Ctx) -> bool:
    t = c.s.target_gear
    return g_engaged_target(c) and c.inp.omega_s * c.cal.tau(t) < c.cal.launch.open_rpm * RPM


def g_clutch_locked(c: Ctx) -> bool:
    return c.s.lock_count >= c.cal.clutch.lock_cycles


def g_primary_low(c: Ctx) -> bool:
    return c.inp.omega_p < c.cal.launch.open_rpm * RPM


def g_resumed(c: Ctx) -> bool:
    return c.s.prev_tq_type == Q.NONE


def g_motoring_done(c: Ctx) -> bool:
    return (c.s.exiting and c.s.acl_ramp == 0.0
            and c.inp.T_ACL_act <= c.cal.acl.release_end)


def g_motoring_stuck(c: Ctx) -> bool:
    return c.s.exiting and c.s.shift_time >= c.cal.supervision.t_motoring_exit


def g_launch_locked(c: Ctx) -> bool:
    return c.s.lock_count >= c.cal.clutch.lock_cycles and c.engaged(1)


def g_launch_given_up(c: Ctx) -> bool:
    return ((c.inp.pedal <= c.cal.launch.pedal_off and c.inp.v_veh <= c.cal.launch.creep_speed_max)
            or not c.engaged(1))


def g_creep_launch(c: Ctx) -> bool:
    return c.engaged(1) and c.sig.engine_running and c.inp.pedal >= c.cal.launch.pedal_on


def g_gear_select_timeout(c: Ctx) -> bool:
    """1st not engaged t_gear_select after its selection began (not counting the time
    rolling off the pedal over schedule.gear1_max_kph, when it is not selected)."""
    return c.s.phase_time - c.s.select_wait >= c.cal.supervision.t_gear_select and not c.engaged(1)


def g_neutral_gear1(c: Ctx) -> bool:
    return c.engaged(1) and c.inp.v_veh <= c.cal.launch.creep_speed_max and c.sig.engine_running


def _rolling(c: Ctx) -> bool:
    return c.inp.v_veh > c.cal.launch.creep_speed_max and c.sig.engine_running


def g_rolling_in_gear_locked(c: Ctx) -> bool:
    return (_rolling(c) and 1 <= c.sig.gear_meas <= 4
            and abs(c.sig.slip_cl) <= c.cal.clutch.lock_slip_rpm * RPM and not c.sig.clutch_open)


def g_rolling_in_5th(c: Ctx) -> bool:
    """Power-up rolling in 5th: both sleeves neutral, the ACL locked (the gear), the main
    clutch closed: adopt it as it is (no pseudo-shift: the engine keeps
    the driver's torque)."""
    return (_rolling(c) and c.sig.gear_meas == 5 and not c.sig.clutch_open
            and abs(c.sig.slip_cl) <= c.cal.clutch.lock_slip_rpm * RPM)


def g_rolling_in_gear_open(c: Ctx) -> bool:
    return _rolling(c) and 1 <= c.sig.gear_meas <= 4 and not g_rolling_in_gear_locked(c)


def g_rolling_no_gear(c: Ctx) -> bool:
    return _rolling(c) and c.sig.gear_meas == 0 and not c.need_limp


def g_neutral_select_timeout(c: Ctx) -> bool:
    return (c.s.phase_time >= c.cal.supervision.t_gear_select and c.sig.engine_running
            and c.inp.v_veh <= c.cal.launch.creep_speed_max and not c.engaged(1))


def g_abort_limp(c: Ctx) -> bool:
    return (c.need_limp or c.s.phase_time >= c.cal.supervision.t_abort
            or c.s.consecutive_aborts > c.cal.supervision.max_aborts)


def g_abort_settled_in_gear(c: Ctx) -> bool:
    g = c.sig.gear_meas
    return (1 <= g <= 4 and c.s.acl_ramp == 0.0
            and c.inp.T_ACL_act <= c.cal.acl.release_threshold
            and abs(c.sig.slip_cl) <= c.cal.clutch.lock_slip_rpm * RPM and not c.sig.clutch_open
            and c.s.prev_tq_type == Q.NONE and c.inp.omega_e >= c.cal.launch.open_rpm * RPM)


def g_abort_settled_neutral(c: Ctx) -> bool:
    low = c.inp.omega_e < c.cal.launch.open_rpm * RPM or not c.sig.engine_running
    return ((c.sig.gear_meas in (0, 5) or low) and c.s.acl_ramp == 0.0
            and c.inp.T_ACL_act <= c.cal.acl.release_threshold and c.sig.clutch_open)


def g_limp_healed(c: Ctx) -> bool:
    return (c.s.limp_soft and c.s.heal_time >= c.cal.supervision.t_heal
            and not c.s.faults_latched & supervision.LIMP_MASK
            and 1 <= c.sig.gear_meas <= 4 and c.sig.engine_running and not c.sig.clutch_open
            and abs(c.sig.slip_cl) <= c.cal.clutch.lock_slip_rpm * RPM)


def g_limp_healed_neutral(c: Ctx) -> bool:
    """A LIMP entered in the middle of a shift left the car rolling in neutral (or in
    gear with the clutch open): once the message faults have been healed for t_heal, the
    NEUTRAL phase re-engages the gear for the speed, as after an abort."""
    return (c.s.limp_soft and c.s.heal_time >= c.cal.supervision.t_heal
            and not c.s.faults_latched & supervision.LIMP_MASK
            and _rolling(c) and (c.sig.gear_meas == 0 or c.sig.clutch_open))


def a_limp_healed_neutral(c: Ctx) -> None:
    c.s.consecutive_aborts = 0
    c.s.kind = K.NONE
    c.s.current_gear = c.s.target_gear = c.sig.gear_meas if 1 <= c.sig.gear_meas <= 4 else 0


def a_limp_healed(c: Ctx) -> None:
    a_adopt_gear(c)
    c.s.consecutive_aborts = 0
    c.s.kind = K.NONE


def g_limp_recovered(c: Ctx) -> bool:
    return (c.s.faults_active == 0 and c.inp.v_veh <= c.cal.launch.standstill_speed
            and c.inp.st_veh_dynamics == MsgStatus.OK)


# actions -----------------------------------------------------------------------------
def a_shift_done(c: Ctx) -> None:
    s = c.s
    s.current_gear = s.target_gear
    s.kind = K.NONE
    s.shift_counter = (s.shift_counter + 1) % 256
    s.time_since_shift = 0.0
    s.consecutive_aborts = 0
    s.aj_since = 0.0                             # the anti-jerk holds on after the engagement
    s.faults_latched &= ~supervision.SHIFT_EVENT_MASK
    if c.strategy() == Strategy.ACL_AMT:
        # what the synchronisation showed; the re-engagement after an abort ends here too,
        # with the aborted shift's record (a sync timeout with good inputs teaches, a
        # message fault in the shift spoilt it: step)
        adaptation.learn(s, c.cal, c.inp.T_oil)


def _antijerk_setup(c: Ctx) -> tuple[int, float]:
    """(gear coupled to the wheels through a locked clutch, twist rate the planned torque
    trajectory needs) where the anti-jerk acts this cycle, else (0, 0): in the handover
    (where the engine's dead time lets it: antijerk.on_trajectory) and the release while
    their trajectory runs, and in DRIVE for antijerk.hold_time after
    an engagement (the end of any shift, downshifts included, and the launch lock-up)."""
    s, cal, sig = c.s, c.cal, c.sig
    if (not cal.antijerk.enable or c.strategy() == Strategy.MT or not sig.engine_running
            or sig.clutch_open or abs(sig.slip_cl) > cal.clutch.lock_slip_rpm * RPM):
        return 0, 0.0
    ph, dt = s.phase, cal.cycle_time
    if ph == P.HANDOVER and 1 <= s.from_gear <= 4 and s.traj_time > 0.0:
        g, i = s.from_gear, cal.tau(s.from_gear)
        dW = s.traj_T1 * i - s.T_acl_ho * (i - cal.tau(5)) - s.traj_T0 * i
    elif ph == P.RELEASE and 1 <= s.target_gear <= 4 and s.traj_time > 0.0:
        g, j = s.target_gear, cal.tau(s.target_gear)
        dW = c.T_drv() * j - (s.traj_T0 * j - s.traj_acl0 * (j - cal.tau(5)))
    elif ph == P.DRIVE and s.aj_since < cal.antijerk.hold_time and 1 <= s.current_gear <= 5:
        return s.current_gear, 0.0
    else:
        return 0, 0.0
    if sig.gear_meas != g or not antijerk.on_trajectory(cal, g, antijerk.dead_time(cal, s.sync_L), ph == P.RELEASE):
        return 0, 0.0
    t = s.phase_time + dt
    dp = (_traj(c, t + 0.5 * dt, g, False) - _traj(c, t - 0.5 * dt, g, False)) / dt
    return g, antijerk.ref_twist_rate(cal, g, dp * dW)


def _apply_antijerk(c: Ctx, o: "Out") -> None:
    """The anti-jerk's correction on this cycle's torque request (tcu.antijerk): added to
    an EXACT request of a trajectory (never above the driver's torque, so the air path
    stays where it is), in DRIVE a LIMIT_DOWN on the fast path (the spark can only cut).
    Predicted over the dead time the SYNC measured on the bus (sync_L), with the
    corrections still in flight (aj_u1..aj_u8)."""
    s, cal = c.s, c.cal
    g, v_ref = _antijerk_setup(c)
    if g == 0 or (o.tq_type not in (Q.EXACT, Q.NONE)) or (o.tq_type == Q.NONE and s.phase not in (P.DRIVE, P.RELEASE)):
        s.aj_on, s.aj_gear, s.aj_T = False, 0, 0.0
        s.aj_u1 = s.aj_u2 = s.aj_u3 = s.aj_u4 = s.aj_u5 = s.aj_u6 = s.aj_u7 = s.aj_u8 = 0.0
        return
    on = s.aj_on and s.aj_gear == g
    u = (s.aj_u1, s.aj_u2, s.aj_u3, s.aj_u4, s.aj_u5, s.aj_u6, s.aj_u7, s.aj_u8) if on else ()
    mem = antijerk.Memory(s.aj_x1, s.aj_x2, s.aj_y1, s.aj_y2, on=on, u=u)
    dT, mem = antijerk.step(cal, g, antijerk.twist_rate(c.inp, cal, g), v_ref, mem,
                            antijerk.dead_time(cal, s.sync_L),
                            cal.antijerk.drive_gain if s.phase == P.DRIVE else 1.0)
    T_drv = c.T_drv()
    if o.tq_type == Q.EXACT:
        base = o.tq_value
        o.tq_value = clamp(base + dT, c.sig.T_lo, max(base, T_drv))
        s.aj_T = o.tq_value - base
    else:
        # a cut in DRIVE starts once the engine is back at the driver's torque (ECU_Engine1):
        # after an intervention it is still on its way, and any fast-path limit would snap
        # it there at once (the 3->2 of brake_to_stop rang at 0.53 m/s^2). In the release's
        # tail (its trajectory done, NONE until the ACL is out) the filter runs on without a
        # request: the release ends on NONE (g_released)
        # Once cutting, the limit stays on (at the driver's torque when there is nothing to
        # cut) until the corrections in flight are all 0: the ECU returns from a limit
        # through its slow path, a NONE between two cuts would deepen the next
        cutting = any(mem.u)
        back = abs(c.inp.T_e - T_drv) <= 3.0 * cal.antijerk.deadband
        s.aj_T = 0.0
        if s.phase == P.DRIVE and (cutting or (back and dT < -cal.antijerk.deadband)):
            _tq(o, Q.LIMIT_DOWN, clamp(T_drv + min(dT, 0.0), c.sig.T_lo, c.sig.T_hi))
            s.aj_T = o.tq_value - T_drv
    mem = antijerk.push(mem, s.aj_T)
    s.aj_x1, s.aj_x2, s.aj_y1, s.aj_y2, s.aj_on, s.aj_gear = mem.x1, mem.x2, mem.y1, mem.y2, mem.on, g
    s.aj_u1, s.aj_u2, s.aj_u3, s.aj_u4, s.aj_u5, s.aj_u6, s.aj_u7, s.aj_u8 = \
        mem.u + (0.0,) * (antijerk.N_FLIGHT - len(mem.u))


def a_adopt_gear(c: Ctx) -> None:
    c.s.current_gear = c.s.target_gear = c.sig.gear_meas


def a_reengage(c: Ctx) -> None:
    s = c.s
    s.coast_down = False
    s.from_gear = 0
    s.target_gear = schedule.gear_for_speed(c.inp, c.cal)
    s.kind = K.REENGAGE
    s.shift_time = 0.0
    s.prev_tq_limit = clamp(c.inp.T_driver, c.sig.T_lo, c.sig.T_hi)


def a_reengage_in_gear(c: Ctx) -> None:
    a_reengage(c)
    c.s.target_gear = c.sig.gear_meas


def a_gear1(c: Ctx) -> None:
    c.s.current_gear = c.s.target_gear = 1
    c.s.kind = K.NONE


def a_launch_done(c: Ctx) -> None:
    c.s.current_gear = c.s.target_gear = 1
    c.s.aj_since = 0.0                           # the lock-up rings: the anti-jerk holds on
    if c.s.lt_on and c.s.prev_tq_type == Q.LIMIT_DOWN:
        # the clutch was capped to the tyres (tcu.launch.traction_cap): the wheel-slip control
        # goes on from the engine's limit of the lock-up, not from the driver's full torque
        c.s.tc_active, c.s.tc_T = True, c.s.prev_tq_value
        c.s.tc_e = wheelslip.slip_error(c.inp, c.cal)


def a_limp_clear(c: Ctx) -> None:
    s = c.s
    s.faults_latched = 0
    s.acl_inhibit = False
    s.consecutive_aborts = 0
    s.kind = K.NONE
    s.current_gear = s.target_gear = 0


def _latcher(code: int, extra: Callable[[Ctx], None] | None = None) -> Callable[[Ctx], None]:
    def a(c: Ctx) -> None:
        _latch(c, code)
        if extra is not None:
            extra(c)
    return a


def a_engage_fault(c: Ctx) -> None:
    """ENGAGE / SYNCHRONISER timeout: which fault the sleeve position tells."""
    t = c.s.target_gear
    if t == 5:
        _latch(c, F.ACL_NOT_FOLLOWING)
        return
    x = c.x(t)
    if x < c.cal.sleeve.moved_mm:
        _latch(c, F.SLEEVE_NOT_MOVING)
    elif x < c.cal.sleeve.blocker_mm + c.cal.sleeve.neutral_band_mm and c.dw_rpm(t) > c.cal.sync.dw_rpm:
        _latch(c, F.SYNC_TIMEOUT)
    else:
        _latch(c, F.SLEEVE_NOT_ENGAGED)


def a_disengage_fault(c: Ctx) -> None:
    if c.s.from_gear == 5:
        _latch(c, F.ACL_NOT_FOLLOWING)
    else:
        _latch(c, F.SLEEVE_NOT_NEUTRAL)


def a_drive_low_speed(c: Ctx) -> None:
    c.s.kind = K.NONE


# The table. Per source phase, rows are tried top to bottom: faults first, then
# timeouts, then progress. One row per (src, dst, reason); tests/tcu walk it.
T = Transition
SHIFT_PHASES = (P.HANDOVER, P.DISENGAGE, P.SYNC, P.ENGAGE, P.RELEASE, P.TORQUE_CUT,
                P.CLUTCH_OPEN, P.SYNCHRONISER, P.CLUTCH_CLOSE, P.TORQUE_RESUME,
                P.MOTORING_ASSIST)

TRANSITIONS: tuple[Transition, ...] = (
    # DRIVE
    T(P.DRIVE, P.LIMP, "limp fault", g_need_limp),
    T(P.DRIVE, P.NEUTRAL, "engine stalled", g_stalled, a_adopt_gear),
    T(P.DRIVE, P.ABORT, "gear lost", g_gear_lost, _latcher(F.SLEEVE_NOT_ENGAGED), F.SLEEVE_NOT_ENGAGED),
    T(P.DRIVE, P.CREEP, "engine speed low", g_drive_low_speed, a_drive_low_speed),
    T(P.DRIVE, P.HANDOVER, "upshift (ACL)", _want({K.ACL_UP}), _start_shift),
    T(P.DRIVE, P.HANDOVER, "power downshift (ACL)", _want({K.ACL_DOWN}), _start_shift),
    T(P.DRIVE, P.TORQUE_CUT, "upshift (conventional)", _want({K.CONV_UP}), _start_shift),
    T(P.DRIVE, P.TORQUE_CUT, "downshift (conventional or braking)", _want({K.CONV_DOWN}), _start_shift),
    T(P.DRIVE, P.MOTORING_ASSIST, "tip-out", g_tip_out),
    # ACL shift
    T(P.HANDOVER, P.ABORT, "fault", g_abort),
    T(P.HANDOVER, P.ABORT, "timeout", _timeout("t_handover"), _latcher(F.HANDOVER_TIMEOUT), F.HANDOVER_TIMEOUT),
    T(P.HANDOVER, P.DISENGAGE, "gear unloaded (eq. 9)", g_handover_done),
    T(P.DISENGAGE, P.ABORT, "fault", g_abort),
    T(P.DISENGAGE, P.ABORT, "sleeve not moving", g_sleeve_stuck, _latcher(F.SLEEVE_NOT_MOVING), F.SLEEVE_NOT_MOVING),
    T(P.DISENGAGE, P.ABORT, "timeout", _timeout("t_disengage"), a_disengage_fault, F.SLEEVE_NOT_NEUTRAL),
    T(P.DISENGAGE, P.SYNC, "neutral (ACL shift)", g_neutral_acl),
    T(P.DISENGAGE, P.SYNCHRONISER, "neutral (conventional shift)", g_neutral_conv),
    T(P.SYNC, P.ABORT, "fault", g_abort),
    T(P.SYNC, P.ABORT, "timeout", _timeout("t_sync"), _latcher(F.SYNC_TIMEOUT), F.SYNC_TIMEOUT),
    T(P.SYNC, P.ENGAGE, "synchronous for N cycles", g_synchronous),
    T(P.ENGAGE, P.ABORT, "fault", g_abort),
    T(P.ENGAGE, P.ABORT, "timeout", _timeout("t_engage"), a_engage_fault, F.SLEEVE_NOT_ENGAGED),
    T(P.ENGAGE, P.SYNC, "synchronism lost before the blocker", g_lost_sync),
    T(P.ENGAGE, P.RELEASE, "target engaged", g_engaged_target),
    T(P.RELEASE, P.ABORT, "fault", g_abort),
    T(P.RELEASE, P.ABORT, "timeout", _timeout("t_release"), _latcher(F.RELEASE_TIMEOUT), F.RELEASE_TIMEOUT),
    T(P.RELEASE, P.DRIVE, "ACL released, torque restored", g_released, a_shift_done),
    # conventional shift (AMT, MT, braking downshift)
    T(P.TORQUE_CUT, P.ABORT, "fault", g_abort),
    T(P.TORQUE_CUT, P.ABORT, "timeout", _timeout("t_torque_cut"),
      _latcher(F.TORQUE_INTERVENTION_IGNORED), F.TORQUE_INTERVENTION_IGNORED),
    T(P.TORQUE_CUT, P.CLUTCH_OPEN, "torque cut", g_torque_cut),
    T(P.CLUTCH_OPEN, P.ABORT, "fault", g_abort),
    T(P.CLUTCH_OPEN, P.ABORT, "timeout", _timeout("t_clutch_open"),
      _latcher(F.CLUTCH_NOT_FOLLOWING), F.CLUTCH_NOT_FOLLOWING),
    T(P.CLUTCH_OPEN, P.DISENGAGE, "clutch open", g_clutch_opened),
    T(P.SYNCHRONISER, P.ABORT, "fault", g_abort),
    T(P.SYNCHRONISER, P.ABORT, "timeout", _timeout("t_synchroniser"), a_engage_fault, F.SYNC_TIMEOUT),
    T(P.SYNCHRONISER, P.CREEP, "engaged at low speed", g_engaged_low_speed, a_gear1),
    T(P.SYNCHRONISER, P.CLUTCH_CLOSE, "target engaged", g_engaged_target),
    T(P.CLUTCH_CLOSE, P.ABORT, "fault", g_abort),
    T(P.CLUTCH_CLOSE, P.ABORT, "timeout", _timeout("t_clutch_close"),
      _latcher(F.CLUTCH_NOT_FOLLOWING), F.CLUTCH_NOT_FOLLOWING),
    T(P.CLUTCH_CLOSE, P.CREEP, "primary speed low", g_primary_low, a_gear1),
    T(P.CLUTCH_CLOSE, P.TORQUE_RESUME, "clutch locked", g_clutch_locked),
    T(P.TORQUE_RESUME, P.ABORT, "fault", g_abort),
    T(P.TORQUE_RESUME, P.ABORT, "timeout", _timeout("t_torque_resume"),
      _latcher(F.TORQUE_INTERVENTION_IGNORED), F.TORQUE_INTERVENTION_IGNORED),
    T(P.TORQUE_RESUME, P.DRIVE, "torque restored", g_resumed, a_shift_done),
    # tip-out
    T(P.MOTORING_ASSIST, P.ABORT, "fault", g_abort),
    T(P.MOTORING_ASSIST, P.ABORT, "ACL not released", g_motoring_stuck,
      _latcher(F.ACL_NOT_FOLLOWING), F.ACL_NOT_FOLLOWING),
    T(P.MOTORING_ASSIST, P.DRIVE, "assist ended", g_motoring_done),
    # standstill, launch, creep, neutral
    T(P.LAUNCH, P.LIMP, "limp fault", g_need_limp),
    T(P.LAUNCH, P.NEUTRAL, "engine stalled", g_stalled),
    T(P.LAUNCH, P.CREEP, "timeout", _timeout("t_launch"),
      _latcher(F.CLUTCH_NOT_FOLLOWING), F.CLUTCH_NOT_FOLLOWING),
    T(P.LAUNCH, P.CREEP, "pedal released", g_launch_given_up),
    T(P.LAUNCH, P.DRIVE, "clutch locked", g_launch_locked, a_launch_done),
    T(P.CREEP, P.LIMP, "limp fault", g_need_limp),
    T(P.CREEP, P.NEUTRAL, "engine not running", g_engine_off),
    T(P.CREEP, P.ABORT, "1st gear not engaged", g_gear_select_timeout,
      _latcher(F.SLEEVE_NOT_ENGAGED), F.SLEEVE_NOT_ENGAGED),
    T(P.CREEP, P.LAUNCH, "pedal pressed", g_creep_launch, a_gear1),
    T(P.NEUTRAL, P.LIMP, "limp fault", g_need_limp),
    T(P.NEUTRAL, P.LIMP, "1st gear not engaged", g_neutral_select_timeout,
      _latcher(F.SLEEVE_NOT_ENGAGED), F.SLEEVE_NOT_ENGAGED),
    T(P.NEUTRAL, P.CREEP, "1st gear engaged at standstill", g_neutral_gear1, a_gear1),
    T(P.NEUTRAL, P.DRIVE, "rolling in gear, clutch locked", g_rolling_in_gear_locked, a_adopt_gear),
    T(P.NEUTRAL, P.DRIVE, "rolling in 5th, ACL and clutch locked", g_rolling_in_5th, a_adopt_gear),
    T(P.NEUTRAL, P.CLUTCH_CLOSE, "rolling in gear, clutch open", g_rolling_in_gear_open, a_reengage_in_gear),
    T(P.NEUTRAL, P.SYNCHRONISER, "rolling in neutral", g_rolling_no_gear, a_reengage),
    # abort and limp
    T(P.ABORT, P.LIMP, "limp fault, timeout or repeated aborts", g_abort_limp),
    T(P.ABORT, P.DRIVE, "settled in gear", g_abort_settled_in_gear, a_adopt_gear),
    T(P.ABORT, P.NEUTRAL, "settled in neutral", g_abort_settled_neutral),
    T(P.LIMP, P.DRIVE, "message faults healed while rolling", g_limp_healed, a_limp_healed),
    T(P.LIMP, P.NEUTRAL, "message faults healed while rolling in neutral", g_limp_healed_neutral,
      a_limp_healed_neutral),
    T(P.LIMP, P.NEUTRAL, "faults cleared at standstill", g_limp_recovered, a_limp_clear),
)
del T

_ROWS_FROM: dict[int, tuple[int, ...]] = {
    int(p): tuple(i for i, t in enumerate(TRANSITIONS) if t.src == p) for p in P}


# -------------------------------------------------------------------- phase entry
def _enter(c: Ctx, phase: int) -> None:
    s = c.s
    if phase == P.SYNC:
        s.dw0 = c.dw(s.target_gear)
        s.sync_time = 0.0
        s.sync_count = 0
        s.sync_dw_prev = s.dw0
        s.pid_i = 0.0
        s.pid_e_prev = 0.0
        s.pid_d = 0.0
        s.sync_Te0, s.sync_step, s.sync_t0, s.sync_smith = c.inp.T_e, 0.0, -1.0, 0.0
        s.sync_acl_trim = s.sync_u_lp = s.sync_d = 0.0
        s.sync_wp_prev = -1.0
        s.sync_hold = 0.0
        s.sync_wp0 = c.inp.omega_p
        adaptation.start(s)
        if s.target_gear == 5:
            # into 5th the ACL itself locks: its slip falls to 0 in SYNC, where a wet pack's
            # friction is under that of the other upshifts' gaps (mu rises with slip): the
            # gain it shows is not the gap's, so it teaches nothing
            adaptation.spoil(s)
    elif phase == P.ABORT:
        s.consecutive_aborts += 1
        s.time_since_shift = 0.0                 # a retry waits schedule.min_interval
    elif phase == P.LIMP:
        adaptation.spoil(s)                      # a shift LIMP interrupted teaches nothing
        s.limp_soft = (bool(s.faults_active & supervision.LIMP_MASK)
                       and not s.faults_latched & supervision.LIMP_MASK
                       and s.consecutive_aborts <= c.cal.supervision.max_aborts)
    elif phase == P.MOTORING_ASSIST:
        s.exiting = False
        s.shift_time = 0.0
    elif phase in (P.LAUNCH, P.CLUTCH_CLOSE):
        s.lock_count = 0
        if phase == P.CLUTCH_CLOSE and not s.coast_down:
            s.prev_T_CL_req = max(s.prev_T_CL_req, c.conv().cl_close_start)
        else:
            s.launch_T0 = s.cl_traj = launch.wanted(c.cal, s)   # the floor starts at the creep torque
            s.cl_rate = 0.0
            s.lt_on = False
    elif phase == P.DRIVE:
        s.kind = K.NONE
    elif phase == P.CREEP:
        s.select_wait = 0.0
    elif phase == P.HANDOVER:
        _plan_handover(c)
    elif phase == P.RELEASE:
        _plan_release(c)


# ------------------------------------------------------------------ phase outputs
class Out:
    """Mutable output record filled by a phase function."""
    __slots__ = ("tq_type", "tq_path", "tq_value", "T_ACL", "T_CL", "t12", "t34", "F", "acl_ramped")

    def __init__(self):
        self.tq_type, self.tq_path, self.tq_value = Q.NONE, TqReqPath.SLOW, 0.0
        self.T_ACL, self.T_CL = 0.0, 0.0
        self.acl_ramped = False
        self.t12, self.t34, self.F = S.NEUTRAL, S.NEUTRAL, 0.0

    def rails(self, pair: tuple[int, int], force: float) -> None:
        self.t12, self.t34 = pair
        self.F = force


def _rails_select(c: Ctx, gear: int) -> tuple[int, int]:
    """Rails toward gear, passing the other rail through neutral first."""
    r = rail_of(gear)
    if r == 12 and not c.sig.neutral34:
        return S.NEUTRAL, S.NEUTRAL
    if r == 34 and not c.sig.neutral12:
        return S.NEUTRAL, S.NEUTRAL
    return rails_for(gear)


def _acl(c: Ctx, o: Out, target: float, rate: float) -> None:
    """ACL request on a ramp (the trapezoid's edges) plus a lead of acl.lead_time that
    cancels most of the pressure lag, so that the actual torque follows the ramp."""
    s, cal = c.s, c.cal
    dt = cal.cycle_time
    new = ramp(s.acl_ramp, target, rate, dt)
    o.T_ACL = clamp(new + cal.acl.lead_time * (new - s.acl_ramp) / dt, 0.0, cal.acl.T_cap)
    s.acl_ramp = new
    o.acl_ramped = True


def _hold_gear(c: Ctx, o: Out, gear: int) -> None:
    o.rails(rails_for(gear), c.cal.sleeve.F_hold)
    if gear == 5:
        o.T_ACL = _acl_lock(c)


def _tq(o: Out, kind: int, value: float, path: int = TqReqPath.FAST) -> None:
    o.tq_type, o.tq_value, o.tq_path = kind, value, path


def _tq_ramp_to_driver(c: Ctx, o: Out, rate: float, kind: int = Q.EXACT) -> None:
    """Torque request ramping from the last one to the driver's demand; NONE on arrival."""
    s = c.s
    start = s.prev_tq_value if s.prev_tq_type != Q.NONE else c.T_drv()
    v = ramp(start, c.T_drv(), rate, c.cal.cycle_time)
    if v == c.T_drv() or (kind == Q.LIMIT_DOWN and v >= c.T_drv()) or (kind == Q.RAISE and v <= c.T_drv()):
        _tq(o, Q.NONE, 0.0, TqReqPath.SLOW)
    else:
        _tq(o, kind, v)


def o_drive(c: Ctx, o: Out) -> None:
    _hold_gear(c, o, c.s.current_gear)
    o.T_CL = c.cal.clutch.T_full


def o_handover(c: Ctx, o: Out) -> None:
    s, cal, sec = c.s, c.cal, c.cal.upshift
    dt = cal.cycle_time
    o.rails(rails_for(s.from_gear), cal.sleeve.F_hold)
    o.T_CL = cal.clutch.T_full
    if s.from_gear == 5:                      # the locked ACL is the gear: slip it to the plateau
        _acl(c, o, s.T_acl_plateau, sec.acl_ramp_down)
        return
    # eq. 9: the gear is unloaded when T_ACL = T_e - J* omega_dot. One jerk-limited
    # trajectory (planned at entry, _plan_handover) moves the ACL 0 -> T_acl_ho and the
    # engine T_e0 -> T_e1: the gear torque falls linearly to 0. Then eq. 9 on the measured
    # omega_dot corrects what the plan missed, at the jerk limit.
    t = s.phase_time + dt
    p = _traj(c, t, s.from_gear)
    if p < 1.0 or t < s.traj_time + cal.comfort.corner_time:
        s.acl_ramp = _traj(c, t, s.from_gear, False) * s.T_acl_ho
        o.T_ACL = clamp(_traj_acl(c, t, s.from_gear, cal.comfort.acl_dead_time) * s.T_acl_ho,
                        0.0, cal.acl.T_cap)
        o.acl_ramped = True
        T_e = _traj_engine(c, t, s.from_gear, s.traj_T0, s.traj_T1, -1.0)
        _handover_dead_time(c, T_e)
        # where the trajectory asks the engine for more than it may give (its ceiling, at full
        # load the driver's torque: the mode's inverse easing the fall off, an ACL ahead of its
        # plan), the ACL rises that much slower (W = T_e tau_i - T_ACL (tau_i - tau_V)): else
        # the car overshoots the gap's acceleration when the gear comes out
        ceil = min(c.sig.T_hi, max(c.T_drv(), s.traj_T0, s.traj_T1))
        i = cal.tau(s.from_gear)
        if T_e > ceil and i > cal.tau(5):
            o.T_ACL = max(o.T_ACL - (T_e - ceil) * i / (i - cal.tau(5)), 0.0)
        _tq(o, Q.EXACT, clamp(T_e, c.sig.T_lo, c.sig.T_hi))
        return
    s.T_acl_ho = clamp(c.T_drv() - cal.J_star * c.sig.wdot_p_f, 0.0, s.T_acl_plateau)
    T_eng = clamp(s.T_acl_ho + cal.J_star * c.sig.wdot_p_f, c.sig.T_lo, c.sig.T_hi)
    i = cal.tau(s.from_gear)
    _acl(c, o, s.T_acl_ho, min(sec.acl_ramp_up, jerk_rate(c, s.from_gear, i - cal.tau(5))))
    # from the last request without the anti-jerk's correction (it acts on top: a ramp that
    # started from it would integrate it, and hold the gear loaded)
    start = s.prev_tq_value - s.aj_T if s.prev_tq_type != Q.NONE else s.prev_tq_limit
    _tq(o, Q.EXACT, ramp(start, T_eng, min(sec.tq_ramp_down, jerk_rate(c, s.from_gear, i)), dt))


def gap_accel(c: Ctx, T_acl: float) -> float:
    """m/s^2 predicted with no gear engaged and the ACL transmitting T_acl through 5th
    (the road load is left out: the plan only needs the size of the step)."""
    v = c.cal.vehicle
    return T_acl * c.cal.tau(5) * v.final_ratio / v.wheel_radius / m_eq(c.cal, 0)


def acl_reachable(c: Ctx) -> float:
    """Nm of true ACL torque at the request cap acl.T_cap (nominal torque; tcu.adaptation:
    true = g x (nominal - o) with the learned gain g and kiss offset o)."""
    cal, s = c.cal, c.s
    return max(s.acl_gain * (cal.acl.T_cap - max(adaptation.kiss(cal, s), 0.0)), 0.0)


def _plan_handover(c: Ctx) -> None:
    """Plan the handover: the end state (ACL T_acl_ho, engine T_e1 = T_acl_ho + J* omega_dot
    at the gap's predicted acceleration: eq. 9 with the gear unloaded) and the duration from
    the wheel-torque step at jerk_max, W = T_e tau_i - T_ACL (tau_i - tau_V) with the engine's
    inertia in m_eq."""
    s, cal = c.s, c.cal
    s.traj_T0 = s.prev_tq_limit
    s.traj_lead = max(engine_dead_time(c) - cal.cycle_time, 0.0)   # the engine leads by its dead time
    if not 1 <= s.from_gear <= 4:
        s.traj_time = 0.0
        return
    v, i = cal.vehicle, cal.tau(s.from_gear)
    # an ACL weaker than nominal (the learned gain under 1) reaches less true torque at its
    # request cap: a plateau above that would never be reached (a handover timeout)
    s.T_acl_plateau = min(s.T_acl_plateau, acl_reachable(c) * (1.0 - cal.planning.acl_margin))
    T_ho = s.T_acl_plateau
    for _ in range(2):                       # J* omega_dot at the gap acceleration of T_ho
        Jw1 = cal.J_star * gap_accel(c, T_ho) / v.wheel_radius * v.final_ratio * i
        T_ho = clamp(c.T_drv() - Jw1, 0.0, s.T_acl_plateau)
    s.T_acl_ho = T_ho
    s.traj_T1 = clamp(T_ho + Jw1, c.sig.T_lo, c.sig.T_hi)
    dW = s.traj_T0 * i - (s.traj_T1 * i - T_ho * (i - cal.tau(5)))
    s.traj_jerk = 0.0
    if s.kind == K.ACL_UP and 1 <= s.target_gear <= 4:
        # both steps (handover here, release at ENGAGE) at jerk_max, unless the shift would
        # not fit comfort.shift_time_max: then both at the jerk that fits
        cf, j = cal.comfort, cal.tau(s.target_gear)
        k_ho = v.final_ratio / (v.wheel_radius * m_eq(cal, s.from_gear))
        k_rel = v.final_ratio / (v.wheel_radius * m_eq(cal, s.target_gear))
        da = abs(dW) * k_ho + abs(c.T_drv() * j - T_ho * cal.tau(5)) * k_rel
        # the time budget: the target less a margin, the planned sync (eq. 23/24, tcu.planning),
        # what disengage, the sync's settling and engage take, and the engine's dead time
        # (the SYNC's reference waits for its answer: _sync_torque)
        budget = (cf.shift_time_max - cf.time_margin - s.T_sync_plan - cf.t_between
                  - engine_dead_time(c) - 2.0 * cf.corner_time)
        if budget > 0.0:
            s.traj_jerk = da / budget
    s.traj_time = trajectory_time(c, dW, s.from_gear)


def _plan_release(c: Ctx) -> None:
    """Duration of the release and torque recovery: W rises from the ACL's share plus the
    new gear's to the driver's torque through the new gear alone."""
    s, cal = c.s, c.cal
    s.traj_T0 = s.prev_tq_value - s.aj_T if s.prev_tq_type != Q.NONE else c.T_drv()
    s.traj_acl0 = s.acl_ramp
    s.traj_lead = max(engine_dead_time(c) - cal.cycle_time, 0.0)
    g = s.target_gear
    if g == 5:
        dW = (c.T_drv() - s.traj_T0) * cal.tau(5)
    else:
        dW = (c.T_drv() - s.traj_T0) * cal.tau(g) + s.traj_acl0 * (cal.tau(g) - cal.tau(5))
    if s.kind == K.ACL_UP and 1 <= g <= 4:
        # what is left of comfort.shift_time_max after the sync took what it took
        cf, v = cal.comfort, cal.vehicle
        # (over the budget already: as fast as comfort.jerk_fit_max lets it, jerk_max)
        left = max(cf.shift_time_max - cf.time_margin - s.shift_time - cf.corner_time, cal.cycle_time)
        da = abs(dW) * v.final_ratio / (v.wheel_radius * m_eq(cal, g))
        s.traj_jerk = da / left
    s.traj_time = trajectory_time(c, dW, g)


def o_disengage(c: Ctx, o: Out) -> None:
    s, cal = c.s, c.cal
    o.rails((S.NEUTRAL, S.NEUTRAL), cal.sleeve.F_disengage)
    if s.kind in (K.ACL_UP, K.ACL_DOWN):
        o.T_CL = cal.clutch.T_full
        _acl(c, o, s.acl_ramp, cal.upshift.acl_ramp_up)   # hold: keeps the gear unloaded
        _tq(o, Q.EXACT, c.inp.T_ACL_act + cal.J_star * c.sig.wdot_pm_f)
    else:
        o.T_CL = 0.0
        if s.from_gear == 5:
            _acl(c, o, 0.0, cal.upshift.acl_ramp_down)
        if s.coast_down:
            _coast_match(c, o, s.target_gear)
        else:
            _tq_cut(c, o)


def _sync_dead_time(c: Ctx, T_first: float | None = None) -> None:
    """The engine's dead time, timed on the bus: the first SYNC request steps the torque
    by J* dw0 / T_sync (eq. 24); the cycle the actual torque (ECU_Engine1) has covered
    half that step is when the engine answered (sync_t0, kept as sync_L for the Smith
    predictor). A step under sync.dead_time_step times nothing: the reference starts at once.
    Called with the first request (``T_first``) at the SYNC's first cycle, and before the
    request in every later cycle (``None``): the cycle the answer shows, the reference starts."""
    s, k = c.s, c.cal.sync
    if s.sync_time == 0.0:
        if T_first is None:
            return
        s.sync_step = T_first - s.sync_Te0
        if abs(s.sync_step) < k.dead_time_step or s.sync_step == 0.0:
            s.sync_t0 = 0.0
            return
    if s.sync_t0 >= 0.0:
        return
    if (s.sync_step == 0.0 or (c.inp.T_e - s.sync_Te0) / s.sync_step >= 0.5
            or c.inp.tq_limit == TqLimit.SPARK_AUTHORITY      # answered, as far as its spark reaches
            or s.sync_time >= k.dead_time_max):
        s.sync_t0 = s.sync_time
        s.sync_L = min(s.sync_time, k.dead_time_max)


def sync_profile(dw0: float, T_sync: float, t_land: float, tau: float) -> float:
    """rad/s, the relative speed omega_p - (omega_p)_next the SYNC plans at time tau of the
    engine's action: eq. 24's constant relative deceleration dw0 / T_sync, whose last
    t_land falls linearly to zero (the landing: zero relative acceleration at the target,
    so that a few ms of error in the engine's timing leave a few rpm, not a cycle's
    hundred); it ends at T_sync + t_land / 2 (t_land at most 2 T_sync)."""
    if tau <= 0.0 or T_sync <= 0.0:
        return dw0 if tau <= 0.0 else 0.0
    tl = clamp(t_land, 0.0, 2.0 * T_sync)
    a = dw0 / T_sync
    Ta = T_sync - 0.5 * tl
    if tau <= Ta:
        return dw0 - a * tau
    x = tau - Ta
    if x >= tl:
        return 0.0
    return dw0 - a * Ta - a * (x - 0.5 * x * x / tl)


def _sync_delay(c: Ctx) -> float:
    """s, how much later than the next cycle a SYNC request shows on the primary shaft:
    the dead time the bus showed (sync_L: the cycle ECU_Engine1 covered half the step)
    less the cycle the loop itself takes (a request acts over the cycle after it: eq. 26's
    plant), in whole cycles, plus the fast path's first-order lag (engine.response_time_fast,
    the delay of a ramp through it). 0 before the engine has answered in this drive."""
    dt = c.cal.cycle_time
    n_d = max(round(c.s.sync_L / dt) - 1, 0) if c.s.sync_L > 0.0 else 0
    return n_d * dt + c.cal.engine.response_time_fast


def _fast_floor(c: Ctx) -> float:
    """Nm, the lowest torque a fast-path (spark) request gets now: ECU_Engine2's
    EngineTqMin (sig.T_lo) and, once the bus has shown TqLimit SPARK_AUTHORITY, the
    driver's torque (an EXACT fast request leaves the air path at the driver's charge:
    plant.engine) less the spark retard authority measured then (spark_auth)."""
    lo, hi = c.sig.T_lo, c.sig.T_hi
    if c.s.spark_auth >= 0.0:
        lo = max(lo, min(c.inp.T_driver, hi) - c.s.spark_auth)
    return min(lo, hi)


def _spark_authority(c: Ctx) -> None:
    """ECU_Engine2 says a fast-path cut stopped at the spark retard authority: the cut it
    got (driver's torque less the actual torque) is the authority (its largest seen; kept
    across shifts for the plan and the SYNC floor)."""
    inp = c.inp
    if (inp.tq_limit == TqLimit.SPARK_AUTHORITY and c.s.prev_tq_path == TqReqPath.FAST
            and inp.st_ecu_engine1 == MsgStatus.OK and inp.st_ecu_engine2 == MsgStatus.OK):
        c.s.spark_auth = max(c.s.spark_auth, max(inp.T_driver - inp.T_e, 0.0))


def _acl_lock(c: Ctx) -> float:
    """Nm, the locked ACL's (5th) request in true torque: acl.T_lock, at most the capacity
    the TCU knows (a pack that carries less than its map cannot be asked for more than its
    largest pressure gives: the request would never be followed)."""
    return min(c.cal.acl.T_lock, acl_reachable(c))


def _sync_observe(c: Ctx) -> None:
    """The ACL torque the primary shaft shows, cycle by cycle (eq. 18 read backwards, the
    adaptation's measurement without the wait for the shift's end): with the gear out and
    the main clutch closed J* d(omega_p)/dt = T_e - T_ACL, so over the last cycle
    d = mean(T_e) - J* (omega_p - omega_p(prev)) / dt - mean(T_ACL) is the ACL torque the
    TCU does not know about (a pack 25 % off its map before the adaptation has learned it).
    Low-passed at sync.observer_time, bounded by adaptation.plausible x T_ACL (never a wild
    torque); a cycle in which the engine's torque moved by more than sync.dead_time_step is
    left out (a step: the cycle's mean torque is not the mean of its ends). The feed-forward
    of eq. 26 takes T_ACL + d, so the engine request follows the torque the pack really
    carries instead of waiting for the PID's integral."""
    s, cal, inp, k = c.s, c.cal, c.inp, c.cal.sync
    if k.observer_time <= 0.0:
        return
    if s.sync_wp_prev >= 0.0 and abs(inp.T_e - s.sync_Te_prev) <= k.dead_time_step:
        dt = cal.cycle_time
        d_meas = (0.5 * (inp.T_e + s.sync_Te_prev) - cal.J_star * (inp.omega_p - s.sync_wp_prev) / dt
                  - 0.5 * (inp.T_ACL_act + s.sync_Tacl_prev))
        lim = cal.adaptation.plausible * max(inp.T_ACL_act, 0.0)
        s.sync_d = clamp(s.sync_d + dt / (k.observer_time + dt) * (d_meas - s.sync_d), -lim, lim)
    s.sync_wp_prev, s.sync_Te_prev, s.sync_Tacl_prev = inp.omega_p, inp.T_e, inp.T_ACL_act


def _sync_torque(c: Ctx) -> float:
    """Engine torque request during synchronisation, eq. 26 with the eq. 24 feed-forward:
    T_req = T_ACL + J* d(omega_ref)/dt + PID(e), e = omega_ref - omega_p (eq. 25), where
    omega_ref runs from the start speed to (omega_p)_next in the target sync time
    (sync.reference_ramp) or is (omega_p)_next itself.

    A slow engine (a dead time L between request and torque): the feed-forward is
    requested over [0, T_sync) and acts over [L, T_sync + L), so the reference ramp starts
    when the engine has answered (sync_t0, timed on the bus: _sync_dead_time) and the
    PID acts on a Smith prediction, the measured speed plus what its own outputs of the
    last L will still do: (1/J*) int_{t-L}^{t} u, the integral by its first-order Pade
    approximation L u / (1 + s L / 2).

    An ACL stronger than the TCU believes (before the adaptation has learned it) pulls the
    primary shaft down harder than the engine can hold it: the request clamped at T_hi
    with the error wanting more, the shaft under the target, a sync timeout. Then the ACL,
    the other torque on the primary shaft (eq. 18), gives up the rest: its plateau is
    lowered by sync_acl_trim, the integral of the clamped-off torque at
    sync.acl_trim_time, down to upshift.T_acl_min (o_sync). A weaker one, with the engine
    at its floor and the shaft late, is raised the same way (see below), and the reference
    waits for a shaft that lags it (sync_hold)."""
    s, cal, inp = c.s, c.cal, c.inp
    dt, k = cal.cycle_time, cal.sync
    T_sync = s.T_sync_plan
    w_next = inp.omega_s * cal.tau(s.target_gear)
    v = cal.vehicle
    wdot_next = inp.a_x / v.wheel_radius * v.final_ratio * cal.tau(s.target_gear)
    up = s.kind == K.ACL_UP
    if up:
        # the ACL upshift: the reference of sync_profile (eq. 24's ramp with the landing),
        # the feed-forward its slope over the cycle the request acts in, the reference the
        # PID compares with the shaft that slope's effect as the shaft shows it now (the
        # delay of _sync_delay later: the cycle the engine answered starts it)
        waiting = s.sync_t0 < 0.0
        if s.sync_time > 0.0:
            _sync_dead_time(c)
        D = _sync_delay(c)
        if waiting and s.sync_t0 >= 0.0 and k.reference_ramp:
            # the engine has answered: the profile re-anchored on how far the primary shaft
            # has come on its own (an ACL stronger than believed pulls it before the engine
            # does), at most what an ACL off by adaptation.plausible x T_ACL does in that
            # time (eq. 18); the target's own moves (the secondary's release swinging) are the PID's
            f = 1.0 - max(s.sync_time - D - s.sync_hold, 0.0) / T_sync
            w_next0 = s.sync_wp0 - s.dw0 + wdot_next * s.sync_time
            if f > 0.5 and s.dw0 > 0.0:
                lim = cal.adaptation.plausible * max(inp.T_ACL_act, 0.0) * s.sync_time / cal.J_star
                s.dw0 += clamp(inp.omega_p - w_next0 - s.dw0 * f, -lim, lim) / f
        L = max(D - cal.engine.response_time_fast, 0.0)    # the Smith predictor's: whole cycles
        tl = clamp(k.land_time, 0.0, 2.0 * T_sync)
        T_done = T_sync + 0.5 * tl + D                     # the shaft at its target by the plan
        # the reference's own time: it waits (sync_hold) while the shaft lags it by more than
        # sync.lag_rpm (a pack weaker than the TCU believes, an engine at its floor)
        t_ref = max(s.sync_time - D - s.sync_hold, 0.0) if s.sync_t0 >= 0.0 else 0.0
        ramping = 0.0 < t_ref < T_sync + 0.5 * tl
        w_ref = w_next + (sync_profile(s.dw0, T_sync, tl, t_ref) if k.reference_ramp else 0.0)
        # eq. 24 as the mean slope of the profile over the cycle this request acts in: its
        # integral is J* dw0 exactly (a pull-down of whole cycles overshot by up to one)
        tau = s.sync_time - s.sync_hold + k.ff_lead
        rate = wdot_next + (sync_profile(s.dw0, T_sync, tl, tau + dt) - sync_profile(s.dw0, T_sync, tl, tau)) / dt
    else:
        L = s.sync_L if s.sync_L > k.dead_time_min else 0.0   # the loop's own latency: no compensation
        T_done = T_sync + L
        # the reference's own time: it waits (sync_hold) while the shaft lags it by more than
        # sync.lag_rpm (a pack weaker than the TCU believes, an engine at its floor): a reference
        # that ran ahead to its end would leave the PID a step it can only overshoot
        t_ref = (s.sync_time - (s.sync_t0 if L > 0.0 else 0.0) - s.sync_hold) if s.sync_t0 >= 0.0 else 0.0
        frac = clamp(1.0 - t_ref / T_sync, 0.0, 1.0)
        ramping = 0.0 < frac < 1.0
        w_ref = w_next + (s.dw0 * frac if k.reference_ramp else 0.0)
        rate = wdot_next - (s.dw0 / T_sync if s.sync_time - s.sync_hold + k.ff_lead < T_sync else 0.0)
    if s.phase == P.SYNC:
        _sync_observe(c)
    base = inp.T_ACL_act + s.sync_d + cal.J_star * rate
    e = w_ref - (inp.omega_p + s.sync_smith / cal.J_star)
    # PID with a filtered derivative, output clamp and conditional-integration anti-windup
    a = dt / (k.d_filter + dt)
    s.pid_d += a * (k.kd * (e - s.pid_e_prev) / dt - s.pid_d)
    i_new = clamp(s.pid_i + k.ki * e * dt, -k.i_limit, k.i_limit)
    u_raw = k.kp * e + i_new + s.pid_d
    if up and s.sync_t0 < 0.0:
        # nothing acts yet (the engine has not answered): no PID until the reference starts
        i_new, u_raw = s.pid_i, 0.0
    elif up and ramping:
        # the integral only once the reference has landed: during the pull-down the observer
        # takes the ACL's torque error, and an integral wound up chasing the target (the
        # secondary swinging after the gear's release) held the shaft off it after the landing
        i_new = s.pid_i
        u_raw = k.kp * e + i_new + s.pid_d
    if abs(u_raw) > k.out_limit and u_raw * e > 0.0:
        i_new = s.pid_i                          # the output clamped: do not wind up either
        u_raw = k.kp * e + i_new + s.pid_d
    u = clamp(u_raw, -k.out_limit, k.out_limit)
    T = base + u
    _spark_authority(c)
    lo = _fast_floor(c)                          # ECU_Engine2's floor, or the spark authority's
    if (T > c.sig.T_hi and e > 0.0) or (T < lo and e < 0.0):
        i_new = s.pid_i                          # saturated: do not wind up
        u = 0.0 if up and s.sync_t0 < 0.0 else clamp(k.kp * e + i_new + s.pid_d, -k.out_limit, k.out_limit)
        T = base + u
    excess = T - clamp(T, lo, c.sig.T_hi)        # what the engine cannot give
    T = T - excess
    if c.s.phase == P.SYNC:
        # the ACL takes over what the engine cannot give: down to upshift.T_acl_min when the
        # engine is at its ceiling, up to the ACL's capacity as the TCU knows it when it is
        # at its floor (the shaft decelerating too slowly for the engine alone)
        # (the raise only once the planned time is over, or at once when the bus says the
        # spark authority stops the cut: at its floor by the plan the engine is where eq. 24
        # put it, and a late shaft is what the raise is for)
        late = s.kind == K.ACL_UP and (s.sync_time > T_done
                                       or c.inp.tq_limit == TqLimit.SPARK_AUTHORITY)
        # at most to where the engine can still hold the ACL at the end of the sync
        # (T_ACL (1 + k) <= T_hi - M, tcu.planning) and within the capacity the TCU knows
        top = min(acl_reachable(c), (c.sig.T_hi - cal.planning.engine_margin * cal.engine.T_max)
                  / (1.0 + planning.k_follow(cal, s.target_gear)))
        raise_max = max(top - s.T_acl_plateau, 0.0) if late else 0.0
        # the engine cannot give more only once it gives its ceiling: a request over it that
        # the engine has not answered yet (its dead time, the bus a cycle late at the
        # pull-down's end) or a shaft already closing on the reference is no reason to cut
        # the ACL (a 60 Nm trim doubled such a 1-2's sync)
        closing = excess > 0.0 and (e < s.pid_e_prev or inp.T_e < c.sig.T_hi - k.trim_band * cal.engine.T_max
                                    or s.sync_time <= T_done)
        s.sync_acl_trim = clamp(s.sync_acl_trim + dt / k.acl_trim_time * (0.0 if closing else excess),
                                -raise_max, max(s.T_acl_plateau - cal.upshift.T_acl_min, 0.0))
    _sync_dead_time(c, T)
    if L > 0.0:                                  # what of u the engine has not applied yet
        u_eff = T - base                         # the PID's share of the request, after the clamp
        # its change only (u less its mean over 4 L): a steady u holds a torque error of
        # the model (the ACL's friction, say), which a prediction of u would turn into an offset
        s.sync_u_lp += dt / (4.0 * L + dt) * (u_eff - s.sync_u_lp)
        s.sync_smith += dt / (0.5 * L + dt) * (L * (u_eff - s.sync_u_lp) - s.sync_smith)
    s.pid_i, s.pid_e_prev = i_new, e
    if (c.s.phase == P.SYNC and k.reference_ramp and s.sync_t0 >= 0.0 and ramping
            and (inp.omega_p - w_ref) * (1.0 if s.dw0 >= 0.0 else -1.0) > k.lag_rpm * RPM):
        s.sync_hold += dt
    s.sync_time += dt
    return T


def o_sync(c: Ctx, o: Out) -> None:
    s, cal = c.s, c.cal
    o.rails((S.NEUTRAL, S.NEUTRAL), cal.sleeve.F_hold)
    o.T_CL = cal.clutch.T_full
    rate = cal.upshift.acl_ramp_up
    _acl(c, o, s.T_acl_plateau - s.sync_acl_trim, rate)   # trapezoid: flat top (trimmed: _sync_torque)
    _tq(o, Q.EXACT, _sync_torque(c))
    # synchronous: the slip within sync.dw_rpm, and the slip the next cycle would have at
    # this cycle's rate within what the sleeve may engage at (sleeve.engage_dw_max_rpm,
    # the invariant guard's limit): a shaft crossing the target fast is not synchronous
    # (a part-load 2->3 crossed it at 17 rpm a cycle: 18, 1, -16 rpm counted three cycles,
    # ENGAGE came at -33 and the guard had to refuse the sleeve)
    dw = c.dw(s.target_gear)
    ahead = abs(2.0 * dw - s.sync_dw_prev) / RPM if s.sync_count > 0 else 0.0
    s.sync_count = (s.sync_count + 1 if c.dw_rpm(s.target_gear) <= cal.sync.dw_rpm
                    and ahead <= cal.sleeve.engage_dw_max_rpm else 0)
    s.sync_dw_prev = dw


def o_engage(c: Ctx, o: Out) -> None:
    s, cal = c.s, c.cal
    o.T_CL = cal.clutch.T_full
    if s.target_gear == 5:
        o.rails((S.NEUTRAL, S.NEUTRAL), cal.sleeve.F_hold)
        _acl(c, o, _acl_lock(c), cal.upshift.acl_ramp_up)
    else:
        o.rails(rails_for(s.target_gear), cal.sleeve.F_engage)
        _acl(c, o, s.acl_ramp, cal.upshift.acl_ramp_up)
    _tq(o, Q.EXACT, _sync_torque(c))


def o_release(c: Ctx, o: Out) -> None:
    """ACL down and engine back to the driver along one jerk-limited trajectory."""
    s, cal = c.s, c.cal
    o.T_CL = cal.clutch.T_full
    _hold_gear(c, o, s.target_gear)
    g = s.target_gear
    t = s.phase_time + cal.cycle_time
    p = _traj(c, t, g)
    if g != 5:
        # the pressure lag inverted on the planned trajectory itself (a derivative lead on
        # the rate-limited request of the last cycle chattered)
        o.T_ACL = clamp((1.0 - _traj_acl(c, t, g)) * s.traj_acl0, 0.0, cal.acl.T_cap)
    if p >= 1.0 and t >= s.traj_time + cal.comfort.corner_time:
        _tq(o, Q.NONE, 0.0, TqReqPath.SLOW)
    else:
        _tq(o, Q.EXACT, clamp(_traj_engine(c, t, g, s.traj_T0, c.T_drv(), 1.0), c.sig.T_lo, c.sig.T_hi))


def _tq_cut(c: Ctx, o: Out) -> None:
    p, s = c.conv(), c.s
    target = clamp(p.cut_torque, c.sig.T_lo, c.sig.T_hi)
    start = s.prev_tq_value if s.prev_tq_type != Q.NONE else s.prev_tq_limit
    _tq(o, Q.LIMIT_DOWN, ramp(start, target, p.cut_ramp, c.cal.cycle_time))


def _coast_unload(c: Ctx, o: Out) -> None:
    """Braking / coasting downshift: the engine's drag off the gear, a RAISE to 0 Nm at
    the jerk-limited rate of the gear it leaves (tcu.downshift)."""
    s, g = c.s, c.s.from_gear
    start = s.prev_tq_value if s.prev_tq_type == Q.RAISE else min(c.inp.T_e, 0.0)
    v = ramp(start, 0.0, jerk_rate(c, g, c.cal.tau(g)), c.cal.cycle_time)
    _tq(o, Q.RAISE, clamp(v, c.sig.T_lo, c.sig.T_hi), TqReqPath.SLOW)


def _coast_match(c: Ctx, o: Out, gear: int) -> None:
    """The engine to gear's primary speed by a RAISE (tcu.downshift.match_torque)."""
    _tq(o, Q.RAISE, clamp(downshift.match_torque(c.cal, c.inp, gear), c.sig.T_lo, c.sig.T_hi),
        TqReqPath.SLOW)


def o_torque_cut(c: Ctx, o: Out) -> None:
    _hold_gear(c, o, c.s.from_gear)
    o.T_CL = c.cal.clutch.T_full
    if c.s.coast_down:
        _coast_unload(c, o)
    else:
        _tq_cut(c, o)


def o_clutch_open(c: Ctx, o: Out) -> None:
    _hold_gear(c, o, c.s.from_gear)
    o.T_CL = ramp(c.s.prev_T_CL_req, 0.0, c.conv().cl_open_ramp, c.cal.cycle_time)
    if c.s.coast_down:
        _coast_unload(c, o)     # held at 0 Nm until the clutch is open
    else:
        _tq_cut(c, o)


def _speed_match(c: Ctx, o: Out, w_target: float) -> None:
    p = c.conv()
    if c.s.coast_down:
        _tq(o, Q.RAISE, clamp(downshift.match_torque(c.cal, c.inp, c.s.target_gear), c.sig.T_lo,
                              c.sig.T_hi), TqReqPath.SLOW)
    elif p.speed_match:
        _tq(o, Q.EXACT, clamp(p.kp_match * (w_target - c.inp.omega_e), c.sig.T_lo, c.sig.T_hi))
    else:
        _tq_cut(c, o)


def o_synchroniser(c: Ctx, o: Out) -> None:
    s, cal, p = c.s, c.cal, c.conv()
    o.T_CL = 0.0
    t = s.target_gear
    if t == 5:
        o.rails((S.NEUTRAL, S.NEUTRAL), cal.sleeve.F_hold)
        _acl(c, o, _acl_lock(c), cal.upshift.acl_ramp_up)
    elif c.sig.clutch_open:
        o.rails(_rails_select(c, t), p.F_synchroniser)
    else:
        o.rails((S.NEUTRAL, S.NEUTRAL), cal.sleeve.F_hold)
    _speed_match(c, o, c.inp.omega_s * cal.tau(t))


def o_clutch_close(c: Ctx, o: Out) -> None:
    s, cal, p = c.s, c.cal, c.conv()
    _hold_gear(c, o, s.target_gear)
    if s.coast_down:
        # closes once the engine is matched, at the new gear's jerk-limited rate
        g = s.target_gear
        go = s.prev_T_CL_req > 0.0 or downshift.matched(cal, c.inp)
        o.T_CL = ramp(s.prev_T_CL_req, cal.clutch.T_full, jerk_rate(c, g, cal.tau(g)), cal.cycle_time) \
            if go else 0.0
    else:
        o.T_CL = ramp(s.prev_T_CL_req, cal.clutch.T_full, p.cl_close_ramp, cal.cycle_time)
    _speed_match(c, o, c.inp.omega_p)
    s.lock_count = s.lock_count + 1 if abs(c.sig.slip_cl) <= cal.clutch.lock_slip_rpm * RPM else 0


def o_torque_resume(c: Ctx, o: Out) -> None:
    _hold_gear(c, o, c.s.target_gear)
    o.T_CL = c.cal.clutch.T_full
    if c.s.coast_down:       # the RAISE back to the driver's drag, jerk-limited
        g = c.s.target_gear
        _tq_ramp_to_driver(c, o, jerk_rate(c, g, c.cal.tau(g)), Q.RAISE)
    else:
        _tq_ramp_to_driver(c, o, c.conv().resume_ramp, Q.LIMIT_DOWN)


def o_motoring(c: Ctx, o: Out) -> None:
    s, cal, m = c.s, c.cal, c.cal.motoring
    _hold_gear(c, o, s.current_gear)
    o.T_CL = cal.clutch.T_full
    if not s.exiting:
        inp = c.inp
        if (inp.pedal > m.pedal_max or inp.T_driver > 0.0 or inp.v_veh < m.speed_min
                or inp.brake_switch == 1 or s.current_gear < m.gear_min
                or _schedule(c)[1] != K.NONE):
            s.exiting = True
            s.shift_time = 0.0
    else:
        s.shift_time += cal.cycle_time
    target = 0.0 if s.exiting else m.T_acl
    _acl(c, o, target, m.ramp)


def o_launch(c: Ctx, o: Out) -> None:
    """The launch clutch (tcu.launch): the engine held at its target speed, then its
    acceleration brought to the primary's before the clutch sticks; jerk-limited, never
    under the creep torque it started from (no dead pedal). Closed to T_full once the
    clutch has stuck (the gearbox says LOCKED, or the slip is within launch.stick_rpm)."""
    s, cal = c.s, c.cal
    _hold_gear(c, o, 1)
    slip = abs(c.sig.slip_cl)
    locked = slip <= cal.clutch.lock_slip_rpm * RPM and (
        c.inp.cl_state == ClutchState.LOCKED or slip <= cal.launch.stick_rpm * RPM)
    if s.lock_count >= cal.clutch.lock_cycles - 1 and locked:
        s.cl_traj = ramp(launch.wanted(cal, s), cal.clutch.T_full, cal.launch.cl_ramp, cal.cycle_time)
        o.T_CL = min(s.cl_traj, cal.clutch.T_full)
        if s.lt_on and s.prev_tq_type == Q.LIMIT_DOWN:    # stuck on the tyres' cap: the engine
            _tq(o, Q.LIMIT_DOWN, s.prev_tq_value, TqReqPath.FAST)   # kept there (a_launch_done)
    else:
        o.T_CL = launch.request(cal, s, launch.launch_torque(cal, c.inp, s, c.sig.wdot_p_f, s.phase_time))
        T_r = launch.engine_raise(cal, c.inp, s, s.phase_time)
        T_l = launch.engine_limit(cal, c.inp, s, c.sig.wdot_p_f)
        if T_l > 0.0:       # the clutch capped to the tyres: the engine held to its reference
            _tq(o, Q.LIMIT_DOWN, clamp(T_l, c.sig.T_lo, c.sig.T_hi), TqReqPath.FAST)
        elif T_r > 0.0:
            _tq(o, Q.RAISE, clamp(T_r, c.sig.T_lo, c.sig.T_hi), TqReqPath.SLOW)
    s.lock_count = s.lock_count + 1 if locked else 0


def o_creep(c: Ctx, o: Out) -> None:
    s, cal, L, inp = c.s, c.cal, c.cal.launch, c.inp
    if c.engaged(1):
        _hold_gear(c, o, 1)
        hold = inp.brake_pressure >= L.hold_brake_bar       # braked: no creep (rolling too)
        target = 0.0 if (hold or not c.sig.engine_running) else L.creep_torque
        # open at once (stall guard), close gently
        prev = launch.wanted(cal, s)
        T = min(prev, target) if prev >= target else ramp(prev, target, L.creep_ramp, cal.cycle_time)
        o.T_CL = T
    else:
        o.T_CL = 0.0
        if not downshift.first_gear_allowed(inp, cal):
            # rolling off the pedal over gear1_max_kph: no 2->1 yet, the clutch open
            s.select_wait += cal.cycle_time
            g = c.sig.gear_meas if 1 <= c.sig.gear_meas <= 4 else 0
            o.rails(rails_for(g), cal.sleeve.F_hold)
        elif c.sig.clutch_open:
            o.rails(_rails_select(c, 1), cal.amt.F_synchroniser)
        else:
            o.rails((S.NEUTRAL, S.NEUTRAL), cal.sleeve.F_hold)


def o_neutral(c: Ctx, o: Out) -> None:
    cal, inp = c.cal, c.inp
    o.T_CL = 0.0
    select = (c.sig.engine_running and inp.v_veh <= cal.launch.creep_speed_max
              and not c.need_limp and c.sig.clutch_open)
    if select:
        o.rails(_rails_select(c, 1), cal.amt.F_synchroniser)
    else:
        o.rails((S.NEUTRAL, S.NEUTRAL), cal.sleeve.F_hold)


def o_abort(c: Ctx, o: Out) -> None:
    """Safe reaction: release the ACL, hold (or return to) a gear whose speeds match,
    else neutral with the clutch open; torque back to the driver only in gear."""
    s, cal, inp = c.s, c.cal, c.inp
    dt = cal.cycle_time
    g = c.sig.gear_meas if 1 <= c.sig.gear_meas <= 4 else 0
    if g == 0 and 1 <= s.from_gear <= 4 and c.dw_rpm(s.from_gear) <= cal.sleeve.engage_dw_max_rpm:
        g = s.from_gear
    gj = g if g else 5
    _acl(c, o, 0.0, min(cal.upshift.acl_ramp_down, jerk_rate(c, gj, cal.tau(gj) - cal.tau(5))))
    keep = g != 0 and c.sig.engine_running and inp.omega_e >= cal.launch.open_rpm * RPM
    if g != 0:
        o.rails(_rails_select(c, g), cal.sleeve.F_engage)
    else:
        o.rails((S.NEUTRAL, S.NEUTRAL), cal.sleeve.F_disengage)
    if keep and c.engaged(g):
        o.T_CL = ramp(s.prev_T_CL_req, cal.clutch.T_full, cal.launch.cl_ramp, dt)
        _tq_ramp_to_driver(c, o, min(cal.upshift.tq_ramp_up, jerk_rate(c, g, cal.tau(g))), Q.LIMIT_DOWN)
    else:
        o.T_CL = 0.0 if not keep else ramp(s.prev_T_CL_req, 0.0, cal.amt.cl_open_ramp, dt)
        _tq(o, Q.LIMIT_DOWN, clamp(cal.amt.cut_torque, c.sig.T_lo, c.sig.T_hi))


def o_limp(c: Ctx, o: Out) -> None:
    """Limp: no ACL, no torque interventions, hold the engaged gear 1-4 with the clutch
    closed while the engine is fast enough, else neutral with the clutch open. Speeds
    come from messages that are OK only (primary speed, else the vehicle speed through
    the gear). A clutch that is not closed yet (limp entered in a launch) is only closed
    when the engine and the primary shaft, the engine's speed once it is closed, are
    both known to be fast enough: closing it at walking pace stalls the engine (found
    by tools/fuzz.py)."""
    cal, inp = c.cal, c.inp
    g = c.sig.gear_meas if 1 <= c.sig.gear_meas <= 4 else 0
    o.rails(rails_for(g), cal.sleeve.F_hold)
    v, ok = cal.vehicle, MsgStatus.OK
    w_veh = (inp.v_veh / v.wheel_radius * v.final_ratio * cal.tau(g)
             if g and inp.st_veh_dynamics == ok else None)
    w_p = inp.omega_p if inp.st_gbx_speeds == ok else w_veh
    w_e = inp.omega_e if inp.st_ecu_engine1 == ok else w_p
    w_open = cal.launch.open_rpm * RPM
    if c.s.prev_T_CL_req >= cal.clutch.T_full:      # closed: engine and primary turn together
        fast = w_e is None or w_e >= w_open
    else:
        fast = w_e is not None and w_p is not None and min(w_e, w_p) >= w_open
    if g and c.sig.engine_running and fast:
        o.T_CL = cal.clutch.T_full
    else:
        o.T_CL = 0.0


_OUTPUT: dict[int, Callable[[Ctx, Out], None]] = {
    P.DRIVE: o_drive, P.HANDOVER: o_handover, P.DISENGAGE: o_disengage, P.SYNC: o_sync,
    P.ENGAGE: o_engage, P.RELEASE: o_release, P.TORQUE_CUT: o_torque_cut,
    P.CLUTCH_OPEN: o_clutch_open, P.SYNCHRONISER: o_synchroniser, P.CLUTCH_CLOSE: o_clutch_close,
    P.TORQUE_RESUME: o_torque_resume, P.NEUTRAL: o_neutral, P.LAUNCH: o_launch, P.CREEP: o_creep,
    P.MOTORING_ASSIST: o_motoring, P.ABORT: o_abort, P.LIMP: o_limp,
}


# ------------------------------------------------------------------------ interface
TRACTION_PHASES = (P.DRIVE, P.LAUNCH, P.CREEP)


def _traction(c: Ctx, o: Out) -> None:
    """Wheel-slip control (tcu.wheelslip): in the phases where a gear carries the driver's
    torque to the wheels, the engine torque is narrowed (fast path) to the limit it
    computes. In LAUNCH the engine's torque alone: the launch's clutch law follows the
    engine (it pulls the engine speed to the primary's), so the clutch comes down with it;
    capping the clutch too kept the engine from meeting the primary (no lock-up)."""
    gear = c.s.current_gear if c.s.phase == P.DRIVE else 1
    # in LAUNCH with the clutch capped to the tyres (tcu.launch.traction_cap) the clutch is the
    # traction control's actuator, and the engine follows the launch's limit
    applies = c.s.phase in TRACTION_PHASES and not (c.s.phase == P.LAUNCH and c.s.lt_on)
    T_lim = wheelslip.update(c.inp, c.s, c.cal, gear, c.T_drv(), applies)
    if T_lim is None:
        return
    T_lim = clamp(T_lim, c.sig.T_lo, c.sig.T_hi)
    if o.tq_type in (Q.NONE, Q.RAISE) or (o.tq_type in (Q.LIMIT_DOWN, Q.EXACT) and T_lim < o.tq_value):
        kind = Q.EXACT if o.tq_type == Q.EXACT else Q.LIMIT_DOWN
        _tq(o, kind, T_lim, TqReqPath.FAST)


def initial_state(cal) -> TcuState:
    """Power-up: NEUTRAL, clutch open, no gear; the first cycles select 1st at standstill
    or adopt the gear the gearbox is in when rolling."""
    return TcuState(phase=P.NEUTRAL, time_since_shift=0.0)


def _adaptation_inputs_ok(raw: TcuInputs, s: TcuState) -> bool:
    """What the adaptation's record reads (T_e: ECU_Engine1, omega_p: GBX_Speeds,
    ACL_TqActual: GBX_Actuators) is valid and no fault is detected this cycle."""
    return (raw.st_ecu_engine1 == MsgStatus.OK and raw.st_gbx_speeds == MsgStatus.OK
            and raw.st_gbx_actuators == MsgStatus.OK and not s.faults_active)


def kickdown_may_arm(s: TcuState) -> bool:
    """Kick-down arms in DRIVE and during an upshift (ACL or conventional):
    the downshift itself waits for DRIVE and schedule.min_interval."""
    return s.phase == P.DRIVE or (s.phase in SHIFT_PHASES and s.phase != P.MOTORING_ASSIST
                                  and s.kind in (K.ACL_UP, K.CONV_UP))


def step(inputs: TcuInputs, state: TcuState, cal) -> tuple[TcuOutputs, TcuState]:
    """One 10 ms cycle: (inputs, state, calibration) -> (outputs, new state). Pure."""
    s = state.copy()
    dt = cal.cycle_time
    s.cycle += 1
    s.phase_time += dt
    s.time_since_shift = min(s.time_since_shift + dt, 1.0e9)
    s.aj_since = min(s.aj_since + dt, 1.0e9)
    if s.kind != K.NONE:
        s.shift_time += dt
    raw = inputs
    s.acl_gain = g = adaptation.gain(cal, s.ad_corr, inputs.T_oil)
    o_kiss, o_touch = adaptation.kiss(cal, s), adaptation.touch(cal, s)
    if o_kiss:              # the core reasons in true ACL and clutch torque (tcu.adaptation)
        inputs = replace(inputs, T_ACL_act=adaptation.acl_true(inputs.T_ACL_act, g, o_kiss))
    elif g != 1.0:
        inputs = replace(inputs, T_ACL_act=inputs.T_ACL_act * g)
    if o_touch:
        inputs = replace(inputs, T_CL_cap=adaptation.cl_true(inputs.T_CL_cap, o_touch))
    sig = _derive(inputs, s, cal)
    c = Ctx(inputs, s, cal, sig)
    supervision.evaluate(c)
    if s.kind != K.NONE and not _adaptation_inputs_ok(raw, s):
        adaptation.spoil(s)     # before the transitions: the cycle a fault ends SYNC counts
    s.kickdown = schedule.update_kickdown(s.kickdown, inputs.pedal, s.pedal_prev,
                                          inputs.v_veh >= cal.launch.creep_speed_max, cal,
                                          kickdown_may_arm(s))
    k = dt / (cal.schedule.pedal_rate_filter + dt)
    s.pedal_rate += k * ((inputs.pedal - s.pedal_prev) / dt - s.pedal_rate)
    s.last_transition = -1
    s.tc_regrip = False
    for i in _ROWS_FROM[s.phase]:
        row = TRANSITIONS[i]
        if row.guard(c):
            if row.action is not None:
                row.action(c)
            s.phase = row.dst
            s.phase_time = 0.0
            s.last_transition = i
            _enter(c, row.dst)
            break
    o = Out()
    _OUTPUT[s.phase](c, o)
    _apply_antijerk(c, o)
    _traction(c, o)
    s.hold_req, s.hold_time = launch.hold_request(
        cal, inputs, s, s.phase in (P.CREEP, P.LAUNCH) and c.engaged(1) and sig.engine_running, dt)
    out = TcuOutputs(
        tq_req_type=int(o.tq_type), tq_req_path=int(o.tq_path), tq_req_value=float(o.tq_value),
        T_ACL_req=float(o.T_ACL), T_CL_req=float(o.T_CL), sleeve_target_12=int(o.t12),
        sleeve_target_34=int(o.t34), F_shift=float(o.F),
        current_gear=int(sig.gear_meas), target_gear=int(s.target_gear if s.kind != K.NONE
                                                          else s.current_gear),
        phase=int(s.phase), fault_code=int(supervision.fault_code(s)),
        shift_counter=int(s.shift_counter), strategy=int(c.strategy()),
        limp=int(s.phase == P.LIMP), brake_hold_req=int(s.hold_req))
    if not o.acl_ramped:
        s.acl_ramp = o.T_ACL
    out, corrected = invariants.enforce(out, inputs, s.prev_T_ACL_req, cal)
    if out.T_ACL_req < s.acl_ramp:
        s.acl_ramp = out.T_ACL_req
    if corrected:
        s.guard_count += 1
    s.fault_code = out.fault_code
    s.prev_T_ACL_req = out.T_ACL_req
    s.prev_T_CL_req = out.T_CL_req
    s.prev_tq_type = out.tq_req_type
    s.prev_tq_value = out.tq_req_value
    s.prev_tq_path = out.tq_req_path
    if out.tq_req_type != Q.NONE:
        s.prev_tq_limit = out.tq_req_value
    s.pedal_prev = inputs.pedal
    if s.phase == P.SYNC and s.kind == K.ACL_UP:
        adaptation.record(s, cal, s.sync_time, raw.T_e, raw.T_ACL_act, raw.omega_p)
    if s.phase == P.CREEP:      # the touch point from the creep's torque balance
        adaptation.touch_record(s, cal, _adaptation_inputs_ok(raw, s) and c.engaged(1)
                                and sig.engine_running, raw.T_CL_cap, raw.T_e, raw.omega_e, raw.omega_p)
    elif s.ad_tn:
        adaptation.touch_learn(s, cal)
    if o_kiss:              # the bus carries the nominal torque of the pressure / position
        out = replace(out, T_ACL_req=adaptation.acl_command(out.T_ACL_req, g, o_kiss, cal.acl.T_cap))
    elif g != 1.0:
        out = replace(out, T_ACL_req=min(out.T_ACL_req / g, cal.acl.T_cap))
    if o_touch:
        out = replace(out, T_CL_req=adaptation.cl_command(out.T_CL_req, o_touch, cal.clutch.T_full))
    return out, s
