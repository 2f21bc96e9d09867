"""Property test: arbitrary command sequences keep the hybrid model consistent."""
import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plant.model import Plant
from plant.params import load_vehicle

VEH = load_vehicle()
TAU = VEH.driveline.tau

segment = st.fixed_dictionaries({
    "pedal": st.floats(0.0, 1.0),
    "brake": st.sampled_from([0.0, 0.0, 10.0, 40.0]),
    "T_CL": st.sampled_from([0.0, 30.0, 120.0, 380.0]),
    "T_ACL": st.sampled_from([0.0, 0.0, 40.0, 150.0, 300.0]),
    "s12": st.integers(0, 2),
    "s34": st.integers(0, 2),
    "F": st.sampled_from([0.0, 300.0, 1000.0, 2500.0]),
    "tq_type": st.integers(0, 3),
    "tq_path": st.integers(0, 1),
    "tq_val": st.floats(-50.0, 300.0),
    "steps": st.integers(1, 400),
})


@settings(max_examples=60, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(start=st.sampled_from([(1, 0.0), (2, 12.0), (4, 30.0), (0, 10.0), (5, 35.0)]),
       segments=st.lists(segment, min_size=1, max_size=8))
def test_random_commands_keep_the_model_consistent(start, segments):
    gear, v0 = start
    p = Plant(VEH, gear=gear, v0=v0)
    for s in segments:
        p.driver.pedal, p.driver.brake_pressure = s["pedal"], s["brake"]
        c = p.cmd
        c.T_CL_req, c.T_ACL_req = s["T_CL"], s["T_ACL"]
        c.sleeve_target_12, c.sleeve_target_34, c.F_shift = s["s12"], s["s34"], s["F"]
        c.tq_req_type, c.tq_req_path, c.tq_req_value = s["tq_type"], s["tq_path"], s["tq_val"]
        p.advance(s["steps"])
        for x in (p.omega_e, p.omega_p, p.omega_s, p.v_veh, p.T_e, p.T_ACL, p.T_CL, p.T_oil):
            assert math.isfinite(x)
        if p.engine_state != 4:                   # a running engine never goes below stall speed
            assert p.omega_e >= VEH.engine.stall_rpm * math.pi / 30.0
        # kinematic constraints of the hybrid state
        if p.cl_state == 2:
            assert p.omega_e == p.omega_p
        if p.gear_engaged in (1, 2, 3, 4):
            assert math.isclose(p.omega_p, TAU[p.gear_engaged - 1] * p.omega_s, rel_tol=1e-9, abs_tol=1e-9)
        if p.acl_state == 2:
            assert math.isclose(p.omega_p, TAU[4] * p.omega_s, rel_tol=1e-9, abs_tol=1e-9)
        # a locked clutch never carries more than its static capacity
        if p.cl_state == 2:
            assert abs(p.T_CL) <= p.T_CL_cap * VEH.clutch.static_factor + 1e-6
        # one rail out of neutral at a time; the sleeve within its travel
        x_eng = VEH.synchroniser.x_engaged_mm * 1e-3
        assert abs(p.x_12) <= x_eng + 1e-12 and abs(p.x_34) <= x_eng + 1e-12
        assert not (abs(p.x_12) > VEH.synchroniser.x_blocker_mm * 1e-3 and abs(p.x_34) > VEH.synchroniser.x_blocker_mm * 1e-3)
    # every event's loss is booked: the balance closes to rounding, and no friction
    # element, brake or damper ever gives energy back (once 0.506 % in a tie-up)
    e = p.energy
    for name in ("E_d_CL", "E_d_ACL", "E_d_syn", "E_brake", "E_rolling", "E_damping"):
        assert getattr(e, name) >= -1e-9, name
    assert e.closure() < 1e-6
