"""The TCU calibration: one TOML file holds every tunable of the controller.

``load_calibration(path=None, overrides=None)`` reads ``tcu/data/calibration.toml``
(or ``path``), applies ``overrides`` (``{"strategy": "amt"}``, ``{"sync.kp": 2.0}`` or
nested ``{"sync": {"kp": 2.0}}``), checks every key against ``SCHEMA`` and returns a
frozen ``Calibration``. A missing, unknown, mistyped or out-of-range key raises
``CalibrationError`` naming the key and the reason. The controller itself holds no
calibration literal: everything it tunes comes from here.

The ``vehicle`` and ``engine`` sections are the TCU's own model of the car (gear
ratios, inertias, torque limits); they are not read from the plant package.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, make_dataclass, replace
from pathlib import Path
from typing import Any, Mapping

from tcu.types import STRATEGY_BY_NAME

DEFAULT_PATH = Path(__file__).with_name("data") / "calibration.toml"


class CalibrationError(ValueError):
    """A calibration key is missing, unknown, of the wrong type or out of range."""

    def __init__(self, key: str, reason: str):
        super().__init__(f"calibration key '{key}': {reason}")
        self.key = key
        self.reason = reason


# (kind, low, high, unit / meaning). kind: "float", "int", "bool", "str:<a>|<b>", "floats:<n>"
# ("floats:*" any length >= 2). Bounds are inclusive.
SCHEMA: dict[str, dict[str, tuple]] = {
    "": {
        "strategy": ("str:acl|amt|mt", None, None, "shift strategy: ACL-AMT, conventional AMT, MT driver emulation"),
        "cycle_time": ("float", 0.001, 0.1, "s, fixed controller period"),
    },
    "vehicle": {
        "gear_ratios": ("floats:5", 0.3, 8.0, "tau_I..tau_V (5th = ACL path)"),
        "final_ratio": ("float", 1.0, 10.0, "tau_f, final drive ratio (secondary shaft to wheels)"),
        "wheel_radius": ("float", 0.1, 1.0, "m, R, rolling radius of the driven wheels"),
        "J_e": ("float", 0.01, 2.0, "kg m^2 engine + flywheel"),
        "J_p": ("float", 0.0001, 0.5, "kg m^2 primary shaft side"),
        "mass": ("float", 300.0, 5000.0, "kg, m, vehicle mass with the wheels' inertia referred to the road "
                 "(the ACL's push on the car while it fills the gap, eq. 22)"),
    },
    "engine": {
        "T_max": ("float", 10.0, 1000.0, "Nm, never request more (also when ECU limits are not valid)"),
        "T_min": ("float", -500.0, 0.0, "Nm, never request less"),
        "idle_rpm": ("float", 300.0, 2000.0, "rpm, idle speed used when the ECU sends none"),
        "max_rpm": ("float", 3000.0, 12000.0, "rpm, above this a speed reading is implausible"),
        "response_time": ("float", 0.005, 1.0, "s, first-order model of the torque response (supervision)"),
        "response_time_fast": ("float", 0.001, 1.0, "s, the same on the fast (spark) path: a shift's requests"),
        "full_load_rpm": ("floats:*", 0.0, 12000.0, "rpm, breakpoints of the TCU's full-load curve (kick-down)"),
        "full_load_Nm": ("floats:*", 0.0, 1000.0, "Nm, full-load torque at full_load_rpm; scaled online by "
                         "ECU_Engine2 EngineTqMax"),
    },
    "clutch": {
        "T_full": ("float", 50.0, 1000.0, "Nm, main clutch capacity commanded in gear"),
        "open_threshold": ("float", 0.0, 100.0, "Nm, capacity under which the clutch counts as open"),
        "lock_slip_rpm": ("float", 1.0, 500.0, "rpm, slip under which the clutch counts as locked"),
        "lock_cycles": ("int", 1, 100, "cycles of small slip to declare lock-up"),
    },
    "acl": {
        "T_cap": ("float", 10.0, 400.0, "Nm, largest ACL request (capacity)"),
        "T_lock": ("float", 10.0, 400.0, "Nm, ACL capacity commanded as 5th gear (locked)"),
        "release_threshold": ("float", 0.0, 50.0, "Nm, ACL counts as released under this"),
        "lock_slip_rpm": ("float", 1.0, 500.0, "rpm, ACL slip under which it counts as locked"),
        "release_end": ("float", 0.0, 200.0, "Nm, ACL torque under which a release phase may end"),
        "lead_time": ("float", 0.0, 0.5, "s, lead added to ACL ramps (inverts the pressure lag)"),
    },
    "sleeve": {
        "neutral_band_mm": ("float", 0.1, 3.0, "mm, |x| under this is neutral"),
        "blocker_mm": ("float", 0.5, 7.0, "mm, blocker-ring contact"),
        "engaged_mm": ("float", 1.0, 12.0, "mm, |x| over this is engaged"),
        "moved_mm": ("float", 0.05, 3.0, "mm, travel that proves a sleeve is moving"),
        "F_engage": ("float", 0.0, 2500.0, "N, engagement force, ACL shift (speeds already synchronous)"),
        "F_disengage": ("float", 0.0, 2500.0, "N, force toward neutral"),
        "F_hold": ("float", 0.0, 2500.0, "N, holding force on an engaged gear"),
        "F_max": ("float", 0.0, 2500.0, "N, largest force ever commanded"),
        "engage_dw_max_rpm": ("float", 1.0, 500.0, "rpm, invariant: no engagement above this with the main clutch closed"),
        "synchroniser_dw_max_rpm": ("float", 10.0, 10000.0, "rpm, invariant: no synchroniser engagement above this (clutch open)"),
    },
    "traction": {
        "enabled": ("bool", None, None, "wheel-slip control through the engine torque request (tcu/wheelslip.py)"),
        "driven_axle": ("str:front|rear", None, None, "the driven axle (hil calibrate: the vehicle file's drive)"),
        "slip_target": ("float", 0.0, 0.5, "lambda*, slip ratio the driven wheels may run at (stable side of "
                        "the tyre curve's peak)"),
        "dv0": ("float", 0.0, 5.0, "m/s, slip speed allowed on top of lambda* v_ref (standstill)"),
        "dv_on": ("float", 0.0, 5.0, "m/s, slip error over the target that starts the control"),
        "omega_c": ("float", 0.5, 100.0, "rad/s, crossover of the slip loop (kp = omega_c J_e tau tau_f / R)"),
        "Ti": ("float", 0.01, 10.0, "s, integral time of the slip loop"),
        "T_floor": ("float", -100.0, 500.0, "Nm, the limit never goes below this"),
        "regrip_slip": ("float", 0.0, 0.5, "slip ratio a shift waits for while the control is active"),
        "regrip_dv0": ("float", 0.0, 5.0, "m/s, slip speed on top of regrip_slip v_ref"),
    },
    "launch": {
        "pedal_on": ("float", 0.0, 1.0, "pedal that starts a launch"),
        "pedal_off": ("float", 0.0, 1.0, "pedal under which a launch is given up (creep)"),
        "creep_torque": ("float", 0.0, 200.0, "Nm, clutch capacity while creeping"),
        "creep_ramp": ("float", 1.0, 5000.0, "Nm/s, clutch capacity rate toward creep_torque"),
        "hold_brake_bar": ("float", 0.0, 200.0, "bar, brake over this at standstill: clutch open, no creep"),
        "standstill_speed": ("float", 0.0, 5.0, "m/s, under this the vehicle is at standstill"),
        "creep_speed_max": ("float", 0.1, 10.0, "m/s, over this a rolling car in neutral re-engages a gear"),
        "rpm_target_min": ("float", 500.0, 4000.0, "rpm, engine speed held by the slipping clutch at small pedal"),
        "rpm_target_max": ("float", 500.0, 6000.0, "rpm, ... at full pedal"),
        "cl_ramp": ("float", 10.0, 20000.0, "Nm/s, clutch capacity rate of the lock-up and the stall guard"),
        "t_rev": ("float", 0.02, 5.0, "s, the engine's speed error removed in this time while slipping (tcu/launch.py)"),
        "t_lock": ("float", 0.02, 5.0, "s, the slip removed in this time as the primary comes up: the "
                   "engine's acceleration matched to the primary's before the lock-up"),
        "t_final": ("float", 0.005, 1.0, "s, the lock-up's slip feedback has at most the gain 1 / t_final"),
        "slip_final_rpm": ("float", 0.0, 500.0, "rpm, the last of the slip, closed at lock_slip_rate_rpm"),
        "stick_rpm": ("float", 0.0, 100.0, "rpm, slip counted as stuck when the gearbox does not say LOCKED"),
        "wdot_min": ("float", 1.0, 5000.0, "rad/s^2, the primary acceleration the lock-up plan assumes at least"),
        "lock_rate_share": ("float", 0.1, 1.0, "share of the jerk-limited clutch rate the lock-up plans with "
                            "(t_lock stretched to fit)"),
        "lock_slip_rate_rpm": ("float", 1.0, 5000.0, "rpm/s, closing rate of the slip at the lock-up"),
        "floor_rate": ("float", 0.0, 5000.0, "Nm/s, rise of the no-dead-pedal floor from the creep torque"),
        "floor_rise_Nm": ("float", 0.0, 500.0, "Nm, the floor rises by this much at most"),
        "floor_share": ("float", 0.0, 1.0, "share of the engine torque the floor may take"),
        "stall_rpm": ("float", 100.0, 3000.0, "rpm, under this engine speed the launch clutch opens (stall guard)"),
        "jerk_max": ("float", 1.0, 200.0, "m/s^3, jerk limit of the launch clutch torque (slipping in 1st)"),
        "rev_accel": ("float", 0.0, 2000.0, "rad/s^2, the launch's RAISE request: the clutch torque plus J_e times this"),
        "raise_max_Nm": ("float", 0.0, 1000.0, "Nm, the launch's RAISE request over the driver's demand at most"),
        "cl_lead_time": ("float", 0.0, 0.5, "s, lead of the launch clutch request (about the actuator's lag)"),
        "cl_rate_filter": ("float", 0.0, 0.5, "s, low-pass of the trajectory's slope the lead acts on"),
        "spin_kp": ("float", 0.0, 1000.0, "Nm per m/s: the launch clutch's traction cap, proportional gain on the "
                    "driven wheels' slip error (tcu/launch.py; hil calibrate scales it to the car)"),
        "spin_ki": ("float", 0.0, 10000.0, "Nm/s per m/s: the same, integral gain"),
        "spin_lead": ("float", 0.0, 0.5, "s: the traction cap acts on the slip error predicted this far ahead "
                      "from its rate (about the clutch actuator's lag)"),
        "spin_rate": ("float", 0.0, 100000.0, "Nm/s: the launch clutch falls at most this fast to its traction cap"),
        "spin_recover": ("float", 0.0, 1.0, "-: once the wheels grip again the cap returns at the jerk-limited rate to this share of the torque at which they spun"),
        "raise_time": ("float", 0.0, 5.0, "s, the RAISE request is full this long into the launch, then fades as long"),
        "open_rpm": ("float", 300.0, 3000.0, "rpm, in gear under this engine speed the clutch opens (stall guard)"),
    },
    "hill_hold": {
        "enable": ("bool", None, None, "ask the ESP to hold the brake at standstill (TCU_Status.BrakeHoldReq)"),
        "t_max": ("float", 0.0, 10.0, "s, the request ends this long after the brake was released without pedal"),
    },
    "braking": {
        "unload_tol": ("float", 0.0, 100.0, "Nm, braking/coasting downshift: the engine's drag counts as off the gear within this"),
        "kp_match": ("float", 0.0, 50.0, "Nm/(rad/s), the RAISE's gain bringing the engine to the new gear's speed"),
        "match_rpm": ("float", 1.0, 2000.0, "rpm, the clutch closes once the engine is this close to the primary"),
    },
    "schedule": {
        "pedal_points": ("floats:*", 0.0, 1.0, "pedal breakpoints of the shift lines"),
        "upshift_rpm": ("floats:*", 500.0, 8000.0, "rpm, upshift at engine speed over this (per pedal point)"),
        "downshift_rpm": ("floats:*", 300.0, 8000.0, "rpm, downshift at engine speed under this (per pedal point)"),
        "hysteresis_rpm": ("float", 0.0, 2000.0, "rpm, margin a shift must leave to the opposite line"),
        "min_interval": ("float", 0.0, 10.0, "s, no new shift sooner after the last one"),
        "coast_downshift_rpm": ("floats:5", 300.0, 8000.0, "rpm, coasting (off the pedal, no brake) downshift from "
                                "gear 1..5 under this (1st: unused)"),
        "gear1_max_kph": ("float", 0.0, 100.0, "km/h, off the pedal no downshift into 1st above this (tcu/downshift.py)"),
        "brake_downshift_rpm": ("float", 300.0, 8000.0, "rpm, downshift while braking under this"),
        "kickdown_pedal": ("float", 0.5, 1.0, "pedal over this (rising) is kick-down"),
        "kickdown_rate": ("float", 0.0, 100.0, "1/s, pedal rate that arms kick-down"),
        "kickdown_release": ("float", 0.0, 1.0, "pedal under this ends kick-down"),
        "kickdown_rpm": ("float", 500.0, 8000.0, "rpm, kick-down downshifts while the lower gear stays under this"),
        "kickdown_upshift_rpm": ("float", 500.0, 8000.0, "rpm, upshift line while kick-down is armed "
                                 "(full throttle: near the power peak)"),
        "kickdown_horizon": ("float", 0.5, 20.0, "s, horizon of the predicted speed gain of a kick-down"),
        "kickdown_shift_time": ("float", 0.05, 3.0, "s, expected duration of a power downshift (the gap) "
                                "in the gain prediction"),
        "kickdown_gain_min": ("float", -10.0, 10.0, "m/s, a kick-down predicted to gain less speed over the "
                              "horizon is not made"),
        "kickdown_max_steps": ("int", 1, 3, "largest number of gears one kick-down may skip down"),
        "max_gear": ("int", 1, 5, "highest gear the schedule uses"),
        "tipout_rate": ("float", 0.0, 100.0, "1/s, no upshift while the pedal falls faster (tip-out)"),
        "pedal_rate_filter": ("float", 0.0, 1.0, "s, time constant of the pedal-rate filter"),
    },
    "upshift": {
        "T_acl_min": ("float", 0.0, 400.0, "Nm, ACL plateau lower bound"),
        "T_acl_max": ("float", 0.0, 400.0, "Nm, ACL plateau upper bound (gap-filling torque)"),
        "sync_time": ("float", 0.02, 2.0, "s, target synchronisation time (eq. 24)"),
        "acl_ramp_up": ("float", 10.0, 50000.0, "Nm/s, trapezoid rising edge"),
        "acl_ramp_down": ("float", 10.0, 50000.0, "Nm/s, trapezoid falling edge"),
        "tq_ramp_down": ("float", 10.0, 50000.0, "Nm/s, engine torque limit during handover"),
        "tq_ramp_up": ("float", 10.0, 50000.0, "Nm/s, engine torque back to the driver in release"),
        "handover_tol": ("float", 0.0, 200.0, "Nm, |gear torque| (eq. 9) counted as unloaded"),
        "handover_accel_tol": ("float", 0.0, 5.0, "m/s^2, the step of the car's acceleration the gear's "
                               "release may leave: the gear torque and the ACL's distance from its "
                               "handover torque held to it as well (0: handover_tol alone)"),
        "handover_wait": ("float", 0.0, 0.5, "s past the handover's planned trajectory the finer "
                          "tolerance (handover_accel_tol) holds; then handover_tol alone"),
        "ax_filter": ("float", 0.0, 0.5, "s, low-pass of the measured acceleration in the handover's "
                      "eq. 9 (0 = raw; docs/realtime.md: the sample is up to a cycle old)"),
    },
    "comfort": {
        "pedal_points": ("floats:*", 0.0, 1.0, "pedal breakpoints of jerk_max"),
        "jerk_max": ("floats:*", 1.0, 200.0, "m/s^3, longitudinal jerk the torque trajectories of an ACL shift "
                     "(handover, release and torque recovery, abort) are planned for, per pedal point"),
        "shuffle_hz": ("floats:5", 0.5, 50.0, "Hz, the driveline's first (shuffle) mode with the engine coupled "
                       "through gear 1..5 (half-shaft stiffness against the engine side and the car; hil "
                       "calibrate derives it from the vehicle file)"),
        "corner_time": ("float", 0.0, 0.3, "s, the jerk's rise and fall at either end of a torque trajectory "
                        "(an S-curve: a trapezoid of jerk; 0 = a plain ramp)"),
        "shift_time_max": ("float", 0.1, 5.0, "s, the duration an ACL upshift is planned for: where the "
                           "handover and release steps at jerk_max would not fit (with the planned sync and "
                           "comfort.t_between), both are planned at the higher jerk that fits"),
        "jerk_fit_max": ("floats:*", 1.0, 200.0, "m/s^3 per comfort.pedal_points, the most the jerk may rise "
                         "to fit comfort.shift_time_max (where the two trade, comfort wins under it)"),
        "time_margin": ("float", 0.0, 1.0, "s kept free of comfort.shift_time_max: the handover and the "
                        "release are planned to end that much before it"),
        "acl_dead_time": ("float", 0.0, 0.2, "s, the ACL request's dead time before its pressure lag "
                          "(bus, valve, fill): the trajectory asks for the ACL that much earlier"),
        "t_between": ("float", 0.0, 1.0, "s, disengage, the sync's settling and engage: what an ACL upshift "
                      "takes besides its trajectories and the planned sync time"),
        "handover_lead": ("floats:5", 0.0, 0.3, "s per gear shifted from, a first-order lead of the "
                          "handover's wheel-torque command (the engine's share, q = p + lead p' besides the "
                          "mode's inverse) for a driveline that lags the planned torque (docs/comfort.md; 0: none)"),
        "mode_ff": ("bool", None, None, "add the shuffle mode's inverse to every trajectory (a_cmd = a_ref + "
                    "a_ref''/omega^2 at comfort.shuffle_hz of the coupled gear), so the car's acceleration "
                    "follows the S-curve instead of ringing at its corners"),
    },
    "antijerk": {
        "enable": ("bool", None, None, "active damping of the shuffle through the engine's fast path (tcu/antijerk.py)"),
        "zeta_add": ("floats:5", 0.0, 2.0, "damping ratio added to the shuffle mode in gear 1..5 (the gain: "
                     "K = 2 zeta_add omega J* tau tau_f)"),
        "delay": ("float", 0.0, 0.2, "s, the loop's dead time the twist rate is predicted over (a bus cycle "
                  "plus one or two combustion events)"),
        "band": ("float", 0.1, 2.0, "damping ratio of the band-pass at the gear's mode the twist rate goes "
                 "through (wider: more robust to the mode's frequency, less to noise)"),
        "T_max": ("float", 0.0, 300.0, "Nm, largest correction of the engine torque"),
        "hold_time": ("float", 0.0, 10.0, "s in DRIVE after an engagement (shift end, launch lock-up, "
                      "downshift) the anti-jerk stays active"),
        "deadband": ("float", 0.0, 50.0, "Nm, in DRIVE a cut smaller than this sends no request"),
        "drive_gain": ("float", 0.0, 5.0, "factor on zeta_add in DRIVE after the engagement (no trajectory's "
                       "jerk at stake there; in the handover and the release zeta_add itself)"),
        "traj_phase_max": ("float", 0.0, 3.2, "rad, the mode's phase over the dead time (omega (L + dt/2)) "
                           "up to which the anti-jerk acts on a handover trajectory"),
        "release_phase_max": ("float", 0.0, 3.2, "rad, the same on the release's trajectory (its gain tapered "
                              "beyond a quarter period; tests/tcu/test_tcu_antijerk.py: beyond about 2 rad "
                              "the prediction no longer shortens the settling)"),
    },
    "planning": {
        "engine_margin": ("float", 0.0, 0.5, "share of engine.T_max kept free at either end of the engine's range "
                          "for the synchronisation control (eq. 25, 26) when the ACL plateau is planned"),
        "sync_time_max": ("float", 0.05, 2.0, "s, longest synchronisation the plan may stretch to when the engine "
                          "cannot reach the target time (eq. 24)"),
        "acl_margin": ("float", 0.0, 0.5, "share of the ACL's capacity as the TCU knows it (learned gain x "
                       "(acl.T_cap - kiss offset)) the plateau leaves free: the synchronisation may raise the "
                       "ACL by it when the primary shaft decelerates too slowly"),
    },
    "adaptation": {
        "enable": ("bool", None, None, "learn the ACL gain from each ACL upshift's synchronisation (eq. 18)"),
        "oil_points_C": ("floats:3", -40.0, 200.0, "degC, oil temperatures of the ACL gain map (rising: cold, "
                         "warm, hot)"),
        "acl_gain": ("floats:3", 0.3, 3.0, "ACL torque per nominal torque (from its pressure) at each oil point: "
                     "the calibration's map, the learned correction multiplies it"),
        "gain_min": ("float", 0.1, 1.0, "lowest learned correction accepted (outside: fault, back to 1)"),
        "gain_max": ("float", 1.0, 5.0, "highest learned correction accepted (outside: fault, back to 1)"),
        "rate": ("float", 0.0, 1.0, "largest change of the correction per shift"),
        "weight": ("float", 0.0, 1.0, "share of a shift's measured error taken per shift"),
        "deadband": ("float", 0.0, 0.5, "a measured error under this share moves nothing (the map holds still "
                     "when it is right, against the measurement's own bias)"),
        "plausible": ("float", 0.0, 2.0, "a shift whose measured gain differs from the map's by more than "
                      "this share is ignored (and counted)"),
        "min_torque": ("float", 0.0, 400.0, "Nm, least mean ACL torque in the window that gives a measurement"),
        "min_time": ("float", 0.0, 1.0, "s, least synchronisation window that gives a measurement"),
        "skip_time": ("float", 0.0, 0.5, "s, start of the synchronisation left out (transients)"),
        "kiss_min": ("float", -100.0, 0.0, "Nm, lowest learned ACL kiss offset accepted (outside: fault, back to 0)"),
        "kiss_max": ("float", 0.0, 100.0, "Nm, highest learned ACL kiss offset accepted (outside: fault, back to 0)"),
        "kiss_span": ("float", 5.0, 400.0, "Nm, least spread of the two SYNC points' ACL torques that gives a kiss "
                      "offset fit"),
        "kiss_rate": ("float", 0.0, 100.0, "Nm, largest change of the kiss offset per shift"),
        "kiss_deadband": ("float", 0.0, 50.0, "Nm, a fitted kiss offset this close to the learned one moves nothing"),
        "kiss_plausible": ("float", 0.0, 200.0, "Nm, a fit this far from the learned offset is ignored (and counted)"),
        "touch_min": ("float", -100.0, 0.0, "Nm, lowest learned main clutch touch offset accepted (outside: fault, "
                      "back to 0)"),
        "touch_max": ("float", 0.0, 100.0, "Nm, highest learned touch offset accepted (outside: fault, back to 0)"),
        "touch_rate": ("float", 0.0, 100.0, "Nm, largest change of the touch offset per creep window"),
        "touch_deadband": ("float", 0.0, 50.0, "Nm, a measured touch offset this close to the learned one moves nothing"),
        "touch_plausible": ("float", 0.0, 200.0, "Nm, a measurement this far from the learned offset is ignored "
                            "(and counted)"),
        "touch_slip_rpm": ("float", 0.0, 3000.0, "rpm, least main clutch slip of a creep window (the clutch slips: "
                           "its torque is the engine's, eq. 18 with the engine)"),
        "touch_min_capacity": ("float", 0.0, 400.0, "Nm, least actuator capacity of a creep window"),
        "touch_steady": ("float", 0.0, 50.0, "Nm, largest change of the actuator capacity per cycle in a window"),
        "touch_min_time": ("float", 0.01, 5.0, "s, least creep window that gives a measurement"),
        "touch_max_time": ("float", 0.05, 10.0, "s, a creep window this long gives its measurement and starts anew"),
        "routine_capacity": ("float", 1.0, 200.0, "Nm, capacity the touch point routine holds (brake on, 1st gear)"),
        "routine_ramp": ("float", 1.0, 1000.0, "Nm/s, the routine closes the clutch this slowly"),
        "routine_droop_rpm": ("float", 10.0, 2000.0, "rpm, engine speed droop that ends the routine (stall guard)"),
        "routine_time_max": ("float", 0.5, 60.0, "s, the routine gives up after this"),
    },
    "downshift": {
        "T_acl_min": ("float", 0.0, 400.0, "Nm, power downshift ACL plateau lower bound"),
        "T_acl_max": ("float", 0.0, 400.0, "Nm, ... upper bound"),
        "sync_time": ("float", 0.02, 2.0, "s, target synchronisation time (eq. 24)"),
    },
    "sync": {
        "dw_rpm": ("float", 1.0, 500.0, "rpm, |delta omega| under this counts as synchronous"),
        "cycles": ("int", 1, 100, "cycles |delta omega| must stay under dw_rpm before engagement"),
        "kp": ("float", 0.0, 100.0, "Nm/(rad/s), k_P of eq. 26"),
        "ki": ("float", 0.0, 1000.0, "Nm/(rad s^-1 s), k_I of eq. 26"),
        "kd": ("float", 0.0, 10.0, "Nm s/(rad/s), k_D of eq. 26"),
        "d_filter": ("float", 0.0, 1.0, "s, derivative filter time constant"),
        "i_limit": ("float", 0.0, 500.0, "Nm, anti-windup clamp of the integral term"),
        "out_limit": ("float", 0.0, 1000.0, "Nm, clamp of the PID output"),
        "ff_lead": ("float", 0.0, 0.5, "s, feed-forward ends this early (engine lag)"),
        "dead_time_step": ("float", 0.0, 1000.0, "Nm, a step of the request at the SYNC entry this large "
                           "times the engine's dead time on the bus (ECU_Engine1 actual torque); smaller: none"),
        "acl_trim_time": ("float", 0.001, 10.0, "s, the ACL takes over what the engine cannot give in SYNC "
                          "(request clamped at its limit) at this integral time"),
        "trim_band": ("float", 0.0, 0.5, "share of engine.T_max: the ACL is trimmed only once the engine's actual torque is this close to its ceiling (it has answered)"),
        "lag_rpm": ("float", 1.0, 5000.0, "rpm, the SYNC reference waits while the primary shaft lags it by more "
                    "than this (tcu.core._sync_torque)"),
        "observer_time": ("float", 0.0, 1.0, "s, time constant of the SYNC observer of the ACL torque the primary "
                          "shaft shows (eq. 18 read backwards, tcu.core._sync_observe); 0: off"),
        "dead_time_min": ("float", 0.0, 0.5, "s, a dead time up to this is the loop's own (bus, cycle): "
                          "not compensated"),
        "dead_time_max": ("float", 0.0, 0.5, "s, the longest dead time measured (the reference starts by then)"),
        "reference_ramp": ("bool", None, None, "e from a ramp to (omega_p)_next (true) or the bare eq. 25 (false)"),
        "land_time": ("float", 0.0, 0.5, "s, an ACL upshift's SYNC reference lands on its target with the "
                      "relative deceleration falling linearly to zero over this (tcu.core.sync_profile); "
                      "0: eq. 24's ramp to the end"),
    },
    "motoring": {
        "enable": ("bool", None, None, "ACL-assisted engine braking at tip-out"),
        "T_acl": ("float", 0.0, 400.0, "Nm, ACL torque while motoring"),
        "ramp": ("float", 1.0, 50000.0, "Nm/s, ACL torque rate into and out of the assist"),
        "pedal_max": ("float", 0.0, 1.0, "pedal under which the driver has lifted off"),
        "speed_min": ("float", 0.0, 100.0, "m/s, no assist under this"),
        "gear_min": ("int", 1, 4, "lowest gear with assist"),
        "decel_min": ("float", 0.0, 5.0, "m/s^2, assist only if it adds at least this deceleration (pays for its heat)"),
        "decel_per_kw_min": ("float", 0.0, 10.0, "m/s^2/kW, added deceleration per kW of ACL heat under which the assist does not pay"),
    },
    "amt": {
        "cut_torque": ("float", -500.0, 100.0, "Nm, engine torque limit in the gap (MT: lift-off, clamped to motoring)"),
        "cut_ramp": ("float", 10.0, 1.0e6, "Nm/s, engine torque rate down to cut_torque"),
        "cut_threshold": ("float", -100.0, 200.0, "Nm, engine torque under which the clutch may open"),
        "cl_open_ramp": ("float", 10.0, 1.0e6, "Nm/s, main clutch capacity rate when opening"),
        "F_synchroniser": ("float", 0.0, 2500.0, "N, synchroniser force"),
        "cl_close_start": ("float", 0.0, 500.0, "Nm, capacity jump at the start of closing (kiss point)"),
        "cl_close_ramp": ("float", 10.0, 1.0e6, "Nm/s, main clutch capacity rate when closing, after cl_close_start"),
        "speed_match": ("bool", None, None, "engine speed matched to the primary before closing (EXACT request)"),
        "kp_match": ("float", 0.0, 50.0, "Nm/(rad/s), speed-match gain"),
        "resume_ramp": ("float", 10.0, 1.0e6, "Nm/s, torque back to the driver"),
    },
    "mt": {},  # same keys as amt, filled in below
    "supervision": {
        "t_handover": ("float", 0.01, 10.0, "s, HANDOVER phase timeout (then ABORT, HANDOVER_TIMEOUT)"),
        "t_disengage": ("float", 0.01, 10.0, "s, DISENGAGE phase timeout (SLEEVE_NOT_NEUTRAL)"),
        "t_sleeve_move": ("float", 0.005, 10.0, "s, a commanded sleeve must have moved by then"),
        "t_sync": ("float", 0.01, 10.0, "s, SYNC phase timeout (SYNC_TIMEOUT)"),
        "t_engage": ("float", 0.01, 10.0, "s, ENGAGE phase timeout (SLEEVE_NOT_ENGAGED)"),
        "t_release": ("float", 0.01, 10.0, "s, RELEASE phase timeout (RELEASE_TIMEOUT)"),
        "t_torque_cut": ("float", 0.01, 10.0, "s, TORQUE_CUT phase timeout (AMT/MT)"),
        "t_clutch_open": ("float", 0.01, 10.0, "s, CLUTCH_OPEN phase timeout (AMT/MT)"),
        "t_synchroniser": ("float", 0.01, 10.0, "s, SYNCHRONISER phase timeout (AMT/MT; SYNC_TIMEOUT)"),
        "t_clutch_close": ("float", 0.01, 10.0, "s, CLUTCH_CLOSE phase timeout (AMT/MT)"),
        "t_torque_resume": ("float", 0.01, 10.0, "s, TORQUE_RESUME phase timeout (AMT/MT)"),
        "t_launch": ("float", 0.1, 120.0, "s, LAUNCH longer than this falls back to CREEP"),
        "t_gear_select": ("float", 0.05, 10.0, "s, gear selection in NEUTRAL / CREEP"),
        "t_motoring_exit": ("float", 0.01, 10.0, "s, ACL release after motoring assist"),
        "t_abort": ("float", 0.05, 10.0, "s, an abort not settled by then ends in LIMP"),
        "t_heal": ("float", 0.01, 10.0, "s, all messages OK this long: a limp caused by them alone ends (rolling)"),
        "t_startup": ("float", 0.0, 5.0, "s, after power-up message timeouts do not count yet"),
        "max_aborts": ("int", 1, 100, "consecutive aborted shifts before LIMP"),
        "speed_tol_rpm": ("float", 10.0, 5000.0, "rpm, shaft speeds that disagree by more are implausible"),
        "speed_tol_v": ("float", 0.1, 20.0, "m/s, vehicle speed vs secondary shaft"),
        "plaus_cycles": ("int", 1, 1000, "cycles of disagreement before SPEED_IMPLAUSIBLE"),
        "tq_tol": ("float", 1.0, 500.0, "Nm, engine torque deviation from its expected response"),
        "tq_time": ("float", 0.01, 10.0, "s, ... for this long: TORQUE_INTERVENTION_IGNORED"),
        "ack_time": ("float", 0.01, 10.0, "s, the ECU's TqIntervState not acknowledging an EXACT "
                     "request for this long: TORQUE_INTERVENTION_IGNORED"),
        "acl_tol": ("float", 1.0, 400.0, "Nm, ACL deviation from its expected response"),
        "acl_time": ("float", 0.01, 10.0, "s, ... for this long: ACL_NOT_FOLLOWING"),
        "acl_response_time": ("float", 0.001, 1.0, "s, first-order model of the ACL pressure response"),
        "cl_slip_time": ("float", 0.01, 10.0, "s, main clutch slipping in DRIVE this long: CLUTCH_NOT_FOLLOWING"),
    },
    "dtc": {   # the fault memory (tcu/uds/dtc.py, ISO 14229-1 annex D)
        "fail_step": ("int", 1, 255, "fault detection counter step per failing 10 ms cycle (127: failed)"),
        "pass_step": ("int", 1, 255, "... per passing cycle (-128: passed)"),
        "confirm_cycles": ("int", 1, 255, "failed operation cycles in a row that confirm a DTC with the lamp"),
        "confirm_cycles_no_lamp": ("int", 1, 255, "... a DTC without the warning lamp"),
        "aging_cycles": ("int", 1, 255, "passed operation cycles after which a confirmed DTC is forgotten"),
    },
}
SCHEMA["mt"] = dict(SCHEMA["amt"])


def _unknown(name: str, allowed) -> str:
    """"unknown key (did you mean 'kp'? allowed: ...)" (difflib; this module imports
    nothing of the CAN side, so not canbus.cli's helper)."""
    import difflib
    allowed = [str(a) for a in allowed]
    near = difflib.get_close_matches(name, allowed, n=1, cutoff=0.6)
    return "unknown key (" + (f"did you mean {near[0]!r}? " if near else "") + "allowed: " + ", ".join(allowed) + ")"


def _check(key: str, spec: tuple, value: Any) -> Any:
    kind, lo, hi, _ = spec
    if kind == "bool":
        if not isinstance(value, bool):
            raise CalibrationError(key, f"must be true or false, got {value!r}")
        return value
    if kind.startswith("str:"):
        choices = kind[4:].split("|")
        if not isinstance(value, str) or value not in choices:
            raise CalibrationError(key, f"must be one of {', '.join(choices)}, got {value!r}")
        return value
    if kind.startswith("floats:"):
        if not isinstance(value, (list, tuple)):
            raise CalibrationError(key, f"must be a list of numbers, got {value!r}")
        n = kind[7:]
        if n != "*" and len(value) != int(n):
            raise CalibrationError(key, f"must have {n} entries, got {len(value)}")
        if n == "*" and len(value) < 2:
            raise CalibrationError(key, "must have at least 2 entries")
        out = []
        for i, v in enumerate(value):
            out.append(_check(f"{key}[{i}]", ("float", lo, hi, ""), v))
        return tuple(out)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise CalibrationError(key, f"must be an integer, got {value!r}")
    else:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CalibrationError(key, f"must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise CalibrationError(key, f"must be finite, got {value!r}")
    if lo is not None and value < lo:
        raise CalibrationError(key, f"{value!r} is below the minimum {lo}")
    if hi is not None and value > hi:
        raise CalibrationError(key, f"{value!r} is above the maximum {hi}")
    return value


# one frozen dataclass per section, generated from the schema (fields = keys)
_SECTION_TYPES = {
    sec: make_dataclass(f"Cal_{sec}", [(k, Any) for k in keys], frozen=True)
    for sec, keys in SCHEMA.items() if sec
}


@dataclass(frozen=True)
class Calibration:
    """Validated calibration. Sections are attributes (``cal.sync.kp``); ``strategy``
    is the name ("acl", "amt", "mt"); ``source`` the file it came from."""
    strategy: str
    cycle_time: float
    vehicle: Any
    engine: Any
    clutch: Any
    acl: Any
    sleeve: Any
    traction: Any
    launch: Any
    hill_hold: Any
    braking: Any
    schedule: Any
    upshift: Any
    planning: Any
    adaptation: Any
    downshift: Any
    comfort: Any
    antijerk: Any
    sync: Any
    motoring: Any
    amt: Any
    mt: Any
    supervision: Any
    dtc: Any
    source: str = field(default="", compare=False)

    @property
    def strategy_id(self) -> int:
        return int(STRATEGY_BY_NAME[self.strategy])

    def tau(self, gear: int) -> float:
        """Ratio of gear 1..5 (0 for neutral or undefined)."""
        if 1 <= gear <= 5:
            return self.vehicle.gear_ratios[gear - 1]
        return 0.0

    @property
    def J_star(self) -> float:
        """J_p* = J_e + J_p, primary-side inertia with the main clutch closed (section 5.1)."""
        return self.vehicle.J_e + self.vehicle.J_p


def _apply_overrides(raw: dict, overrides: Mapping[str, Any] | None) -> dict:
    if not overrides:
        return raw
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in raw.items()}
    for key, value in overrides.items():
        if isinstance(value, Mapping) and key in SCHEMA and key != "":
            for sub, v in value.items():
                out.setdefault(key, {})[sub] = v
        elif "." in key:
            sec, sub = key.split(".", 1)
            if sec not in SCHEMA or not sec:
                raise CalibrationError(key, "unknown section in override"
                                       + _unknown(sec, [s for s in SCHEMA if s])[len("unknown key"):])
            out.setdefault(sec, {})[sub] = value
        else:
            out[key] = value
    return out


def validate(raw: Mapping[str, Any], source: str = "") -> Calibration:
    """Check a parsed TOML document against SCHEMA and build the Calibration."""
    top_keys = set(SCHEMA[""])
    sections = {s for s in SCHEMA if s}
    for key in raw:
        if key not in top_keys and key not in sections:
            raise CalibrationError(key, _unknown(key, [*SCHEMA[""], *sorted(sections)]))
    values: dict[str, Any] = {}
    for key, spec in SCHEMA[""].items():
        if key not in raw:
            raise CalibrationError(key, "missing")
        values[key] = _check(key, spec, raw[key])
    for sec in SCHEMA:
        if not sec:
            continue
        table = raw.get(sec)
        if not isinstance(table, Mapping):
            raise CalibrationError(sec, "missing section" if table is None else "must be a table")
        for k in table:
            if k not in SCHEMA[sec]:
                raise CalibrationError(f"{sec}.{k}", _unknown(k, SCHEMA[sec]))
        fields = {}
        for k, spec in SCHEMA[sec].items():
            if k not in table:
                raise CalibrationError(f"{sec}.{k}", "missing")
            fields[k] = _check(f"{sec}.{k}", spec, table[k])
        values[sec] = _SECTION_TYPES[sec](**fields)
    cal = Calibration(source=source, **values)
    _cross_checks(cal)
    return cal


def _cross_checks(cal: Calibration) -> None:
    r = cal.vehicle.gear_ratios
    if any(r[i] <= r[i + 1] for i in range(4)):
        raise CalibrationError("vehicle.gear_ratios", "must be strictly decreasing from 1st to 5th")
    s = cal.schedule
    n = len(s.pedal_points)
    for k in ("upshift_rpm", "downshift_rpm"):
        if len(getattr(s, k)) != n:
            raise CalibrationError(f"schedule.{k}", f"must have as many entries as schedule.pedal_points ({n})")
    if any(s.pedal_points[i] >= s.pedal_points[i + 1] for i in range(n - 1)):
        raise CalibrationError("schedule.pedal_points", "must be strictly increasing")
    for i in range(n):
        if s.downshift_rpm[i] >= s.upshift_rpm[i]:
            raise CalibrationError(f"schedule.downshift_rpm[{i}]", "must be below schedule.upshift_rpm at the same pedal")
    cf = cal.comfort
    if len(cf.jerk_max) != len(cf.pedal_points):
        raise CalibrationError("comfort.jerk_max", f"must have as many entries as comfort.pedal_points "
                               f"({len(cf.pedal_points)})")
    if len(cf.jerk_fit_max) != len(cf.pedal_points):
        raise CalibrationError("comfort.jerk_fit_max", f"must have as many entries as comfort.pedal_points "
                               f"({len(cf.pedal_points)})")
    if any(cf.pedal_points[i] >= cf.pedal_points[i + 1] for i in range(len(cf.pedal_points) - 1)):
        raise CalibrationError("comfort.pedal_points", "must be strictly increasing")
    e = cal.engine
    if len(e.full_load_Nm) != len(e.full_load_rpm):
        raise CalibrationError("engine.full_load_Nm", "must have as many entries as engine.full_load_rpm")
    if any(e.full_load_rpm[i] >= e.full_load_rpm[i + 1] for i in range(len(e.full_load_rpm) - 1)):
        raise CalibrationError("engine.full_load_rpm", "must be strictly increasing")
    if s.kickdown_release >= s.kickdown_pedal:
        raise CalibrationError("schedule.kickdown_release", "must be below schedule.kickdown_pedal")
    sl = cal.sleeve
    if not sl.neutral_band_mm < sl.blocker_mm < sl.engaged_mm:
        raise CalibrationError("sleeve.blocker_mm", "must lie between sleeve.neutral_band_mm and sleeve.engaged_mm")
    for k in ("F_engage", "F_disengage", "F_hold"):
        if getattr(sl, k) > sl.F_max:
            raise CalibrationError(f"sleeve.{k}", "must not exceed sleeve.F_max")
    for sec in ("amt", "mt"):
        if getattr(cal, sec).F_synchroniser > sl.F_max:
            raise CalibrationError(f"{sec}.F_synchroniser", "must not exceed sleeve.F_max")
    for sec in ("upshift", "downshift"):
        c = getattr(cal, sec)
        if c.T_acl_min > c.T_acl_max:
            raise CalibrationError(f"{sec}.T_acl_min", f"must not exceed {sec}.T_acl_max")
        if c.T_acl_max > cal.acl.T_cap:
            raise CalibrationError(f"{sec}.T_acl_max", "must not exceed acl.T_cap")
    if cal.acl.T_lock > cal.acl.T_cap:
        raise CalibrationError("acl.T_lock", "must not exceed acl.T_cap")
    if cal.motoring.T_acl > cal.acl.T_cap:
        raise CalibrationError("motoring.T_acl", "must not exceed acl.T_cap")
    if cal.launch.pedal_off > cal.launch.pedal_on:
        raise CalibrationError("launch.pedal_off", "must not exceed launch.pedal_on")
    if cal.launch.rpm_target_min > cal.launch.rpm_target_max:
        raise CalibrationError("launch.rpm_target_min", "must not exceed launch.rpm_target_max")
    if cal.sync.dw_rpm > cal.sleeve.engage_dw_max_rpm:
        raise CalibrationError("sync.dw_rpm", "must not exceed sleeve.engage_dw_max_rpm")
    ad = cal.adaptation
    if any(b <= a for a, b in zip(ad.oil_points_C, ad.oil_points_C[1:])):
        raise CalibrationError("adaptation.oil_points_C", "must be strictly rising")
    if cal.engine.T_min >= cal.engine.T_max:
        raise CalibrationError("engine.T_min", "must be below engine.T_max")


def load_calibration(path: str | Path | None = None,
                     overrides: Mapping[str, Any] | None = None) -> Calibration:
    """Load, override and validate a calibration file (None = tcu/data/calibration.toml)."""
    p = Path(path) if path is not None else DEFAULT_PATH
    try:
        with open(p, "rb") as f:
            raw = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise CalibrationError("<file>", f"{p.name} is not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise CalibrationError("<file>", f"{p.name} is not UTF-8 text ({e.reason} at byte {e.start})") from None
    except IsADirectoryError:
        raise CalibrationError("<file>", f"cannot read {p}: it is a directory, not a calibration file") from None
    except OSError as e:
        raise CalibrationError("<file>", f"cannot read {p}: {e.strerror or e}") from None
    return validate(_apply_overrides(raw, overrides), source=str(p))


def with_strategy(cal: Calibration, strategy: str) -> Calibration:
    """The same calibration with another strategy ("acl", "amt", "mt")."""
    _check("strategy", SCHEMA[""]["strategy"], strategy)
    return replace(cal, strategy=strategy)
