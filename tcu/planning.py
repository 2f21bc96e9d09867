"""ACL shift planning from the car: the plateau and the synchronisation time.

Pure functions of the calibration's car model (ratios, J_p* = J_e + J_p, mass, wheel
radius) and the engine's torque range of the moment (ECU_Engine2's EngineTqMax /
EngineTqMin, else the calibration's engine.T_max / T_min), so that one calibration
rule serves every car of the envelope instead of a plateau tuned for one engine.

During the synchronisation the gear is out, the main clutch closed, and (eq. 18 with
the engine, section 5.2)

    J_p* d(omega_p)/dt = T_e - T_ACL
    the ACL pushes the car through 5th:  m a = T_ACL tau_V tau_f / R   (eq. 22)

The primary shaft must go from omega_s tau_i to the *moving* target omega_s tau_next in
dt: the engine is at T_e = T_ACL (1 + k) + dT, with dT of eq. 24
(J_p*/dt omega_s (tau_next - tau_i)) and k = J_p* tau_next tau_V tau_f^2 / (R^2 m) the
share of the ACL torque the engine needs to keep the primary shaft on the target that
the car's acceleration lifts. The engine must stay inside [T_lo + M, T_hi - M] with the
margin M = planning.engine_margin * engine.T_max left to the PID of eq. 25/26:

    upshift (dT < 0):   the end of the sync needs T_ACL (1 + k) <= T_hi,end - M
                        the sync itself needs  T_ACL (1 + k) + dT >= T_lo + M

T_hi,end is the engine's full load at the end of the synchronisation, at the engine speed
n_e tau_next / tau_i (an upshift pulls the engine down: a 100 Nm engine that gives its
peak at 3500 rpm has 93 Nm at the 1-2's 2100 rpm, where it must hold the shaft on the
rising target; a 400 Nm diesel has more there than at the shift's start). The caller
takes it from the calibration's full-load curve scaled by ECU_Engine2's EngineTqMax of
the moment (tcu.schedule.full_load); the closed-form bound of the report (hil.report,
gap_accel_bound) takes the same speed.
    downshift (dT > 0): T_ACL (1 + k) + dT <= T_hi - M

The plateau is the driver's torque (upshift; driver's minus dT for a downshift, as
before) within those bounds and the calibration's [T_acl_min, T_acl_max]; where the
target time cannot be met the synchronisation time is stretched (eq. 24 solved for dt)
up to planning.sync_time_max. Road load is left out: it only lowers the acceleration,
so k is an upper bound.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Plan:
    T_acl: float        # Nm ACL plateau
    sync_time: float    # s target synchronisation time (eq. 24)
    k: float            # share of T_ACL needed to follow the moving target (see above)
    dT: float           # Nm eq. 24 at sync_time


def acl_cap(cal, T_acl_cap: float | None) -> float:
    """Nm, the highest plateau: the ACL's true capacity (None: the calibration's acl.T_cap)
    less planning.acl_margin of it."""
    cap = cal.acl.T_cap if T_acl_cap is None else T_acl_cap
    return max(cap, 0.0) * (1.0 - cal.planning.acl_margin)


def k_follow(cal, target_gear: int) -> float:
    """J_p* tau_next tau_V tau_f^2 / (R^2 m): d(omega_p)_next/dt per ACL torque, times J_p*."""
    v = cal.vehicle
    return cal.J_star * cal.tau(target_gear) * cal.tau(5) * v.final_ratio ** 2 / (v.wheel_radius ** 2 * v.mass)


def dT_eq24(cal, omega_s: float, from_gear: int, target_gear: int, dt: float) -> float:
    """Eq. 24: dT = J_p*/dt omega_s (tau_next - tau_i)."""
    return cal.J_star / dt * omega_s * (cal.tau(target_gear) - cal.tau(from_gear))


def plan(cal, upshift: bool, omega_s: float, from_gear: int, target_gear: int,
         T_driver: float, T_lo: float, T_hi: float, dead_time: float = 0.0,
         T_acl_cap: float | None = None, T_hi_end: float | None = None) -> Plan:
    """The ACL plateau and the sync time of one ACL shift (see the module text).
    ``dead_time``: the engine's, as the TCU measured it (tcu.core._sync_dead_time); the
    synchronisation takes the dead time plus the planned time, so an upshift plans
    sec.sync_time - dead_time (at least half of sec.sync_time) where the engine has the room.
    ``T_acl_cap``: the true torque the ACL can carry (g (acl.T_cap - o); None: acl.T_cap).
    ``T_hi_end``: an upshift's engine ceiling at the end of the sync (None: T_hi)."""
    sec = cal.upshift if upshift else cal.downshift
    M = cal.planning.engine_margin * cal.engine.T_max
    k = k_follow(cal, target_gear)
    hi, lo = T_hi - M, T_lo + M
    t_min = max(sec.sync_time - dead_time, 0.5 * sec.sync_time) if upshift else sec.sync_time
    dt = t_min
    dT = dT_eq24(cal, omega_s, from_gear, target_gear, dt)
    T_drv = min(max(T_driver, 0.0), T_hi)
    cap = acl_cap(cal, T_acl_cap)
    if upshift:
        hi_end = hi if T_hi_end is None else T_hi_end - M
        T = min(T_drv, max(hi_end, 0.0) / (1.0 + k), sec.T_acl_max, cap)
        T = max(T, min(sec.T_acl_min, cap))
        room = T * (1.0 + k) - lo          # how far the engine may go under T_ACL (1 + k)
        if dT < 0.0 and room + dT < 0.0:   # cannot pull the primary shaft down in dt
            dt = cal.planning.sync_time_max if room <= 0.0 else \
                min(cal.J_star * omega_s * (cal.tau(from_gear) - cal.tau(target_gear)) / room,
                    cal.planning.sync_time_max)
    else:
        T = min(T_drv - dT, (hi - dT) / (1.0 + k), sec.T_acl_max, cap)
        if T < min(sec.T_acl_min, cap):              # the engine cannot lift the primary shaft in dt
            room = hi - sec.T_acl_min * (1.0 + k)
            need = cal.J_star * omega_s * (cal.tau(target_gear) - cal.tau(from_gear))
            dt = cal.planning.sync_time_max if room <= 0.0 else min(max(need / room, dt),
                                                                     cal.planning.sync_time_max)
            T = min(sec.T_acl_min, cap)
    dt = max(dt, t_min)
    return Plan(T_acl=T, sync_time=dt, k=k, dT=dT_eq24(cal, omega_s, from_gear, target_gear, dt))
