"""Invariants over random driving in closed loop with the plant model: random pedal and
brake profiles, strategy, plant faults and bus faults (message statuses forced to
TIMEOUT / E2E for a while). Every output is checked; without faults the invariant
guard must never have had to step in. Skipped without the plant package."""
from __future__ import annotations

from dataclasses import replace

from hypothesis import HealthCheck, example, given, settings, strategies as st

from tcu import core
from tcu.types import MsgStatus, ShiftPhase as P
from test_tcu_closed_loop import _inputs
from test_tcu_invariants import CAL, violations

from plant import model  # noqa: E402
from plant import params  # noqa: E402

VEHICLE = params.load_vehicle(None)
PLANT_FAULTS = [None, "sleeve_stuck_12", "sleeve_stuck_34", "synchro_worn_12", "engine_ignores_intervention",
                "acl_no_pressure", "acl_pressure_stuck", "cl_actuator_stuck", "engine_stall"]
STATUS_FIELDS = ["st_ecu_engine1", "st_ecu_engine2", "st_gbx_speeds", "st_gbx_actuators", "st_veh_dynamics"]
CLOSED = settings(max_examples=100, deadline=None, derandomize=True, database=None,
                  suppress_health_check=[HealthCheck.too_slow])


@st.composite
def scenario(draw):
    n = draw(st.integers(2, 5))
    knots = sorted(draw(st.lists(st.floats(0.0, 5.0), min_size=n, max_size=n)))
    pedals = draw(st.lists(st.floats(0.0, 1.0), min_size=n, max_size=n))
    brakes = draw(st.lists(st.sampled_from([0.0, 0.0, 0.0, 5.0, 20.0]), min_size=n, max_size=n))
    return dict(
        strategy=draw(st.sampled_from(["acl", "acl", "amt", "mt"])),
        gear=draw(st.sampled_from([1, 1, 2, 3, 4])),
        v0=draw(st.sampled_from([0.0, 8.0, 15.0, 25.0])),
        profile=list(zip(knots, pedals, brakes)),
        plant_fault=draw(st.sampled_from(PLANT_FAULTS)),
        fault_t=draw(st.floats(0.5, 4.0)),
        bus_fault=draw(st.sampled_from([None] * 3 + STATUS_FIELDS)),
        bus_status=draw(st.sampled_from([MsgStatus.TIMEOUT, MsgStatus.E2E])),
        bus_t=draw(st.floats(0.5, 4.0)), bus_len=draw(st.floats(0.02, 1.0)))


def at(profile, t):
    ped, br = profile[0][1], profile[0][2]
    for k, p, b in profile:
        if t >= k:
            ped, br = p, b
    return ped, br


# found by the soak: a part-load 2->3 after a tip-out whose shaft crossed the target at
# 17 rpm a cycle (18, 1, -16 rpm counted as synchronous, ENGAGE at -33 rpm: the guard
# refused the sleeve); the SYNC now judges the slip a cycle ahead too (tcu.core.o_sync)
CROSSING = {"strategy": "acl", "gear": 1, "v0": 0.0, "profile": [(0.0, 0.8125, 0.0), (3.3125, 0.125, 0.0)],
            "plant_fault": None, "fault_t": 1.0, "bus_fault": None, "bus_status": MsgStatus.TIMEOUT,
            "bus_t": 1.0, "bus_len": 1.0}


@CLOSED
@given(sc=scenario())
@example(sc=CROSSING)
def test_invariants_in_closed_loop_with_faults(sc):
    cal = CAL[sc["strategy"]]
    v0 = sc["v0"] if sc["gear"] > 1 or sc["v0"] < 10 else 0.0
    p = model.Plant(VEHICLE, dt=0.001, gear=sc["gear"], v0=v0)
    s = core.initial_state(cal)
    faulty = sc["plant_fault"] is not None or sc["bus_fault"] is not None
    for k in range(500):
        t = k * cal.cycle_time
        p.driver.pedal, p.driver.brake_pressure = at(sc["profile"], t)
        if sc["plant_fault"] and abs(t - round(sc["fault_t"], 2)) < 1e-9:
            p.inject_fault(sc["plant_fault"])
        p.advance(10)
        inp = _inputs(p)
        if sc["bus_fault"] and sc["bus_t"] <= t < sc["bus_t"] + sc["bus_len"]:
            inp = replace(inp, **{sc["bus_fault"]: sc["bus_status"]})
        prev = s.prev_T_ACL_req
        out, s = core.step(inp, s, cal)
        bad = violations(inp, out, prev, cal)
        assert not bad, f"t={t:.2f} {P(out.phase).name}: {bad}"
        c = p.cmd
        c.tq_req_type, c.tq_req_path, c.tq_req_value = out.tq_req_type, out.tq_req_path, out.tq_req_value
        c.T_ACL_req, c.T_CL_req = out.T_ACL_req, out.T_CL_req
        c.sleeve_target_12, c.sleeve_target_34, c.F_shift = out.sleeve_target_12, out.sleeve_target_34, out.F_shift
    if not faulty:
        assert s.guard_count == 0
        assert not [e for e in p.events if e.kind in ("clash", "stall")]
