"""Regression tests for what tools/fuzz.py found.

LIMP entered during a launch (a message fault while the clutch slips at walking pace)
used to command the main clutch fully closed at once because the *engine* was over
``launch.open_rpm``: the clutch slammed shut at ~1 km/h, dragged the engine down to
~700 rpm (a stall with a lower launch speed), opened, closed again. And with the
engine message faulty it judged by the last primary speed even when GBX_Speeds was
faulty too (a stale or forged value). Now LIMP closes a clutch that is not closed yet
only when the engine and the primary shaft are both known (from OK messages) to be
over ``launch.open_rpm``; a clutch already closed stays closed while the engine is
fast enough, as before.
"""
from __future__ import annotations

import math

from plant import scenario as scn
from plant.restbus import PlantNode
from tcu import core
from tcu.calibration import load_calibration
from tcu.node import TcuNode
from tcu.types import (ClutchState as CS, EngineState, MsgStatus, ShiftPhase as P, TcuInputs,
                       TcuState)

RPM = math.pi / 30.0
MM = 1.0e-3
CAL = load_calibration()


def _in_first(v: float, rpm_e: float, **kw) -> TcuInputs:
    """Rolling at v [m/s] in 1st, the engine at rpm_e, the clutch slipping."""
    veh = CAL.vehicle
    w_s = v / veh.wheel_radius * veh.final_ratio
    base = dict(omega_e=rpm_e * RPM, omega_p=w_s * CAL.tau(1), omega_s=w_s, T_e=150.0,
                T_driver=150.0, T_e_max=250.0, T_e_min=-30.0, pedal=1.0, x_12=-8.0 * MM,
                cl_state=CS.SLIPPING, T_CL_cap=50.0, v_veh=v, engine_state=EngineState.RUNNING)
    base.update(kw)
    return TcuInputs(**base)


def _limp(**kw) -> TcuState:
    base = dict(phase=P.LIMP, cycle=1000, time_since_shift=100.0, current_gear=1)
    base.update(kw)
    return TcuState(**base)


def test_limp_in_a_launch_does_not_slam_the_clutch_shut():
    out, _ = core.step(_in_first(0.3, 2000.0), _limp(prev_T_CL_req=60.0), CAL)
    assert out.phase == P.LIMP
    assert out.T_CL_req == 0.0                       # was clutch.T_full: engine dragged to 0.3 m/s
    assert out.sleeve_target_12 != 0                 # the gear is held


def test_limp_does_not_judge_by_speeds_of_faulty_messages():
    # ECU_Engine1 and GBX_Speeds faulty with fast last values; the vehicle crawls
    inp = _in_first(0.3, 3000.0, omega_p=3000.0 * RPM, st_ecu_engine1=MsgStatus.E2E,
                    st_gbx_speeds=MsgStatus.E2E)
    out, _ = core.step(inp, _limp(), CAL)
    assert out.T_CL_req == 0.0                       # was T_full, from the stale primary speed
    # no speed known at all: a clutch that is open stays open
    out, _ = core.step(_in_first(0.3, 3000.0, st_ecu_engine1=MsgStatus.E2E,
                                 st_gbx_speeds=MsgStatus.TIMEOUT, st_veh_dynamics=MsgStatus.TIMEOUT),
                       _limp(), CAL)
    assert out.T_CL_req == 0.0


def test_limp_still_holds_a_closed_clutch_and_closes_it_when_fast():
    veh = CAL.vehicle
    rpm = 2500.0
    v = rpm * RPM / CAL.tau(3) * veh.wheel_radius / veh.final_ratio
    w_s = rpm * RPM / CAL.tau(3)
    inp = TcuInputs(omega_e=rpm * RPM, omega_p=rpm * RPM, omega_s=w_s, T_e=100.0, T_driver=100.0,
                    pedal=0.4, x_34=-8.0 * MM, cl_state=CS.LOCKED, T_CL_cap=CAL.clutch.T_full,
                    v_veh=v, engine_state=EngineState.RUNNING)
    for prev in (CAL.clutch.T_full, 0.0):            # closed and held, or open and fast enough
        out, _ = core.step(inp, _limp(current_gear=3, prev_T_CL_req=prev), CAL)
        assert out.T_CL_req == CAL.clutch.T_full, prev
    # closed, the engine slowing under open_rpm: the stall guard opens it, as before
    slow = TcuInputs(**{**inp.__dict__, "omega_e": 800 * RPM, "omega_p": 800 * RPM,
                        "omega_s": 800 * RPM / CAL.tau(3),
                        "v_veh": 800 * RPM / CAL.tau(3) * veh.wheel_radius / veh.final_ratio})
    out, _ = core.step(slow, _limp(current_gear=3, prev_T_CL_req=CAL.clutch.T_full), CAL)
    assert out.T_CL_req == 0.0


def test_closed_loop_limp_during_launch_keeps_the_engine_alive():
    """Full throttle from standstill with GBX_Speeds corrupted (CRC) for 0.3 s from
    0.9 s, in the launch: LIMP. The clutch must not close at walking pace: the engine
    stays over launch.open_rpm and never stalls (before the fix it fell to ~720 rpm
    with the clutch slammed shut at 0.2 m/s)."""
    sc = scn.from_dict({
        "name": "limp_in_launch", "duration_s": 4.0, "strategy": "acl",
        "initial": {"speed_kph": 0.0, "gear": 1},
        "driver": {"pedal_pct": [[0.0, 0.0], [0.5, 0.0], [0.8, 100.0]]},
        "faults": [{"kind": "crc", "message": "GBX_Speeds", "t_start_s": 0.9, "duration_s": 0.3}],
    }, source="test_fuzz_findings")
    plant, tcu = PlantNode(sc), TcuNode(strategy="acl")
    limp, min_rpm, slammed = 0, math.inf, 0
    for k in range(sc.n_cycles + 1):
        now = k * 0.01
        for m in plant.frames(k):
            tcu.receive(m, now)
        for f in tcu.step(now, k):
            plant.receive(f, now)
        m = plant.model
        if tcu.outputs.phase == P.LIMP:
            limp += 1
            min_rpm = min(min_rpm, m.omega_e / RPM)
            if tcu.outputs.T_CL_req >= CAL.clutch.T_full and m.omega_p / RPM < CAL.launch.open_rpm:
                slammed += 1
    assert limp > 10                                 # the fault did put the TCU in LIMP
    assert slammed == 0
    assert min_rpm > CAL.launch.open_rpm
    assert not [e for e in plant.model.events if e.kind == "stall"]
