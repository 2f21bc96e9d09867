"""Friction the TCU does not know: the ACL's wet mu over slip speed and
temperature, the main clutch's dry mu over temperature, both clutches' thermal model,
wear, and the nominal actuator map against the truth."""
import math

import pytest

from plant import friction as fr
from plant.clutchthermal import ACL_C_J_K, ACL_G_W_K, ClutchThermal
from plant.drive import ScriptedDrive
from plant.friction import DryMu, WetMu, interp1, interp2
from plant.model import RAD_S, TQ_EXACT, Plant
from plant.params import load_vehicle, with_overrides
from plant.tolerances import ToleranceError, Tolerances, parse_sets

VEH = load_vehicle()
T_NOM = VEH.thermal.T_oil_init_C              # 80 degC: where the calibration's mu holds
S, T, M = fr.WET_SLIP_RAD_S, fr.WET_TEMP_C, fr.WET_MU_REL


# ------------------------------------------------------------------ the tables
def test_wet_mu_is_its_table_at_the_grid_points_and_one_at_the_nominal_point():
    mu = WetMu(T_NOM)
    ref = interp2(S, T, M, fr.WET_S_REF, T_NOM)
    for j, t in enumerate(T):
        for i, s in enumerate(S):
            assert mu.kinetic(s, t) == pytest.approx(M[j][i] / ref, rel=1e-12)
            assert mu.kinetic(-s, t) == mu.kinetic(s, t)           # either slip direction
    assert mu.kinetic(fr.WET_S_REF, T_NOM) == pytest.approx(1.0, rel=1e-12)


def test_wet_mu_interpolates_bilinearly_between_grid_points():
    mu = WetMu(T_NOM)
    # halfway in slip between 5 and 10 rad/s at 80 degC (row 2)
    assert mu.kinetic(7.5, 80.0) == pytest.approx(0.5 * (M[2][1] + M[2][2]))
    # halfway in temperature between 40 and 80 degC at 20 rad/s (column 3)
    assert mu.kinetic(20.0, 60.0) == pytest.approx(0.5 * (M[1][3] + M[2][3]))
    # a cell's centre is the mean of its four corners
    c = 0.25 * (M[2][4] + M[2][5] + M[3][4] + M[3][5])
    assert mu.kinetic(75.0, 100.0) == pytest.approx(c)


def test_wet_mu_is_clamped_outside_the_table():
    mu = WetMu(T_NOM)
    assert mu.kinetic(1000.0, 80.0) == mu.kinetic(S[-1], 80.0)
    assert mu.kinetic(50.0, -30.0) == mu.kinetic(50.0, T[0])
    assert mu.kinetic(50.0, 150.0) == mu.kinetic(50.0, T[-1])
    assert mu.kinetic(1e4, 1e4) == pytest.approx(M[-1][-1])


def test_wet_mu_rises_with_slip_and_static_is_no_higher_than_low_slip_kinetic():
    mu = WetMu(T_NOM)
    for t in (20.0, 40.0, 60.0, 80.0, 100.0, 120.0):
        vals = [mu.kinetic(s, t) for s in range(0, 301, 5)]
        assert all(b >= a for a, b in zip(vals, vals[1:]))        # mu-v slope >= 0 everywhere
        assert vals[-1] > vals[0] * 1.05                           # and clearly positive
        assert mu.static(t) <= mu.kinetic(0.0, t)                  # well-behaved fluid
    judder = WetMu(T_NOM, static_ratio=1.2)
    assert judder.static(80.0) == pytest.approx(1.2 * judder.kinetic(0.0, 80.0))
    assert judder.static(80.0) > judder.kinetic(0.0, 80.0)         # judder-prone pair


def test_wet_mu_scale_and_wear_scale_the_whole_map():
    base, other = WetMu(T_NOM), WetMu(T_NOM, mu_scale=1.2, wear=0.5)
    k = 1.2 * (1.0 - 0.5 * fr.WET_WEAR_DROP)
    for s, t in ((0.0, 20.0), (30.0, 80.0), (250.0, 120.0)):
        assert other.kinetic(s, t) == pytest.approx(k * base.kinetic(s, t))


def test_mu_model_zero_holds_the_acl_mu_at_its_nominal_value():
    flat = WetMu(T_NOM, mu_scale=0.9, wear=0.5, static_ratio=1.2, table=False)
    k = 0.9 * (1.0 - 0.5 * fr.WET_WEAR_DROP)
    for s, t in ((0.0, 20.0), (30.0, 80.0), (250.0, 140.0)):
        assert flat.kinetic(s, t) == pytest.approx(k)
        assert fr.slip_lookup(flat.row(t), s) == pytest.approx(k)
    assert flat.static(20.0) == pytest.approx(1.2 * k)
    p = _acl_slipping(["oil.temp_C=20", "acl.mu_model=0"], steps=20)
    assert p.mu_ACL_f == pytest.approx(1.0)


def test_dry_mu_is_flat_in_the_working_range_and_fades_when_hot():
    mu = DryMu(100.0)
    for t in (50.0, 100.0, 150.0, 200.0):
        assert mu.factor(t) == 1.0
    assert mu.factor(275.0) == pytest.approx(0.5 * (0.96 + 0.82))
    assert mu.factor(300.0) == pytest.approx(0.82)
    assert mu.factor(1000.0) == mu.factor(fr.DRY_TEMP_C[-1])       # clamped
    assert mu.factor(-40.0) == mu.factor(fr.DRY_TEMP_C[0])
    vals = [mu.factor(t) for t in range(200, 401, 10)]
    assert all(b <= a for a, b in zip(vals, vals[1:]))             # fade: falling above 200
    assert DryMu(100.0, wear=1.0).factor(100.0) == pytest.approx(1.0 - fr.DRY_WEAR_DROP)
    assert interp1((0.0, 1.0), (2.0, 4.0), 0.25) == pytest.approx(2.5)


# ------------------------------------------------------------------ thermal model alone
def test_dry_mu_kept_segment_gives_the_table_lookup_to_the_bit():
    # DryMu.factor keeps the last segment of its table: along a slowly changing
    # temperature, across the grid points, jumps and outside the axis it must give
    # exactly the number of the plain look-up
    mu = DryMu(100.0, mu_scale=1.1, wear=0.3)
    k = mu._k                 # mu_scale (1 - drop wear) / mu_rel(T_nom)
    temps = [20.0 + 0.37 * i for i in range(1200)] + list(fr.DRY_TEMP_C) + [-40.0, 0.0, 500.0, 49.999, 250.0, 120.0]
    temps += temps[::-1]
    for T in temps:
        assert mu.factor(T) == k * interp1(fr.DRY_TEMP_C, fr.DRY_MU_REL, T), T


def test_thermal_heating_by_a_known_power_for_a_known_time():
    dt, P, t_end = 0.001, 2000.0, 10.0
    th = ClutchThermal(ACL_C_J_K, ACL_G_W_K, 80.0, dt)
    for _ in range(int(round(t_end / dt))):
        th.step(P * dt, 80.0)
    tau = ACL_C_J_K / ACL_G_W_K
    assert th.tau == pytest.approx(20.0)
    expect = 80.0 + P / ACL_G_W_K * (1.0 - math.exp(-t_end / tau))
    assert th.T == pytest.approx(expect, rel=1e-9)
    assert th.Q_in == pytest.approx(P * t_end)
    assert th.stored() == pytest.approx(th.Q_in - th.Q_out, rel=1e-9)
    # without cooling it would be P t / C higher: the conductance took some
    assert th.T < 80.0 + P * t_end / ACL_C_J_K


def test_thermal_cools_with_its_time_constant():
    dt = 0.01
    th = ClutchThermal(1500.0, 5.0, 250.0, dt)
    n = int(round(th.tau / dt))
    for _ in range(n):
        th.step(0.0, 20.0)
    assert th.T - 20.0 == pytest.approx((250.0 - 20.0) / math.e, rel=1e-9)
    assert th.Q_out == pytest.approx(1500.0 * (250.0 - th.T))
    with pytest.raises(ValueError):
        ClutchThermal(0.0, 5.0, 20.0, dt)


# ------------------------------------------------------------------ in the plant
def test_heat_booked_to_each_clutch_is_its_slip_loss_and_energy_still_closes():
    p = Plant(VEH, gear=1, v0=0.0)
    ScriptedDrive().run(p, 30.0)
    e = p.energy
    assert e.E_d_CL > 1e3 and e.E_d_ACL > 1e4
    assert p.cl_thermal.Q_in == pytest.approx(e.E_d_CL, rel=1e-12)
    assert p.acl_thermal.Q_in == pytest.approx(e.E_d_ACL, rel=1e-12)
    assert e.closure() < 1e-6
    # the heat is somewhere: stored in the clutch or given to its sink
    for th in (p.cl_thermal, p.acl_thermal):
        assert th.stored() + th.Q_out == pytest.approx(th.Q_in, rel=1e-9)
    assert p.T_ACL_C > p.T_oil and p.T_CL_C > 60.0                 # both warmed by slip


def _acl_slipping(sets, T_req=60.0, steps=200):
    v0 = 2000 * RAD_S / (VEH.tau_V * VEH.driveline.tau_f) * VEH.vehicle.wheel_radius_m
    p = Plant(VEH, gear=4, v0=v0, tolerances=Tolerances(parse_sets(sets)))
    p.cmd.T_ACL_req = T_req
    p.settle_actuators()
    p.advance(steps)
    return p


@pytest.mark.parametrize("oil, f_expect", [(80.0, 1.0), (20.0, 1.04), (120.0, 0.98)])
def test_commanded_torque_against_transmitted_at_another_oil_temperature(oil, f_expect):
    p = _acl_slipping([f"oil.temp_C={oil}"], steps=20)
    s = p.omega_p - VEH.tau_V * p.omega_s
    assert s > 50.0                                     # on the plateau of the table
    nominal = 60.0
    assert p.T_ACL_cap == pytest.approx(nominal, rel=1e-6)   # what the bus reports: nominal
    drag = VEH.acl.drag_Nm_s * s
    # the pack warms a little in 20 ms; the truth is the table at its temperature
    assert p.T_ACL - drag == pytest.approx(nominal * f_expect, rel=0.003)
    assert p.T_ACL - drag == pytest.approx(nominal * p.mu_ACL_f, rel=1e-5)   # (drag: slip of the step)


def test_acl_wear_and_main_clutch_fade_change_the_true_torque():
    new = _acl_slipping([], steps=20)
    worn = _acl_slipping(["acl.wear=1"], steps=20)
    s = new.omega_p - VEH.tau_V * new.omega_s
    drag = VEH.acl.drag_Nm_s * s
    assert worn.T_ACL_cap == new.T_ACL_cap
    assert worn.T_ACL - drag == pytest.approx((new.T_ACL - drag) * (1 - fr.WET_WEAR_DROP), rel=1e-3)
    # main clutch slipping at launch: cool (60 degC) against faded (300 degC)
    out = {}
    for temp in (60.0, 300.0):
        p = Plant(VEH, gear=1, v0=0.0, tolerances=Tolerances({"clutch.temp_C": temp}))
        p.driver.pedal = 0.4
        p.cmd.T_CL_req = 60.0
        p.settle_actuators()
        p.advance(50)
        assert p.cl_state == 1 and p.T_CL_cap == pytest.approx(60.0)
        out[temp] = p.T_CL
    assert out[60.0] == pytest.approx(60.0, rel=1e-9)
    assert out[300.0] == pytest.approx(60.0 * 0.82, rel=0.01)     # heated a little in 50 ms


def test_judder_key_makes_the_locked_acl_hold_more_than_it_slides():
    rigid = with_overrides(VEH, {"driveline.compliance": False})    # no shuffle at break-away
    v0 = 2500 * RAD_S / (VEH.tau_V * VEH.driveline.tau_f) * VEH.vehicle.wheel_radius_m
    held = {}
    for ratio in (1.0, 1.3):
        p = Plant(rigid, gear=5, v0=v0, tolerances=Tolerances({"acl.mu_static_ratio": ratio}))
        p.cmd.tq_req_type, p.cmd.tq_req_value = TQ_EXACT, 80.0
        p.cmd.T_ACL_req = 100.0
        p.settle_actuators()
        for i in range(4000):
            p.cmd.T_ACL_req = 100.0 - 0.02 * i
            p.advance(1)
            if p.acl_state != 2:
                break
        ev = [e for e in p.events if e.kind == "break_away" and e.where == "ACL"]
        held[ratio] = ev[0].value / p.T_ACL_cap                    # static over nominal
        p.advance(1)
        s = p.omega_p - VEH.tau_V * p.omega_s
        slide = (p.T_ACL - VEH.acl.drag_Nm_s * s) / p.T_ACL_cap    # kinetic just after
        if ratio == 1.0:
            assert held[ratio] <= slide * 1.01                     # no drop at break-away
        else:
            assert held[ratio] > slide * 1.2                       # it drops: judder-prone
    assert held[1.3] == pytest.approx(1.3 * held[1.0], rel=0.01)


@pytest.mark.parametrize("item, words", [
    ("acl.wear=2", ["acl.wear", "outside"]),
    ("clutch.wear=-0.1", ["clutch.wear", "outside"]),
    ("acl.mu_static_ratio=x", ["acl.mu_static_ratio", "not a number"]),
    ("clutch.temp_C=900", ["clutch.temp_C", "outside"]),
])
def test_bad_friction_keys_are_one_line(item, words):
    with pytest.raises(ToleranceError) as e:
        parse_sets([item])
    assert "\n" not in str(e.value) and all(w in str(e.value) for w in words)


# ------------------------------------------------------------------ on the bus
def test_the_plant_sends_clutch_temperatures_every_second_and_the_tcu_decodes_them():
    from dbc.codec import Codec
    from plant import scenario as scn
    from plant.restbus import PlantNode
    from tcu.adapter import inputs_from_codec
    from tcu.types import MsgStatus

    node = PlantNode(scn.load("full_acceleration"))
    rx = Codec()
    seen = []
    for k in range(301):                                      # 3 s without a TCU: clutch open
        for msg in node.frames(k):
            rx.decode(msg, k * 0.01)
            if msg.arbitration_id == rx.frame_id("GBX_ClutchTemps"):
                seen.append(k)
    assert rx.cycle_time("GBX_ClutchTemps") == 1.0
    assert seen == [0, 100, 200, 300]                          # GenMsgCycleTime 1000 ms
    vals = rx.latest("GBX_ClutchTemps")
    m = node.model
    assert vals["CL_Temp"] == pytest.approx(m.T_CL_C, abs=0.25)
    assert vals["ACL_Temp"] == pytest.approx(m.T_ACL_C, abs=0.25)
    # nothing slips: the main clutch cools from 60 degC toward the air (20 degC), tau 300 s
    assert m.T_CL_C == pytest.approx(20.0 + 40.0 * math.exp(-3.0 / 300.0), abs=1e-6)
    inp = inputs_from_codec(rx, 300 * 0.01)
    assert inp.st_gbx_clutch_temps == MsgStatus.OK
    assert inp.temp_cl == vals["CL_Temp"] and inp.temp_acl == vals["ACL_Temp"]
