"""The ACL plateau against the engine's torque where the sync ends, and the handover's
end held to the step the gear's release leaves the car (the gearless acceleration of the
acceptance campaign, docs/campaign.md)."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

from tcu import core, planning, schedule
from tcu.calibration import load_calibration
from tcu.types import MsgStatus, TcuInputs

from plant import params  # noqa: E402

from test_tcu_planning_adaptation import ROOT, RPM, VEHICLES  # the shipped cars and their calibrations


def _cal(name: str, **overrides):
    return load_calibration(ROOT / "tcu" / "data" / VEHICLES[name], overrides=overrides or None)


def _veh(name: str):
    return params.load_vehicle(ROOT / "plant" / "data" / f"{name}.toml")


def _full_load(veh, rpm: float) -> float:
    e = veh.engine
    return float(__import__("numpy").interp(rpm, e.speed_rpm, e.full_load_Nm))


@pytest.mark.parametrize("name", sorted(VEHICLES))
def test_the_full_load_model_is_the_vehicles_curve(name):
    """hil calibrate derives engine.full_load_* from the vehicle file (hil.agreement)."""
    cal, veh = _cal(name), _veh(name)
    assert tuple(cal.engine.full_load_rpm) == tuple(veh.engine.speed_rpm)
    assert tuple(cal.engine.full_load_Nm) == tuple(veh.engine.full_load_Nm)


@pytest.mark.parametrize("name", sorted(VEHICLES))
def test_the_plateau_leaves_the_margin_at_the_sync_end_speed(name):
    """Eq. 24 with k: at the end of the sync the engine holds T_ACL (1 + k) at the speed
    n_e tau_next / tau_i; the plan keeps planning.engine_margin free of the full load there
    (the vehicle file's curve), not at the shift's start speed."""
    cal, veh = _cal(name), _veh(name)
    d = veh.driveline
    M = cal.planning.engine_margin * cal.engine.T_max
    for i in (1, 2, 3):
        n0 = 3500.0
        T0, T_end = _full_load(veh, n0), _full_load(veh, n0 * d.tau[i] / d.tau[i - 1])
        p = planning.plan(cal, True, n0 * RPM / d.tau[i - 1], i, i + 1, T0, -40.0, T0, T_hi_end=T_end)
        assert p.T_acl * (1.0 + p.k) <= T_end - M + 1e-6, (name, i)
        # binding where the engine is the limit: the plateau is exactly what the end allows
        others = min(T0, cal.upshift.T_acl_max, cal.acl.T_cap * (1.0 - cal.planning.acl_margin))
        if (T_end - M) / (1.0 + p.k) < others:
            assert p.T_acl == pytest.approx((T_end - M) / (1.0 + p.k)), (name, i)


def test_the_city_cars_plateau_follows_its_falling_full_load_and_the_estates_its_rising_one():
    """The 100 Nm city car gives 93 Nm at the 1-2's 2100 rpm (the plan at the start's 100 Nm
    left the sync 3 Nm, the ACL was trimmed away: 0.30 m/s^2 in the gap); the 400 Nm
    estate has 400 Nm there against 330 at 3500 rpm."""
    for name, lower in (("city_car", True), ("heavy_estate", False)):
        cal, veh = _cal(name), _veh(name)
        d = veh.driveline
        T0 = _full_load(veh, 3500.0)
        T_end = _full_load(veh, 3500.0 * d.tau[1] / d.tau[0])
        w_s = 3500.0 * RPM / d.tau[0]
        start = planning.plan(cal, True, w_s, 1, 2, T0, -40.0, T0, T_acl_cap=1.25 * cal.acl.T_cap)
        end = planning.plan(cal, True, w_s, 1, 2, T0, -40.0, T0, T_acl_cap=1.25 * cal.acl.T_cap,
                            T_hi_end=T_end)
        assert (end.T_acl < start.T_acl) if lower else (end.T_acl > start.T_acl), name


def _inputs(cal, rpm: float, T_e_max: float) -> TcuInputs:
    w = rpm * RPM
    return TcuInputs(omega_e=w, omega_p=w, omega_s=w / cal.tau(1), T_e=T_e_max, T_driver=T_e_max,
                     T_e_max=T_e_max, T_e_min=-20.0, pedal=1.0, st_ecu_engine2=MsgStatus.OK)


def test_the_core_plans_on_the_full_load_at_the_sync_end():
    """_plan_acl_shift: the ceiling at n_e tau_2 / tau_1 from the full-load model scaled by
    ECU_Engine2's EngineTqMax of the moment."""
    cal = _cal("city_car")
    s = core.initial_state(cal)
    s.from_gear, s.target_gear, s.kind = 1, 2, core.K.ACL_UP
    inp = _inputs(cal, 3500.0, 100.0)
    c = core.Ctx(inp, s, cal, core._derive(inp, s, cal))
    core._plan_acl_shift(c)
    n_end = 3500.0 * cal.tau(2) / cal.tau(1)
    T_end = schedule.full_load(n_end, inp, cal)
    assert T_end == pytest.approx(_full_load(_veh("city_car"), n_end))
    k = planning.k_follow(cal, 2)
    assert s.T_acl_plateau == pytest.approx((T_end - cal.planning.engine_margin * cal.engine.T_max) / (1 + k))


def _ctx(name: str, from_gear: int, phase_time: float, traj_time: float = 0.2):
    cal = _cal(name)
    s = SimpleNamespace(from_gear=from_gear, phase_time=phase_time, traj_time=traj_time)
    return SimpleNamespace(s=s, cal=cal), cal


@pytest.mark.parametrize("name", sorted(VEHICLES))
def test_the_handover_ends_with_the_gear_unloaded_to_the_step_the_car_may_take(name):
    """A gear torque T_g left at the release steps the car by T_g tau_i tau_f / (R m_eq):
    the handover's tolerance is held to upshift.handover_accel_tol of that, for
    upshift.handover_wait past the trajectory; then upshift.handover_tol alone."""
    for g in (1, 2, 3):
        c, cal = _ctx(name, g, 0.2)
        tol_g, tol_acl = core._handover_tols(c)
        v = cal.vehicle
        per = v.final_ratio / (v.wheel_radius * core.m_eq(cal, 0))
        assert min(tol_g * cal.tau(g), tol_acl * cal.tau(5)) * per <= cal.upshift.handover_accel_tol + 1e-9
        assert tol_g <= cal.upshift.handover_tol and tol_acl <= cal.upshift.handover_tol
        assert tol_g == pytest.approx(min(cal.upshift.handover_tol, cal.upshift.handover_accel_tol / (per * cal.tau(g))))
        late = cal.comfort.corner_time + cal.upshift.handover_wait + 0.2 + 0.01
        c2, _ = _ctx(name, g, late)
        assert core._handover_tols(c2) == (cal.upshift.handover_tol, cal.upshift.handover_tol)


def test_the_city_cars_first_gear_may_keep_a_few_nm_not_twenty():
    """20 Nm on the city car's 1st is 1.1 m/s^2 at the release: more than the gap's plateau."""
    c, cal = _ctx("city_car", 1, 0.1)
    tol_g, _ = core._handover_tols(c)
    v = cal.vehicle
    assert cal.upshift.handover_tol * cal.tau(1) * v.final_ratio / (v.wheel_radius * core.m_eq(cal, 0)) > 1.0
    assert tol_g < 5.0
    off, _ = _ctx("city_car", 1, 0.1)
    off.cal = _cal("city_car", **{"upshift.handover_accel_tol": 0.0})
    assert core._handover_tols(off) == (20.0, 20.0)


def test_eq9_takes_the_primary_shafts_own_acceleration_not_the_bodys():
    """With the half-shafts twisting (the shuffle) the shaft the gear holds accelerates
    unlike the body: eq. 9 is its torque balance, so the estimate takes its speed's rate."""
    cal = _cal("heavy_estate", **{"upshift.ax_filter": 0.0})
    s = core.initial_state(cal)
    s.current_gear = 1
    w0, rate = 3600.0 * RPM, 80.0                      # rad/s, rad/s^2: the shaft ahead of the body
    for k in range(3):
        inp = TcuInputs(omega_e=w0 + rate * k * cal.cycle_time, omega_p=w0 + rate * k * cal.cycle_time,
                        omega_s=(w0 + rate * k * cal.cycle_time) / cal.tau(1), T_e=300.0, T_ACL_act=270.0,
                        a_x=0.5, T_e_max=330.0, T_e_min=-40.0)
        sig = core._derive(inp, s, cal)
    assert sig.wdot_pm_f == pytest.approx(rate, rel=1e-6)
    c = core.Ctx(inp, s, cal, sig)
    assert core._unloaded_torque(c) == pytest.approx(300.0 - 270.0 - cal.J_star * rate, rel=1e-6)
    # the body's a_x alone would have put J* omega_dot at a sixth of that
    assert cal.J_star * sig.wdot_p_f < 0.5 * cal.J_star * rate
