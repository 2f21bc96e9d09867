"""Enumerations and the three records of the TCU core: inputs, outputs, state.

The value tables of ``dbc/aclamt.dbc`` (ShiftPhase, FaultCode, Strategy, Gear,
TqReqType ...) come from ``dbc/enums.py``, the one definition the codec uses too;
``tests/tcu/test_tcu_types.py`` and ``tests/can`` check them against the DBC. Units are SI unless a name says otherwise.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

# The DBC's value tables (shift phase, fault code, gear ...): one definition, shared with the codec.
from dbc.enums import (  # noqa: F401
    ClutchState, EngineState, FaultCode, Gear, ShiftPhase, Strategy, TqLimit, TqReqPath, TqReqType,
)


from dbc.protocol import STRATEGY_BY_NAME  # noqa: E402,F401 - re-exported


class SleeveTarget(IntEnum):
    """Per rail: NEUTRAL, LOW (gear 1 or 3, sleeve negative), HIGH (gear 2 or 4, positive)."""
    NEUTRAL = 0
    LOW = 1
    HIGH = 2


class MsgStatus(IntEnum):
    """Status of one received message as the TCU core sees it."""
    OK = 0
    TIMEOUT = 1
    E2E = 2


class ShiftKind(IntEnum):
    """Which manoeuvre the shift phases are running (internal, not on the bus)."""
    NONE = 0
    ACL_UP = 1          # torque-assisted upshift (sections 4-6)
    ACL_DOWN = 2        # kick-down power downshift with the ACL (eq. 23, 24)
    CONV_UP = 3         # conventional upshift (AMT / MT strategy)
    CONV_DOWN = 4       # conventional downshift (AMT / MT, and braking downshift)
    REENGAGE = 5        # re-engaging a gear from neutral while rolling


from dbc.protocol import SENSOR_MESSAGES as RX_MESSAGES  # noqa: E402 - what the TCU reads


@dataclass(frozen=True)
class TcuInputs:
    """One cycle of decoded DBC signals, SI units, plus one status per received message."""
    omega_e: float = 0.0            # rad/s engine
    omega_p: float = 0.0            # rad/s primary shaft
    omega_s: float = 0.0            # rad/s secondary shaft
    T_e: float = 0.0                # Nm actual engine torque
    T_driver: float = 0.0           # Nm driver demand before interventions
    T_e_max: float = 250.0          # Nm full-load torque at current speed
    T_e_min: float = -30.0          # Nm motoring torque at current speed (negative)
    pedal: float = 0.0              # 0..1
    x_12: float = 0.0               # m sleeve 1/2 (negative toward 1st)
    x_34: float = 0.0               # m sleeve 3/4 (negative toward 3rd)
    T_ACL_act: float = 0.0          # Nm ACL torque capacity from its pressure
    acl_state: int = 0              # ClutchState
    cl_state: int = 0               # ClutchState of the main clutch
    T_CL_cap: float = 0.0           # Nm main clutch capacity
    v_veh: float = 0.0              # m/s
    a_x: float = 0.0                # m/s^2
    brake_pressure: float = 0.0     # bar
    brake_switch: int = 0           # 0 released, 1 pressed
    engine_state: int = 1           # EngineState
    interv_state: int = 0           # TqReqType the ECU applies now
    idle_speed_target: float = 0.0  # rad/s (ECU_Engine2 IdleSpeedTarget; 0 = unknown)
    T_oil: float = 90.0             # degC gearbox oil (GBX_Speeds GbxOilTemp)
    st_ecu_engine1: int = 0         # MsgStatus
    st_ecu_engine2: int = 0
    st_gbx_speeds: int = 0
    st_gbx_actuators: int = 0
    st_veh_dynamics: int = 0
    st_esp_wheel_speeds: int = int(MsgStatus.TIMEOUT)   # TIMEOUT until received (the adapter sets it); supervision: speed plausibility
    v_wheels: tuple = (0.0, 0.0, 0.0, 0.0)   # m/s FL, FR, RL, RR (ESP_WheelSpeeds)
    temp_acl: float = 80.0          # degC ACL pack (GBX_ClutchTemps ACL_Temp); not used yet
    temp_cl: float = 60.0           # degC main clutch (GBX_ClutchTemps CL_Temp); not used yet
    st_gbx_clutch_temps: int = 0    # received and checked; not used by the strategy yet
    # the engine ECU's state (ECU_Engine1/2; read, not used by the strategy yet)
    interv_path: int = 0            # TqReqPath of the intervention the ECU applies now
    tq_req_pending: int = 0         # 1: a request waits in the ECU's dead time
    tq_limit: int = 0               # TqLimit: what bounds the engine's torque target
    fuel_cut: int = 0               # 1: injection cut by the rev limiter


@dataclass(frozen=True)
class TcuOutputs:
    """The command and status signals of TCU_EngineTorqueReq, TCU_ActuatorReq, TCU_Status."""
    tq_req_type: int = 0            # TqReqType
    tq_req_path: int = 0            # TqReqPath
    tq_req_value: float = 0.0       # Nm
    T_ACL_req: float = 0.0          # Nm ACL capacity request
    T_CL_req: float = 0.0           # Nm main clutch capacity request
    sleeve_target_12: int = 0       # SleeveTarget
    sleeve_target_34: int = 0       # SleeveTarget
    F_shift: float = 0.0            # N
    current_gear: int = 0           # Gear
    target_gear: int = 0            # Gear
    phase: int = 11                 # ShiftPhase
    fault_code: int = 0             # FaultCode
    shift_counter: int = 0          # completed shifts mod 256
    strategy: int = 0               # Strategy in effect
    limp: int = 0                   # 0 normal, 1 limp
    brake_hold_req: int = 0         # 1: ESP, hold the brake pressure at standstill (hill hold)


@dataclass
class TcuState:
    """Everything the controller remembers between cycles (a C struct: scalars only).

    ``step`` never mutates the state it is given; it returns a new one.
    """
    cycle: int = 0                  # cycles since initial_state
    phase: int = ShiftPhase.NEUTRAL
    phase_time: float = 0.0         # s in the current phase
    last_transition: int = -1       # index into core.TRANSITIONS fired this cycle (-1 none)
    kind: int = ShiftKind.NONE
    current_gear: int = 0
    target_gear: int = 0
    from_gear: int = 0
    shift_time: float = 0.0         # s since the shift started
    shift_counter: int = 0
    time_since_shift: float = 1.0e9  # s since the last shift ended (anti-hunting)
    consecutive_aborts: int = 0
    # supervision
    faults_active: int = 0          # bit mask over core fault indices (conditions now)
    faults_latched: int = 0         # bit mask of event faults (timeouts) until cleared
    fault_code: int = 0
    acl_inhibit: bool = False       # ACL found faulty: conventional shifts only
    heal_time: float = 0.0          # s without any active (message) fault
    limp_soft: bool = False         # LIMP entered for live message faults only (may heal rolling)
    plaus_count: int = 0            # cycles of implausible speeds
    tq_dev_time: float = 0.0        # s the engine torque deviates from its request
    ack_miss_time: float = 0.0      # s an EXACT request without the ECU's acknowledgement
    T_e_expected: float = 0.0       # Nm first-order model of the engine's response
    acl_dev_time: float = 0.0       # s the ACL deviates from its request
    T_ACL_expected: float = 0.0     # Nm first-order model of the ACL response
    cl_slip_time: float = 0.0       # s main clutch slipping while it should hold
    # schedule
    pedal_prev: float = 0.0
    pedal_rate: float = 0.0         # 1/s filtered
    kickdown: bool = False
    # shift computations
    T_acl_plateau: float = 0.0      # Nm ACL torque of the trapezoid's flat part
    T_acl_ho: float = 0.0           # Nm ACL target of the handover
    dw0: float = 0.0                # rad/s omega_p - (omega_p)_next at sync start
    sync_time: float = 0.0          # s since sync start
    T_sync_plan: float = 0.15       # s planned synchronisation time (tcu.planning, eq. 24)
    # adaptation (tcu.adaptation): learned ACL gain correction per oil point, the SYNC record
    ad_c0: float = 1.0              # at adaptation.oil_points_C[0] (cold)
    ad_c1: float = 1.0              # ... [1] (warm)
    ad_c2: float = 1.0              # ... [2] (hot)
    ad_n: int = 0
    ad_t: float = 0.0
    ad_Te: float = 0.0
    ad_Tact: float = 0.0
    ad_wp0: float = 0.0
    ad_wp1: float = 0.0
    ad_shifts: int = 0              # shifts that moved the correction
    ad_rejects: int = 0             # implausible measurements ignored
    ad_fault: bool = False          # a learned value was outside its bounds: back to the map
    # the ACL kiss point (tcu.adaptation): learned offset, two SYNC points of the fit
    ad_kiss: float = 0.0            # Nm of nominal torque the pack starts to carry late
    ad_kA0: float = 0.0             # Nm mean ACL_TqActual of a SYNC point (0: empty)
    ad_kY0: float = 0.0             # Nm its true torque (eq. 18) over the map's gain
    ad_kA1: float = 0.0
    ad_kY1: float = 0.0
    # the main clutch touch point (tcu.adaptation): learned offset, the creep record
    ad_touch: float = 0.0           # Nm of capacity the clutch starts to transmit late
    ad_touch_meas: float = 0.0      # Nm the last window's measured offset
    ad_touch_n: int = 0             # windows that gave a touch point measurement
    ad_tn: int = 0
    ad_tt: float = 0.0
    ad_tTe: float = 0.0
    ad_tcap: float = 0.0
    ad_twe0: float = 0.0
    ad_twe1: float = 0.0
    ad_tcap_prev: float = 0.0
    acl_gain: float = 1.0           # ACL gain in effect this cycle (map x correction)
    sync_count: int = 0             # consecutive cycles with |dw| under the threshold
    sync_dw_prev: float = 0.0       # rad/s, the last SYNC cycle's slip (its rate: tcu.core.o_sync)
    lock_count: int = 0             # consecutive cycles with clutch slip under threshold
    pid_i: float = 0.0              # Nm PID integrator
    pid_e_prev: float = 0.0         # rad/s previous error
    pid_d: float = 0.0              # Nm filtered derivative term
    sync_Te0: float = 0.0           # Nm actual engine torque at the SYNC entry
    sync_step: float = 0.0          # Nm first SYNC request minus sync_Te0 (the step whose answer times the engine)
    sync_t0: float = -1.0           # s SYNC time the engine answered (the reference ramp starts); -1 not yet
    sync_L: float = 0.0             # s the engine's dead time last measured (Smith predictor), kept across shifts
    sync_acl_trim: float = 0.0      # Nm the ACL plateau lowered (raised: < 0) while the engine is at its limit in SYNC
    sync_u_lp: float = 0.0          # Nm the PID output's mean over 4 dead times (Smith predictor)
    sync_smith: float = 0.0         # Nm s PID output still on its way through the dead time (Smith predictor)
    sync_d: float = 0.0             # Nm the ACL torque the primary shaft shows (eq. 18 backwards) minus the TCU's own (observer)
    sync_wp_prev: float = -1.0      # rad/s, Nm, Nm: the last SYNC cycle's omega_p (-1: none yet), T_e and T_ACL (the observer)
    sync_Te_prev: float = 0.0
    sync_Tacl_prev: float = 0.0
    sync_hold: float = 0.0          # s the SYNC reference waited for a shaft lagging it by more than sync.lag_rpm
    sync_wp0: float = 0.0           # rad/s omega_p at the SYNC entry (the reference re-anchored on the shaft when the engine answers)
    spark_auth: float = -1.0        # Nm the fast path's cut below the driver's torque where ECU_Engine2 showed TqLimit SPARK_AUTHORITY (-1: not seen)
    traj_T0: float = 0.0            # Nm engine torque at the start of a torque trajectory (handover, release)
    traj_acl0: float = 0.0          # Nm ACL torque at the start of the release
    traj_T1: float = 0.0            # Nm engine torque planned for the end of the handover
    traj_time: float = 0.0          # s duration of the jerk-limited trajectory of the phase
    traj_lead: float = 0.0          # s the engine's request leads its trajectory by (its dead time, fixed at the phase entry)
    traj_L: float = 0.0             # s the engine's dead time timed on the handover's first torque step, kept across shifts
    ho_Te0: float = 0.0             # Nm actual engine torque at the handover's entry
    ho_step: float = 0.0            # Nm the handover's first request minus ho_Te0 (the step whose answer times the engine)
    ho_t0: float = -1.0             # s handover time the engine answered that step; -1 not yet
    tc_active: bool = False         # wheel-slip control limits the engine torque (tcu.wheelslip)
    tc_T: float = 0.0               # Nm its limit
    tc_e: float = 0.0               # m/s its last slip error
    slip_dv: float = 0.0            # m/s driven minus reference axle speed, last cycle
    slip_rate_f: float = 0.0        # m/s^2 its rate, low-passed like a_x (upshift.ax_filter)
    tc_regrip: bool = False         # a shift waits for the driven wheels to regrip
    traj_jerk: float = 0.0          # m/s^3 jerk of this shift's trajectories (0: comfort.jerk_max)
    a_x_f: float = 0.0              # m/s^2 low-passed vehicle acceleration (upshift.ax_filter)
    wp_prev: float = -1.0           # rad/s primary shaft speed a cycle before (-1: none yet)
    wdot_pm_f: float = 0.0          # rad/s^2 the primary shaft's own acceleration, low-passed (upshift.ax_filter)
    # anti-jerk (tcu.antijerk): its filter memory, the time since the last engagement, its output
    aj_x1: float = 0.0              # rad/s twist-rate error into the band-pass, a cycle before
    aj_x2: float = 0.0              # ... two cycles before
    aj_y1: float = 0.0              # rad/s band-pass output a cycle before
    aj_y2: float = 0.0              # ... two cycles before
    aj_on: bool = False             # the memory holds a sample of the gear aj_gear
    aj_gear: int = 0
    aj_since: float = 1.0e9         # s since the last engagement (shift end, launch lock-up)
    aj_T: float = 0.0               # Nm the correction of this cycle (0 when inactive)
    aj_u1: float = 0.0              # Nm the correction sent a cycle before (in flight: Smith predictor)
    aj_u2: float = 0.0              # ... two cycles before
    aj_u3: float = 0.0
    aj_u4: float = 0.0
    aj_u5: float = 0.0
    aj_u6: float = 0.0
    aj_u7: float = 0.0
    aj_u8: float = 0.0              # ... antijerk.N_FLIGHT cycles before
    exiting: bool = False           # MOTORING_ASSIST: ramping the ACL back down
    # launch and hill hold (tcu.launch)
    launch_T0: float = 0.0          # Nm clutch torque when the launch began (the floor's start)
    cl_traj: float = 0.0            # Nm launch clutch trajectory (before its lead and the touch point)
    cl_rate: float = 0.0            # Nm/s its slope, low-passed (launch.cl_rate_filter)
    lt_on: bool = False             # the launch clutch is capped to what the tyres carry (tcu.launch)
    lt_cap: float = 0.0             # Nm that cap
    lt_e: float = 0.0               # m/s the slip error it saw last
    lt_T_spin: float = 0.0          # Nm the clutch torque at which the wheels began to spin
    hold_req: bool = False          # hill hold requested from the ESP (TCU_Status.BrakeHoldReq)
    hold_time: float = 0.0          # s at standstill without brake while the hold is requested
    # braking and coasting downshifts (tcu.downshift)
    coast_down: bool = False        # the conventional downshift running is a braking / coasting one
    select_wait: float = 0.0        # s in CREEP not selecting 1st (rolling over schedule.gear1_max_kph)
    # memory of the previous outputs (ramps start from them)
    prev_T_ACL_req: float = 0.0
    acl_ramp: float = 0.0           # Nm ACL trapezoid value before the lead (ramps start here)
    prev_T_CL_req: float = 0.0
    prev_tq_type: int = 0
    prev_tq_value: float = 0.0
    prev_tq_path: int = 0           # TqReqPath of the last request (the supervision's expected response)
    prev_tq_limit: float = 0.0      # Nm the value of the last ramp (for ramps across NONE)
    guard_count: int = 0            # outputs the invariant guard had to correct (should stay 0)

    @property
    def ad_corr(self) -> tuple[float, float, float]:
        """The learned ACL gain corrections at the three oil points."""
        return (self.ad_c0, self.ad_c1, self.ad_c2)

    @ad_corr.setter
    def ad_corr(self, v) -> None:
        self.ad_c0, self.ad_c1, self.ad_c2 = (float(x) for x in v)

    def copy(self) -> "TcuState":
        # a shallow copy of scalars; dataclasses.replace costs 8 us a cycle, this 0.7 us
        new = object.__new__(TcuState)
        new.__dict__.update(self.__dict__)
        return new
