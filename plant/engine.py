"""The engine and its ECU (paper section 2; the reference vehicle in docs/plant.md).

Full-load and motoring curves resampled on a uniform speed grid (O(1) lookup), the
pedal map ``T_min + f(pedal) (T_max - T_min)``, idle speed control (PI with
anti-windup, acting on the fast path with priority near idle), the torque
intervention of the TCU by type and path (SLOW: the air path, first order
``tau_air_s``; FAST: the spark path, first order ``tau_fast_s``, which can only reduce
below the air torque), the rev limiter (fuel cut with hysteresis) and the stall below
``stall_rpm`` (friction only afterwards). Units SI, speeds in rad/s.

The crankshaft's friction once stalled is a friction element of the driveline
(plant.friction); this module gives its sliding torque.
"""
from __future__ import annotations

import math

from .events import Event

from dbc.enums import EngineState, TqLimit, TqReqPath, TqReqType
from dbc.protocol import RAD_S_PER_RPM as RAD_S, RPM_PER_RAD_S as RPM  # noqa: F401

# DBC value tables (TCU_EngineTorqueReq, ECU_EngineStatus) as plain ints for the hot path
TQ_NONE, TQ_LIMIT_DOWN, TQ_RAISE, TQ_EXACT = (int(v) for v in (
    TqReqType.NONE, TqReqType.LIMIT_DOWN, TqReqType.RAISE, TqReqType.EXACT))
PATH_SLOW, PATH_FAST = int(TqReqPath.SLOW), int(TqReqPath.FAST)
ENG_OFF, ENG_RUNNING, ENG_IDLE_CONTROL, ENG_REV_LIMIT, ENG_STALLED = (int(v) for v in (
    EngineState.OFF, EngineState.RUNNING, EngineState.IDLE_CONTROL, EngineState.REV_LIMIT,
    EngineState.STALLED))

LIM_NONE, LIM_SPARK, LIM_IDLE, LIM_FUEL_CUT, LIM_FULL_LOAD, LIM_MOTORING = (int(v) for v in (
    TqLimit.NONE, TqLimit.SPARK_AUTHORITY, TqLimit.IDLE_GOVERNOR, TqLimit.FUEL_CUT,
    TqLimit.FULL_LOAD, TqLimit.MOTORING))

_N_MAP = 256                  # uniform resampling of the engine curves


def interp(xs, ys, x):
    """Piecewise-linear interpolation, clamped at both ends."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    for i in range(1, len(xs)):
        if x <= xs[i]:
            f = (x - xs[i - 1]) / (xs[i] - xs[i - 1])
            return ys[i - 1] + f * (ys[i] - ys[i - 1])
    return ys[-1]


def idle_pi(I_isc: float, e_isc: float, Kp: float, Ki: float, dt: float, isc_max: float):
    """The idle speed controller, one step of dt: a PI on the speed error e_isc [rad/s]
    (idle target minus crank speed), its integrator I_isc and its output both limited to
    0..isc_max [Nm]. Returns (I_isc, u): the integrator after the step and the torque the
    controller adds above the motoring curve."""
    I_isc = I_isc + Ki * e_isc * dt
    if I_isc < 0.0:
        I_isc = 0.0
    elif I_isc > isc_max:
        I_isc = isc_max
    u = Kp * e_isc + I_isc
    if u < 0.0:
        u = 0.0
    elif u > isc_max:
        u = isc_max
    return I_isc, u


class Engine:
    """Engine torque production and its ECU; one :meth:`step` per time step.

    State: ``T_air`` (air-path torque), ``T_e`` (crank torque), ``I_isc`` (idle
    integrator), ``stalled``, ``rev_cut``. After a step: ``T_max``, ``T_min`` (the
    curves at the present speed), ``T_drv`` (driver demand incl. idle control) and
    ``interv`` (TqIntervState: 0 none, 1 limit, 2 raise, 3 exact), ``interv_fast``
    (the intervention acts on the spark path) and ``limit`` (TqLimit: the last bound that
    acted on the torque target, 0 none) - the ECU's state on the bus (ECU_Engine1/2).
    """

    __slots__ = ("dt", "_fl", "_ml", "_inv_dw", "_imax", "_ped_x", "_ped_y", "_a_air", "_a_fast",
                 "w_idle_warm", "w_idle_cold", "cold_below_C", "_Kp", "_Ki", "_isc_max",
                 "_w_rev", "_w_rev_lo", "w_stall", "cap_stalled",
                 "_cfg", "_slopes", "_pf_memo", "spark_authority", "T_air", "T_e", "I_isc", "stalled", "rev_cut", "T_max", "T_min", "T_drv",
                 "interv", "interv_fast", "limit")

    def __init__(self, en, dt: float):
        """``en`` is the vehicle file's ``engine`` section (plant.params)."""
        self.dt = dt
        w_top = en.speed_rpm[-1] * RAD_S
        xs = [x * RAD_S for x in en.speed_rpm]
        self._inv_dw = (_N_MAP - 1) / w_top
        self._imax = _N_MAP - 2
        grid = [w_top * i / (_N_MAP - 1) for i in range(_N_MAP)]
        self._fl = [interp(xs, en.full_load_Nm, g) for g in grid]
        self._ml = [interp(xs, en.motoring_Nm, g) for g in grid]
        self._ped_x = list(en.pedal)
        self._ped_y = list(en.pedal_fraction)
        self._a_air = 1.0 - math.exp(-dt / en.tau_air_s)
        self._a_fast = 1.0 - math.exp(-dt / en.tau_fast_s)
        self.w_idle_warm = en.idle_rpm * RAD_S
        self.w_idle_cold = (en.idle_rpm + en.idle_cold_extra_rpm) * RAD_S
        self.cold_below_C = en.idle_cold_below_C
        self._Kp = en.idle_Kp
        self._Ki = en.idle_Ki
        self._isc_max = en.idle_T_max_Nm
        self._w_rev = en.rev_limit_rpm * RAD_S
        self._w_rev_lo = (en.rev_limit_rpm - en.rev_limit_hyst_rpm) * RAD_S
        self.w_stall = en.stall_rpm * RAD_S
        self.cap_stalled = en.stalled_friction_Nm
        # what step() reads, in one tuple (one attribute access in the hot path)
        self._cfg = (self._inv_dw, self._imax, self._fl, self._ml, self._a_air, self._a_fast,
                     self._Kp, self._Ki, self._isc_max, self._w_rev, self._w_rev_lo, dt)
        # the curves' slope per grid cell (fl[i + 1] - fl[i], ml[i + 1] - ml[i])
        self._slopes = (tuple(b - a for a, b in zip(self._fl, self._fl[1:])),
                        tuple(b - a for a, b in zip(self._ml, self._ml[1:])))
        self.spark_authority = 1e9                # [Nm] largest cut below the air torque
        self._pf_memo = (None, 0.0)               # (pedal, its fraction): the last look-up
        self.stalled = False
        self.rev_cut = False
        self.T_air = self.T_e = self.I_isc = 0.0
        self.T_max = self.T_min = self.T_drv = 0.0
        self.interv = 0
        self.interv_fast = False
        self.limit = LIM_NONE

    def maps(self, w):
        """Full-load and motoring torque at engine speed w [rad/s]."""
        x = w * self._inv_dw
        if x < 0.0:
            x = 0.0
        i = int(x)
        if i > self._imax:
            i = self._imax
        f = x - i
        fl, ml = self._fl, self._ml
        return fl[i] + (fl[i + 1] - fl[i]) * f, ml[i] + (ml[i + 1] - ml[i]) * f

    def pedal_fraction(self, pedal):
        """Share of (full load - motoring) above motoring the driver asks for at pedal 0..1
        (the last look-up kept: the pedal changes at most once per command cycle)."""
        last, f = self._pf_memo
        if pedal == last:
            return f
        f = interp(self._ped_x, self._ped_y, min(max(pedal, 0.0), 1.0))
        self._pf_memo = (pedal, f)
        return f

    def w_idle(self, T_oil_C):
        """Idle speed target [rad/s]: raised while the oil is cold."""
        return self.w_idle_cold if T_oil_C < self.cold_below_C else self.w_idle_warm

    def start(self, w):
        """Initial state at speed w: the air path at the driver demand (pedal 0), the
        idle controller holding idle if the engine is near idle."""
        T_max, T_min = self.maps(w)
        near_idle = w <= self.w_idle_warm * 1.05
        self.I_isc = min(-T_min, self._isc_max) if near_idle else 0.0
        T_drv = max(T_min, T_min + self.I_isc) if near_idle else T_min
        self.T_air = self.T_e = T_drv
        self.T_max, self.T_min, self.T_drv, self.interv = T_max, T_min, T_drv, 0
        self.interv_fast, self.limit = False, LIM_NONE
        self.stalled = self.rev_cut = False

    def start_at_pedal(self, w, pedal):
        """A run that starts rolling starts in steady state: the air path and the engine
        torque at the driver's demand of pedal at speed w, not at the motoring torque
        (docs/comfort.md). Near idle the idle controller's start is kept."""
        if self.stalled or w <= self.w_idle_warm * 1.05:
            return
        T_max, T_min = self.maps(w)
        T_drv = T_min + self.pedal_fraction(pedal) * (T_max - T_min)
        self.T_air = self.T_e = self.T_drv = T_drv

    def step(self, we, m_e, pf, w_idle, rq_type, rq_fast, rq_val, settle, events, t):
        """Advance the ECU by one step at crank speed we; returns the crank torque T_e.

        m_e: the stalled crank's sign memory (its friction at zero speed); pf: pedal
        fraction; rq_*: the TCU's request (type, fast path?, value [Nm]); settle: jump
        the lags to their targets; events: list to append a rev_limit event to (``t``).
        """
        inv_dw, imax, fl, ml, a_air, a_fast, Kp, Ki, isc_max, w_rev, w_rev_lo, dt = self._cfg
        x = we * inv_dw
        if x < 0.0:
            x = 0.0
        i = int(x)
        if i > imax:
            i = imax
        f = x - i
        T_max = fl[i] + (fl[i + 1] - fl[i]) * f            # full-load curve
        T_min = ml[i] + (ml[i + 1] - ml[i]) * f            # motoring curve (< 0)
        self.T_max = T_max
        self.T_min = T_min
        if self.stalled:
            self.T_drv = 0.0
            self.interv = 0
            self.interv_fast = False
            self.limit = LIM_NONE
            self.T_air = 0.0
            self.I_isc = 0.0
            # a stalled engine is friction only: the motoring curve against the
            # rotation, static friction of the same size at zero speed
            cap_e = self.cap_stalled
            sgn_e = 1.0 if we > 0.0 else (-1.0 if we < 0.0 else m_e)
            T_e = (T_min if T_min < -cap_e else -cap_e) * sgn_e
            self.T_e = T_e
            return T_e
        T_ped = T_min + pf * (T_max - T_min)                # pedal-to-torque map
        I_isc, u = idle_pi(self.I_isc, w_idle - we, Kp, Ki, dt, isc_max)   # idle speed control
        self.I_isc = I_isc
        T_isc = T_min + u
        T_drv = T_ped if T_ped > T_isc else T_isc
        self.T_drv = T_drv
        # torque intervention (type, value, path)
        if rq_type == TQ_NONE:
            air_t = T_drv
            fast_t = 1e9
            interv = 0
        else:
            if rq_type == TQ_LIMIT_DOWN:
                tq = rq_val if rq_val < T_drv else T_drv
                interv = 1 if rq_val < T_drv else 0
            elif rq_type == TQ_RAISE:
                tq = rq_val if rq_val > T_drv else T_drv
                interv = 2 if rq_val > T_drv else 0
            else:
                tq = rq_val
                interv = 3
            if rq_fast:
                # spark path: the air keeps the driver's charge (or more), spark cuts
                air_t = T_drv if rq_type == TQ_LIMIT_DOWN else (rq_val if rq_val > T_drv else T_drv)
                fast_t = tq
            else:
                air_t = tq
                fast_t = 1e9
        self.interv = interv
        self.interv_fast = rq_fast and interv != 0
        lim = LIM_NONE
        if air_t > T_max:
            air_t = T_max
            lim = LIM_FULL_LOAD
        elif air_t < T_min:
            air_t = T_min
            lim = LIM_MOTORING
        T_air = self.T_air
        T_air += (air_t - T_air) * a_air                     # slow air path, first order
        if settle:
            T_air = air_t
        self.T_air = T_air
        if fast_t < T_air - self.spark_authority:            # spark retard authority
            fast_t = T_air - self.spark_authority
            lim = LIM_SPARK
        tgt = T_air if T_air < fast_t else fast_t            # spark can only reduce
        if tgt < T_isc and we < w_idle + 50.0:               # idle governor has priority
            tgt = T_isc
            lim = LIM_IDLE
        # rev limiter (fuel cut with hysteresis)
        rev_cut = self.rev_cut
        if rev_cut:
            if we < w_rev_lo:
                rev_cut = self.rev_cut = False
        elif we > w_rev:
            rev_cut = self.rev_cut = True
            events.append(Event(t, "rev_limit", "engine", we * RPM))
        if rev_cut:
            tgt = T_min
            lim = LIM_FUEL_CUT
        if tgt > T_max:
            tgt = T_max
            lim = LIM_FULL_LOAD
        elif tgt < T_min:
            tgt = T_min
            lim = LIM_MOTORING
        self.limit = lim
        T_e = self.T_e
        T_e += (tgt - T_e) * a_fast                          # fast (spark) path
        if settle:
            T_e = tgt
        self.T_e = T_e
        return T_e

    def state_code(self, pedal):
        """ECU_EngineStatus value after a step."""
        if self.stalled:
            return ENG_STALLED
        if self.rev_cut:
            return ENG_REV_LIMIT
        T_ped = self.T_min + self.pedal_fraction(pedal) * (self.T_max - self.T_min)
        if self.I_isc > 0.5 and self.T_drv > T_ped + 0.5:
            return ENG_IDLE_CONTROL
        return ENG_RUNNING
