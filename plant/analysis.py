"""The paper's closed forms (eq. 1 to 24), driven by a vehicle file.

Speeds in rad/s unless a name says ``_rpm``; torques in Nm; gears are numbered 1..5
(``tau(vehicle, 1)`` = tau_I). ``J_p_star`` is J_p with the main clutch open and
J_e + J_p with it closed (section 5.1).
"""
from __future__ import annotations

import math

from .params import Vehicle, load_vehicle

from dbc.protocol import RAD_S_PER_RPM as RAD_S, RPM_PER_RAD_S as RPM  # noqa: E402


def tau(vehicle: Vehicle, gear: int) -> float:
    """Gear ratio tau_i of gear 1..5."""
    return vehicle.driveline.tau[gear - 1]


def J_p_star(vehicle: Vehicle, clutch_closed: bool) -> float:
    """Equivalent primary inertia (section 5.1): J_p, or J_e + J_p with the clutch closed."""
    d = vehicle.driveline
    return d.J_e + d.J_p if clutch_closed else d.J_p


def inertia_ratio(vehicle: Vehicle) -> float:
    """(J_e + J_p) / J_p: how much the engine multiplies the primary inertia."""
    return J_p_star(vehicle, True) / J_p_star(vehicle, False)


# ---------------------------------------------------------------- kinematics
def omega_p_at(vehicle: Vehicle, v_veh: float, gear: int) -> float:
    """Eq. 1, 2: omega_p = omega_s tau_i = V/R tau_f tau_i (= omega_ACL_D)."""
    return v_veh / vehicle.vehicle.wheel_radius_m * vehicle.driveline.tau_f * tau(vehicle, gear)


def omega_ACL_d(vehicle: Vehicle, v_veh: float) -> float:
    """Eq. 3: driven ACL disks, omega_s tau_V = V/R tau_f tau_V."""
    return v_veh / vehicle.vehicle.wheel_radius_m * vehicle.driveline.tau_f * vehicle.tau_V


def delta_n_ACL_rpm(vehicle: Vehicle, omega_p: float, gear: int) -> float:
    """Eq. 4: ACL slip speed [rpm] at fixed gear, omega_p (1 - tau_V / tau_i) 30/pi."""
    return omega_p * (1.0 - vehicle.tau_V / tau(vehicle, gear)) * RPM


# ---------------------------------------------------------------- one d.o.f. (gear engaged)
def one_dof_domega_s(vehicle: Vehicle, gear: int, T_e: float, T_ACL: float, T_L: float) -> float:
    """Eq. 7 solved for the secondary-shaft acceleration (main clutch and gear engaged).

    T_L is the load torque at the secondary shaft; the load inertia J_L is the vehicle
    file's secondary shaft plus the vehicle reflected (rigid driveline).
    """
    ti, tV = tau(vehicle, gear), vehicle.tau_V
    d = vehicle.driveline
    J = vehicle.J_L + (d.J_p + d.J_e) * ti * ti
    return (T_e * ti - T_ACL * (ti - tV) - T_L) / J           # eq. 7


def P_d_one_dof(vehicle: Vehicle, gear: int, T_ACL: float, omega_p: float) -> float:
    """Eq. 8: power dissipated in the slipping ACL with a gear engaged."""
    return T_ACL * omega_p * (1.0 - vehicle.tau_V / tau(vehicle, gear))


def T_gi(vehicle: Vehicle, T_e: float, T_ACL: float, domega_e: float) -> float:
    """Eq. 5 / 9: torque through the engaged gear pair, primary side:
    T_gi = T_e - T_ACL - (J_e + J_p) domega_e. Eq. 9 is its three cases
    (T_ACL = 0; T_ACL = T_e - (J_e+J_p) domega_e gives 0; larger T_ACL gives < 0)."""
    d = vehicle.driveline
    return T_e - T_ACL - (d.J_e + d.J_p) * domega_e


def T_gi_one_dof(vehicle: Vehicle, gear: int, T_e: float, T_ACL: float, T_L: float) -> float:
    """T_gi with domega_e from eq. 7 (domega_e = tau_i domega_s)."""
    dws = one_dof_domega_s(vehicle, gear, T_e, T_ACL, T_L)
    return T_gi(vehicle, T_e, T_ACL, tau(vehicle, gear) * dws)


def T_ACL_unload(vehicle: Vehicle, gear: int, T_e: float, T_L: float) -> float:
    """Eq. 9, second case, made explicit: the ACL torque at which the engaged gear
    carries no torque (T_gi = 0), with domega_e from eq. 7."""
    ti, tV = tau(vehicle, gear), vehicle.tau_V
    d = vehicle.driveline
    J_ep = d.J_e + d.J_p
    J_L = vehicle.J_L
    return (T_e * J_L + ti * J_ep * T_L) / (J_L + ti * tV * J_ep)


# ---------------------------------------------------------------- two d.o.f., upshift by the ACL
def dE_k(vehicle: Vehicle, omega_pi: float, gear: int, next_gear: int, clutch_closed: bool) -> float:
    """Eq. 16: kinetic energy change of the primary side, 1/2 J_p* (w_p,i+1^2 - w_p,i^2)
    with omega_s constant (negative for an upshift)."""
    J = J_p_star(vehicle, clutch_closed)
    w_next = omega_pi * tau(vehicle, next_gear) / tau(vehicle, gear)
    return 0.5 * J * (w_next ** 2 - omega_pi ** 2)


def dt_up(vehicle: Vehicle, omega_pi: float, gear: int, T_ACL: float, clutch_closed: bool) -> float:
    """Eq. 18: synchronisation time of the upshift gear -> gear+1 by a constant T_ACL
    with null engine torque: -J_p*/T_ACL (tau_i+1/tau_i - 1) omega_pi."""
    J = J_p_star(vehicle, clutch_closed)
    return -J / T_ACL * (tau(vehicle, gear + 1) / tau(vehicle, gear) - 1.0) * omega_pi


def P_in_mean(vehicle: Vehicle, omega_pi: float, gear: int, T_ACL: float, T_e: float = 0.0) -> float:
    """Eq. 19 (T_e = 0) and eq. 23: mean inertial (synchronisation) power of an upshift,
    1/2 (T_e - T_ACL) omega_pi (tau_i+1/tau_i + 1). Negative = kinetic energy released."""
    r = tau(vehicle, gear + 1) / tau(vehicle, gear)
    return 0.5 * (T_e - T_ACL) * omega_pi * (r + 1.0)


def P_s_mean(vehicle: Vehicle, omega_pi: float, gear: int, T_ACL: float) -> float:
    """Eq. 20: mean power at the secondary shaft, T_ACL omega_pi tau_V / tau_i."""
    return T_ACL * omega_pi * vehicle.tau_V / tau(vehicle, gear)


def P_d_mean(vehicle: Vehicle, omega_pi: float, gear: int, T_ACL: float) -> float:
    """Eq. 21: mean ACL dissipation, 1/2 T_ACL omega_pi (1 + tau_i+1/tau_i - 2 tau_V/tau_i)."""
    ti = tau(vehicle, gear)
    return 0.5 * T_ACL * omega_pi * (1.0 + tau(vehicle, gear + 1) / ti - 2.0 * vehicle.tau_V / ti)


def T_w(vehicle: Vehicle, T_ACL: float) -> float:
    """Eq. 22: wheel torque during the synchronisation, T_ACL tau_V tau_f."""
    return T_ACL * vehicle.tau_V * vehicle.driveline.tau_f


def dT_for_dt(vehicle: Vehicle, omega_s: float, gear: int, next_gear: int, dt: float,
              clutch_closed: bool = True) -> float:
    """Eq. 24: constant T_e - T_ACL that synchronises the primary from gear to next_gear
    in dt: J_p*/dt omega_s (tau_next - tau_i). Negative for upshifts."""
    J = J_p_star(vehicle, clutch_closed)
    return J / dt * omega_s * (tau(vehicle, next_gear) - tau(vehicle, gear))


# ---------------------------------------------------------------- vehicle side
def road_load_force(vehicle: Vehicle, v_veh: float, grade: float = 0.0) -> float:
    """Rolling resistance, aerodynamic drag and grade [N] (v_veh >= 0)."""
    vv = vehicle.vehicle
    m_g = vv.mass_kg * vv.g
    return (vv.rolling_coeff * m_g * math.cos(grade) + m_g * math.sin(grade)
            + 0.5 * vv.air_density * vv.CdA_m2 * v_veh * v_veh)


def m_eq_neutral(vehicle: Vehicle) -> float:
    """Equivalent translating mass with no gear engaged [kg]: m + J_wheels/R^2 + J_s tau_f^2/R^2."""
    R = vehicle.vehicle.wheel_radius_m
    return vehicle.J_L * (vehicle.driveline.tau_f / R) ** 2


def accel_in_gap(vehicle: Vehicle, v_veh: float, T_ACL: float, grade: float = 0.0) -> float:
    """Vehicle acceleration during the synchronisation phase (no gear engaged) with the
    ACL carrying T_ACL (eq. 11, 22); T_ACL = 0 is the torque gap of an MT or plain AMT."""
    R = vehicle.vehicle.wheel_radius_m
    return (T_w(vehicle, T_ACL) / R - road_load_force(vehicle, v_veh, grade)) / m_eq_neutral(vehicle)


def grade_holding_speed(vehicle: Vehicle, v_veh: float, T_ACL: float) -> float:
    """Grade [rad] on which the ACL torque T_ACL (eq. 22) just holds the vehicle speed:
    the condition "omega_s constant" of eq. 16 and 18 made exact."""
    vv = vehicle.vehicle
    F = T_w(vehicle, T_ACL) / vv.wheel_radius_m - 0.5 * vv.air_density * vv.CdA_m2 * v_veh ** 2
    m_g = vv.mass_kg * vv.g
    f = vv.rolling_coeff
    # f m g cos(x) + m g sin(x) = F  ->  sqrt(1+f^2) sin(x + atan f) = F/(m g)
    return math.asin(F / (m_g * math.sqrt(1.0 + f * f))) - math.atan(f)


def engine_torque_at_pedal(vehicle: Vehicle, omega_e: float, pedal: float) -> float:
    """Driver-demand torque of the engine map at omega_e and pedal 0..1 (same map as the plant)."""
    en = vehicle.engine
    n = omega_e * RPM
    T_max = _interp(en.speed_rpm, en.full_load_Nm, n)
    T_min = _interp(en.speed_rpm, en.motoring_Nm, n)
    return T_min + _interp(en.pedal, en.pedal_fraction, pedal) * (T_max - T_min)


def _interp(xs, ys, x):
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    for i in range(1, len(xs)):
        if x <= xs[i]:
            return ys[i - 1] + (x - xs[i - 1]) / (xs[i] - xs[i - 1]) * (ys[i] - ys[i - 1])
    return ys[-1]


def fig7_torques(vehicle: Vehicle, v_veh: float, pedal: float = 0.7, dt: float = 1.0):
    """Fig. 7: constant engine and ACL torques for a 1st->2nd upshift and a 2nd->1st
    downshift in dt at vehicle speed v_veh, the engine at the driver's demand (pedal).

    Returns dict with T_e and T_ACL for "up" and "down" (eq. 24: T_ACL = T_e - dT).
    The engine torque is taken at the primary speed where the shift starts.
    """
    R, tf = vehicle.vehicle.wheel_radius_m, vehicle.driveline.tau_f
    w_s = v_veh / R * tf
    out = {}
    for key, (gi, gn) in (("up", (1, 2)), ("down", (2, 1))):
        T_e = engine_torque_at_pedal(vehicle, w_s * tau(vehicle, gi), pedal)
        dT = dT_for_dt(vehicle, w_s, gi, gn, dt, clutch_closed=True)
        out[key] = {"T_e": T_e, "T_ACL": T_e - dT, "dT": dT}
    return out


def paper_claims(vehicle: Vehicle | None = None, n_pi_rpm: float = 4000.0,
                 T_ACL_share: float = 0.5) -> dict:
    """The numbers the paper states for the 1st -> 2nd upshift (section 5.1), computed."""
    if vehicle is None:
        vehicle = load_vehicle()
    w = n_pi_rpm * RAD_S
    T_ACL = T_ACL_share * vehicle.T_e_max
    v12 = w / (tau(vehicle, 1) * vehicle.driveline.tau_f) * vehicle.vehicle.wheel_radius_m
    return {
        "n_pi_rpm": n_pi_rpm,
        "T_ACL_Nm": T_ACL,
        "dE_open_kJ": abs(dE_k(vehicle, w, 1, 2, clutch_closed=False)) / 1e3,
        "dE_closed_kJ": abs(dE_k(vehicle, w, 1, 2, clutch_closed=True)) / 1e3,
        "inertia_ratio": inertia_ratio(vehicle),
        "dt_closed_s": dt_up(vehicle, w, 1, T_ACL, clutch_closed=True),
        "dt_open_ms": dt_up(vehicle, w, 1, T_ACL, clutch_closed=False) * 1e3,
        "P_in_mean_kW": P_in_mean(vehicle, w, 1, T_ACL) / 1e3,
        "P_s_mean_kW": P_s_mean(vehicle, w, 1, T_ACL) / 1e3,
        "P_d_mean_kW": P_d_mean(vehicle, w, 1, T_ACL) / 1e3,
        "T_w_Nm": T_w(vehicle, T_ACL),
        "v_veh_kph": v12 * 3.6,
        "accel_gap_ACL175_mps2": accel_in_gap(vehicle, v12, 175.0),
        "accel_gap_noACL_mps2": accel_in_gap(vehicle, v12, 0.0),
    }
