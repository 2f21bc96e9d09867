"""Synthetic inputs and states for driving tcu.core.step without a bus or a plant."""
from __future__ import annotations

import math
from dataclasses import replace

from tcu import core
from tcu.types import ClutchState as CS, EngineState, MsgStatus, ShiftKind as K, TcuInputs, TcuState
from tcu.types import TqReqType

RPM = math.pi / 30.0
MM = 1.0e-3
SLEEVE_X = {0: (0.0, 0.0), 1: (-8.0, 0.0), 2: (8.0, 0.0), 3: (0.0, -8.0), 4: (0.0, 8.0), 5: (0.0, 0.0)}


def covers(*ids: str):
    """Mark a test as the one that drives these transition-table rows."""
    def deco(fn):
        fn.covers = tuple(ids) + tuple(getattr(fn, "covers", ()))
        return fn
    return deco


def row_index(row_id: str) -> int:
    for i, t in enumerate(core.TRANSITIONS):
        if t.id == row_id:
            return i
    raise KeyError(row_id)


def driving(cal, gear: int = 2, rpm: float = 2500.0, pedal: float = 0.5, **kw) -> TcuInputs:
    """Consistent inputs: rolling in `gear` at engine speed `rpm`, clutch locked,
    every message OK; keyword arguments override fields."""
    tau = cal.tau(gear) if 1 <= gear <= 5 else cal.tau(2)
    w_e = rpm * RPM
    w_s = w_e / tau
    v = w_s * cal.vehicle.wheel_radius / cal.vehicle.final_ratio
    x12, x34 = SLEEVE_X[gear]
    T_drv = 250.0 * pedal
    base = dict(omega_e=w_e, omega_p=w_e, omega_s=w_s, T_e=T_drv, T_driver=T_drv,
                T_e_max=250.0, T_e_min=-30.0, pedal=pedal, x_12=x12 * MM, x_34=x34 * MM,
                T_ACL_act=cal.acl.T_lock if gear == 5 else 0.0,
                acl_state=CS.LOCKED if gear == 5 else CS.OPEN, cl_state=CS.LOCKED,
                T_CL_cap=cal.clutch.T_full, v_veh=v, a_x=0.0, engine_state=EngineState.RUNNING,
                interv_state=TqReqType.EXACT)   # a cooperative ECU: it acknowledges EXACT
    base.update(kw)
    return TcuInputs(**base)


def standstill(cal, gear: int = 1, **kw) -> TcuInputs:
    x12, x34 = SLEEVE_X[gear]
    base = dict(omega_e=800 * RPM, omega_p=0.0, omega_s=0.0, T_e=15.0, T_driver=15.0,
                pedal=0.0, x_12=x12 * MM, x_34=x34 * MM, cl_state=CS.OPEN, T_CL_cap=0.0,
                v_veh=0.0, engine_state=EngineState.IDLE_CONTROL, brake_pressure=10.0,
                brake_switch=1, interv_state=TqReqType.EXACT)
    base.update(kw)
    return TcuInputs(**base)


def state(phase: int, **kw) -> TcuState:
    """A state in `phase`, long after power-up (startup grace over, shift interval over)."""
    base = dict(phase=phase, cycle=1000, time_since_shift=100.0)
    base.update(kw)
    return TcuState(**base)


def shifting(phase: int, kind: int = K.ACL_UP, frm: int = 1, to: int = 2, **kw) -> TcuState:
    base = dict(kind=kind, from_gear=frm, target_gear=to, current_gear=frm, T_acl_plateau=150.0)
    base.update(kw)
    return state(phase, **base)


def step(inp, s, cal):
    return core.step(inp, s, cal)


def fired(s) -> str | None:
    return None if s.last_transition < 0 else core.TRANSITIONS[s.last_transition].id


ALL_OK = dict(st_ecu_engine1=MsgStatus.OK, st_ecu_engine2=MsgStatus.OK, st_gbx_speeds=MsgStatus.OK,
              st_gbx_actuators=MsgStatus.OK, st_veh_dynamics=MsgStatus.OK)


def with_status(inp: TcuInputs, **st) -> TcuInputs:
    return replace(inp, **st)
