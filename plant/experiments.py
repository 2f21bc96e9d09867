"""Simulated counterparts of the paper's closed forms (used by tools/paper_figures.py).

``simulate_acl_upshift`` runs the plant in the configuration of section 5.1: main
clutch locked (or open), no gear engaged, engine torque zero, constant T_ACL, on the
grade that keeps omega_s constant (the paper's assumption, made exact), until the
primary reaches the next gear's speed.
"""
from __future__ import annotations

from . import analysis as an
from .model import PATH_SLOW, RAD_S, TQ_EXACT, Plant
from .params import Vehicle, with_overrides


def simulate_acl_upshift(vehicle: Vehicle, gear: int = 1, n_pi_rpm: float = 4000.0,
                         T_ACL: float | None = None, clutch_closed: bool = True,
                         dt: float | None = None) -> dict:
    """Returns t_sync [s], dE [J] (primary side, eq. 16) and the mean powers [W]
    P_in, P_s, P_d from the plant's energy bookkeeping over the synchronisation."""
    veh = with_overrides(vehicle, {"driveline.compliance": False})
    if T_ACL is None:
        T_ACL = 0.5 * veh.T_e_max
    if dt is None:
        dt = 1e-3 if clutch_closed else 1e-5
    w_pi = n_pi_rpm * RAD_S
    t_i, t_n = an.tau(veh, gear), an.tau(veh, gear + 1)
    v0 = w_pi / (t_i * veh.driveline.tau_f) * veh.vehicle.wheel_radius_m
    if clutch_closed:
        p = Plant(veh, dt=dt, gear=0, v0=v0, omega_e0=w_pi)
    else:
        p = Plant(veh, dt=dt, gear=0, v0=v0, omega_e0=0.5 * w_pi, omega_p0=w_pi)
    p.cmd.tq_req_type, p.cmd.tq_req_path, p.cmd.tq_req_value = TQ_EXACT, PATH_SLOW, 0.0
    p.cmd.T_ACL_req = T_ACL
    p.driver.grade = an.grade_holding_speed(veh, v0, T_ACL)
    p.settle_actuators()
    d = veh.driveline
    J = d.J_e + d.J_p if clutch_closed else d.J_p
    ke0 = 0.5 * J * p.omega_p ** 2
    prev_gap = p.omega_p - t_n * p.omega_s
    t_prev = p.t
    e_prev = (p.energy.E_in, p.energy.E_s, p.energy.E_d_ACL)
    n_max = int(5.0 / dt)
    for _ in range(n_max):
        p.advance(1)
        gap = p.omega_p - t_n * p.omega_s
        e_now = (p.energy.E_in, p.energy.E_s, p.energy.E_d_ACL)
        if gap <= 0.0:
            f = prev_gap / (prev_gap - gap)
            t = t_prev + f * dt
            E = [a + f * (b - a) for a, b in zip(e_prev, e_now)]
            break
        prev_gap, t_prev, e_prev = gap, p.t, e_now
    else:
        raise RuntimeError("the primary never reached the next gear's speed")
    dE = 0.5 * J * (t_n * p.omega_s) ** 2 - ke0
    return {"t_sync": t, "dE": dE, "P_in": E[0] / t, "P_s": E[1] / t, "P_d": E[2] / t,
            "T_ACL": T_ACL, "clutch_closed": clutch_closed}
