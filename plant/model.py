"""Hybrid fixed-step model of the ACL-AMT driveline (paper Fig. 1, 3, 5).

Bodies (a chain, left to right):
  E  engine + flywheel, J_e, speed omega_e
  P  primary side (clutch disc, primary shaft, ACL driving disks), J_p, omega_p
  S  secondary shaft (+ idle gears, differential), J_s, omega_s
  W  the driven axle's wheels, J_W = J_wheels / 2, omega_w; through the tyres (plant.tyres:
     magic-formula slip, relaxation length, load transfer) the vehicle body V (m R^2 at
     the wheels, omega_v = v / R) and the non-driven axle N (J_wheels / 2, omega_n).
     With rigid tyres (tyres.model = "rigid") W is wheels and vehicle, m R^2 + J_wheels.
Links:
  a  main clutch CL (E-P, ratio 1): friction clutch, stick/slip (Modelica Rotational
     Clutch logic: locks when the slip crosses zero, breaks away when the torque that
     keeps it locked exceeds the static capacity).
  b  P-S: the engaged gear tau_i (rigid dog teeth), or the ACL locked (= 5th gear,
     ratio tau_V); otherwise the ACL slips (wet friction) and a blocking
     synchroniser cone adds its friction torque (eq. 10, 11).
  c  S-W: half-shaft compliance k_ds, c_ds through tau_f (optional; with the dead band
     of driveline.backlash_deg, plant.driveline.backlash_torque); rigid if off.
  W-ground, N-ground: rolling resistance + brakes as a friction element per axle (sticks
  at standstill); grade and drag act on V.
Each step: actuators and engine (first-order lags), torques of the non-rigid
elements, rigid clusters of the chain (plant.cluster) solved for their accelerations, internal
torques checked against the static capacities (break-away), semi-implicit Euler,
then zero crossings of slip speeds (lock-up / synchronisation / standstill) with a
momentum-conserving merge whose small energy loss is booked to the element.
Power bookkeeping after eq. 12 to 15 in ``Plant.energy``; units SI (T_oil in degC,
n_idle_target in rpm). For speed the ECU (plant.engine.Engine.step), the tyres
(plant.tyres) and the driving topology's cluster solve run inline on local variables;
docs/plant.md ("Rates, and how the step is made fast") says which and what tests that
they agree with their components.

This module has no dependency on the CAN layer.
"""
from __future__ import annotations

import math
from collections import deque

from dbc.enums import ClutchState, SleeveTarget12

from .cluster import Clusters, merge as _merge
from .driveline import Energy, backlash_energy, backlash_torque
from .engine import (ENG_IDLE_CONTROL, ENG_OFF, ENG_REV_LIMIT, ENG_RUNNING, ENG_STALLED,  # noqa: F401
                     LIM_FULL_LOAD, LIM_FUEL_CUT, LIM_IDLE, LIM_MOTORING, LIM_NONE, LIM_SPARK,
                     PATH_FAST, PATH_SLOW, RAD_S, RPM, TQ_EXACT, TQ_LIMIT_DOWN, TQ_NONE, TQ_RAISE,
                     Engine, idle_pi)
from .events import Event
from .mount import Mount
from .clutchthermal import ACL_C_J_K, ACL_G_W_K, CL_C_J_K, CL_G_W_K, ClutchThermal
from .friction import DryMu, WetMu, breaks_away, slip_lookup, sticks
from .sleeves import DISENGAGED, ENGAGE, RAIL_NAMES, Rails
from .tyres import SIGMA_MIN_SHARE, Tyre
from .vehicle import RoadLoad
from .params import Vehicle, load_vehicle
from .tolerances import Tolerances

# DBC value tables
CL_OPEN, CL_SLIPPING, CL_LOCKED = (int(v) for v in (ClutchState.OPEN, ClutchState.SLIPPING,
                                                   ClutchState.LOCKED))
SLEEVE_NEUTRAL, SLEEVE_LOW, SLEEVE_HIGH = (int(v) for v in (
    SleeveTarget12.NEUTRAL, SleeveTarget12.GEAR_1, SleeveTarget12.GEAR_2))

CL_T_NOM_C = 100.0            # main clutch temperature at which its nominal mu holds [degC]
TH_STEPS = 10                 # the clutch thermal model steps every TH_STEPS plant steps
GLAZED_FACTOR = 0.005         # cone friction left on a glazed synchroniser (fault synchro_glazed_*)

#: fault names accepted by :meth:`Plant.inject_fault`
FAULTS = {
    "sleeve_stuck_12": "sleeve 1/2 does not move whatever the command",
    "sleeve_stuck_34": "sleeve 3/4 does not move whatever the command",
    "synchro_worn_12": "cone friction of synchroniser 1/2 reduced to worn_factor: the blocker no longer blocks, engagement attempts clash",
    "synchro_worn_34": "same for synchroniser 3/4",
    "synchro_glazed_12": "cone friction of synchroniser 1/2 reduced to 0.5 % (glazed cone) but the blocker still blocks: it cannot synchronise, the sleeve waits at the blocker",
    "synchro_glazed_34": "same for synchroniser 3/4",
    "engine_ignores_intervention": "the engine ECU ignores TqReq* (torque = driver demand, TqIntervState NONE)",
    "acl_no_pressure": "the ACL gets no pressure (capacity 0) whatever the request",
    "acl_pressure_stuck": "the ACL pressure freezes at its present value",
    "cl_actuator_stuck": "the main clutch capacity freezes at its present value",
    "engine_stall": "combustion stops now (the engine stalls)",
}



OPEN_STOP_NM = 0.5
"""The last capacity travel of an actuator before its open stop [Nm]: a friction element
whose touch (kiss) point is early by |offset| holds that much at the nominal touch; the
excess fades out linearly over this last travel, so that a command of 0 is open."""


def _offset(cap: float, offset: float) -> float:
    """True torque of a friction element for the nominal capacity ``cap`` when its touch
    point is ``offset`` late (negative: early) of the actuator's map (plant.tolerances)."""
    if cap >= OPEN_STOP_NM or offset >= 0.0:
        return max(0.0, cap - offset)
    return cap * (OPEN_STOP_NM - offset) / OPEN_STOP_NM if cap > 0.0 else 0.0

class Commands:
    """TCU commands (DBC TCU_EngineTorqueReq, TCU_ActuatorReq) in SI units."""

    __slots__ = ("tq_req_type", "tq_req_path", "tq_req_value", "T_ACL_req", "T_CL_req",
                 "sleeve_target_12", "sleeve_target_34", "F_shift")

    def __init__(self):
        self.tq_req_type = TQ_NONE
        self.tq_req_path = PATH_SLOW
        self.tq_req_value = 0.0
        self.T_ACL_req = 0.0
        self.T_CL_req = 0.0
        self.sleeve_target_12 = SLEEVE_NEUTRAL
        self.sleeve_target_34 = SLEEVE_NEUTRAL
        self.F_shift = 0.0


class Driver:
    """Driver and road: pedal 0..1, brake_pressure [bar], grade [rad] (positive uphill)."""

    __slots__ = ("pedal", "brake_pressure", "grade")

    def __init__(self):
        self.pedal = 0.0
        self.brake_pressure = 0.0
        self.grade = 0.0


class Plant:
    """The driveline plant. See docs/plant.md and docs/INTERFACES.md ("Plant model")."""

    __slots__ = (
        # configuration
        "vehicle", "dt", "cmd", "driver", "energy", "events", "faults", "fault_params",
        "_J", "_tau", "_tau_V", "_tau_f", "_R", "_comp", "_k_ds", "_c_ds", "_bl", "_mount",
        "engine", "_a_cl", "_a_acl", "_w_idle",
        "tolerances", "_wet", "_dry", "_T_nom_acl", "_n_delay", "_rq_line", "_rq_last", "_rq_act", "_rq_seq",
        "_cl_max", "_cl_static", "_k_acl", "_p_kiss", "_p_max", "_acl_Tmax",
        "_acl_drag", "_acl_kiss", "_cl_touch", "_x_blk", "_x_eng", "_k_cone",
        "_blk_holds_ratio", "_worn", "_sync_tol", "_th",
        "_slip", "_tyre", "_J_V", "_J_n", "_axle", "_clusters", "_tyre_c", "_road_memo", "_hot", "_cmd_memo",
        # state
        "k", "t", "omega_e", "omega_p", "omega_s", "omega_w", "theta_ds",
        "omega_v", "omega_n", "u_d", "u_n", "F_d", "F_n",
        "T_e",
        "T_CL_cap", "p_ACL", "cl_locked", "acl_locked", "w_stuck",
        "_m_cl", "_m_acl", "_m_w", "_e_stuck", "_m_e", "_tie",
        "rails", "road", "g_mech", "T_oil", "acl_thermal", "cl_thermal", "_th_mark", "_wet_row",
        # outputs
        "T_e_driver", "T_e_max", "T_e_min", "T_ACL", "T_ACL_cap", "acl_state", "T_CL", "cl_state",
        "v_veh", "a_veh", "engine_state", "interv_state", "gear_engaged", "n_idle_target",
        "interv_path", "tq_limit", "fuel_cut", "tq_req_pending",
        "T_gi", "T_syn_12", "T_syn_34", "domega_e", "domega_p", "domega_s",
        "P_e", "P_d", "P_s", "P_in", "T_ACL_C", "T_CL_C", "mu_ACL_f", "mu_CL_f",
    )

    def __init__(self, vehicle: Vehicle | None = None, dt: float = 0.001, gear: int = 1,
                 v0: float = 0.0, omega_e0: float | None = None, omega_p0: float | None = None,
                 tolerances: Tolerances | None = None):
        if vehicle is None:
            vehicle = load_vehicle()
        tol = tolerances if tolerances is not None else Tolerances()
        # the ACL's nominal friction holds at the file's oil temperature (the calibration's)
        self._T_nom_acl = vehicle.thermal.T_oil_init_C
        vehicle = tol.apply_vehicle(vehicle)
        self.tolerances = tol
        if not dt > 0:
            raise ValueError("dt must be > 0")
        if gear not in (0, 1, 2, 3, 4, 5):
            raise ValueError("gear must be 0 (neutral) .. 5")
        self.vehicle = vehicle
        self.dt = float(dt)
        self.cmd = Commands()
        self.driver = Driver()
        self.energy = Energy()
        self.events: list[Event] = []
        self.faults: set[str] = set()
        self.fault_params: dict[str, dict] = {}
        self._configure(vehicle)
        self._hot = self._hot_constants()
        self._initial_state(gear, float(v0), omega_e0, omega_p0)

    # ------------------------------------------------------------------ set-up
    def _configure(self, v: Vehicle) -> None:
        dt = self.dt
        dl, en, cl, acl, sy, th = (v.driveline, v.engine, v.clutch, v.acl, v.synchroniser,
                                   v.thermal)
        self._tau = tuple(dl.tau)
        self._tau_V = dl.tau[-1]
        self._tau_f = dl.tau_f
        self._R = v.vehicle.wheel_radius_m
        # tyres (plant.tyres): with slip, body W is the driven axle's wheels; the vehicle
        # (V, mass m as J_V = m R^2 at the wheels) and the non-driven axle (N) are bodies of
        # their own, coupled to the wheels by the tyre forces. "rigid" tyres: W is wheels
        # and vehicle together (no slip; the paper's closed forms)
        vv = v.vehicle
        self._slip = v.tyres.model == "magic_formula"
        tol = self.tolerances
        surface, mu_road = tol.get("road.surface"), tol.get("road.mu")
        self._tyre = Tyre(v.tyres, surface, mu_road)              # both axles' (inlined in advance)
        self._J_V = vv.mass_kg * vv.wheel_radius_m ** 2
        self._J_n = 0.5 * vv.J_wheels
        front = vv.drive == "front"
        bf = vv.brake_front_share
        # (front drive?, m, g, psi_f, h/L, brake share of the driven axle, rolling share of the driven axle)
        self._axle = (front, vv.mass_kg, vv.g, vv.front_axle_load_share, vv.cg_height_m / vv.wheelbase_m,
                      bf if front else 1.0 - bf,
                      vv.front_axle_load_share if front else 1.0 - vv.front_axle_load_share)
        ty = self._tyre
        # the tyre curve's constants as advance() uses them: B per metre of deflection, the
        # relaxation per step, pi over the tread damper's speed band
        self._tyre_c = (ty.C, ty.D, ty.E, ty.t_d, ty.v_low, ty.u_max, math.pi / ty.v_low,
                        ty.B / ty.sigma, dt / ty.sigma)
        self._road_memo = (None, None)     # (grade, brake pressure), the road and axle terms
        self._cmd_memo = (None, None)      # the commands, Plant._commands of them
        J_W = 0.5 * vv.J_wheels if self._slip else v.J_wheel_side
        self._J = (dl.J_e, dl.J_p, dl.J_s, J_W)
        # the topologies, each solved once (with the half-shaft's gain for the driving one)
        self._clusters = Clusters(self._J, dl.tau_f, dt, 0.5 * dl.k_ds * dt + dl.c_ds)
        self._comp = bool(dl.compliance)
        self._k_ds = dl.k_ds
        self._c_ds = dl.c_ds
        # half the total play of the half-shafts at the wheels [rad] (driveline.backlash_deg)
        self._bl = 0.5 * math.radians(dl.backlash_deg) if self._comp else 0.0
        self._mount = Mount.from_vehicle(v)    # the block's roll on its mounts (plant.mount) or None
        self.engine = Engine(en, dt)
        self._w_idle = self.engine.w_idle_warm
        self._a_cl = 1.0 - math.exp(-dt / cl.tau_s)
        self._a_acl = 1.0 - math.exp(-dt / acl.tau_s)
        self._cl_max = cl.T_max_Nm
        self._cl_static = cl.static_factor
        self._k_acl = v.k_ACL                       # Nm/Pa at mu_kinetic
        # the truth the TCU does not know (plant.tolerances, plant.friction): the actuators
        # use the nominal maps, the friction elements transmit the nominal capacity times
        # the true friction over the nominal one (slip, temperature, wear, mu_scale)
        tol = self.tolerances
        self._wet = WetMu(self._T_nom_acl, tol.get("acl.mu_scale"), tol.get("acl.wear"),
                          tol.get("acl.mu_static_ratio"), tol.get("acl.mu_model") >= 0.5)
        self._dry = DryMu(CL_T_NOM_C, tol.get("clutch.mu_scale"), tol.get("clutch.wear"))
        self._acl_kiss = tol.get("acl.kiss_offset_Nm")       # Nm of nominal torque
        self._cl_touch = tol.get("clutch.touch_offset_Nm")   # Nm of capacity
        # ECU dead times per path [steps]; requests wait in _rq_line as (effective step,
        # sequence, request) until they act; a newer request that acts earlier wins
        self._n_delay = (int(round(tol.get("engine.delay_s") / dt)),
                         int(round(tol.get("engine.spark_delay_s") / dt)))
        self._rq_line = []
        self._rq_last = (TQ_NONE, False, 0.0)
        self._rq_act = (TQ_NONE, False, 0.0, -1)
        self._rq_seq = -1
        self.engine.spark_authority = tol.get("engine.spark_authority_Nm")
        self._p_kiss = acl.p_kiss_bar * 1e5
        self._p_max = acl.p_max_bar * 1e5
        self._acl_Tmax = acl.T_max_Nm
        self._acl_drag = acl.drag_Nm_s
        self._x_blk = sy.x_blocker_mm * 1e-3
        self._x_eng = sy.x_engaged_mm * 1e-3
        sin_a = math.sin(math.radians(sy.cone_half_angle_deg))
        self._k_cone = sy.mu_cone * sy.r_cone_m / sin_a          # cone torque per newton [m]
        # blocking condition: cone torque >= indexing torque of the blocker chamfers
        index = sy.r_blocker_m / math.tan(math.radians(sy.blocker_chamfer_deg))
        self._blk_holds_ratio = self._k_cone / index
        self._worn = sy.worn_factor
        self._sync_tol = sy.sync_tol_rpm * RAD_S
        self.rails = Rails(sy, dl.tau, dt)
        self.road = RoadLoad(v.vehicle)
        self._th = (th.C_oil_J_K, th.h_W_K, th.T_amb_C, th.acl_heat_share)

    def _hot_constants(self) -> tuple:
        """What advance() reads of the configuration, in one tuple (unpacked once per call,
        not looked up attribute by attribute)."""
        dt = self.dt
        k_ds, c_ds = self._k_ds, self._c_ds
        C_oil, h_oil, T_amb, heat_share = self._th
        eng = self.engine
        inv_dw, imax, fl, ml, a_air, a_fast, Kp, Ki, isc_max, w_rev, w_rev_lo, _ = eng._cfg
        tC, tD, tE, t_d, v_low, u_max, pi_vl, kB, r_sig = self._tyre_c
        tyre = (tC, tE, 1.0 - tE, t_d, v_low, u_max, -u_max, pi_vl, kB, r_sig, SIGMA_MIN_SHARE,
                self._J_V, self._J_n, dt / self._J_n)
        return (dt, self._J, *self._J[:3], self._tau, self._tau_V, self._tau_f, self._R,
                self._comp, k_ds, c_ds, self._bl,
                0.5 * k_ds * dt + c_ds,                 # the half-shaft's implicit-midpoint gain
                not self._comp, 0.5 * dt, 1.0 / self._tau_f,
                self._a_cl, self._a_acl, self._cl_static, self._p_kiss,
                self._k_acl,                            # nominal capacity per pascal (valve map)
                self._wet, self._dry.factor,
                self._wet.static_ratio,  # static / low-slip kinetic friction (locked, tie-up)
                self._acl_kiss, self._cl_touch, self._n_delay[0] or self._n_delay[1],
                self._acl_drag, self.vehicle.engine.stalled_friction_Nm, self._sync_tol,
                C_oil, h_oil, T_amb, heat_share,
                1.0 - h_oil * dt / C_oil,               # the oil's cooling per step (explicit Euler)
                inv_dw, imax, fl, ml, a_air, a_fast, Kp, Ki, isc_max, w_rev, w_rev_lo,
                eng.cap_stalled, *eng._slopes, eng.w_stall, self._slip, tyre, self._clusters.get,
                self._clusters.direct)

    def _initial_state(self, gear, v0, omega_e0, omega_p0) -> None:
        tf, R = self._tau_f, self._R
        self.k = 0
        self.t = 0.0
        self.omega_w = v0 / R
        self.omega_v = self.omega_n = self.omega_w
        self.u_d = self.u_n = 0.0
        self.F_d = self.F_n = 0.0
        self.omega_s = self.omega_w * tf
        self.theta_ds = 0.0
        rails = self.rails
        rails.x[:] = [0.0, 0.0]
        rails.blk[:] = [0, 0]
        rails.d_prev[:] = [0.0, 0.0]
        rails.armed[:] = [True, True]
        self.g_mech = 0
        self.acl_locked = False
        self.p_ACL = 0.0
        cmd = self.cmd
        if gear in (1, 2, 3, 4):
            self.g_mech = gear
            x = self._x_eng if gear in (2, 4) else -self._x_eng
            if gear <= 2:
                rails.x[0] = x
                cmd.sleeve_target_12 = SLEEVE_LOW if gear == 1 else SLEEVE_HIGH
            else:
                rails.x[1] = x
                cmd.sleeve_target_34 = SLEEVE_LOW if gear == 3 else SLEEVE_HIGH
            self.omega_p = self.omega_s * self._tau[gear - 1]
        elif gear == 5:
            self.acl_locked = True
            cmd.T_ACL_req = self._acl_Tmax
            self.p_ACL = self._p_kiss + self._acl_Tmax / self._k_acl
            self.omega_p = self.omega_s * self._tau_V
        else:
            # neutral: the primary turns with the engine (clutch locked) unless told otherwise
            if omega_p0 is not None:
                self.omega_p = float(omega_p0)
            elif omega_e0 is not None:
                self.omega_p = float(omega_e0)
            else:
                self.omega_p = self.omega_s * self._tau[0]
        # main clutch: locked when the engine turns with the primary, open at standstill
        if omega_e0 is not None:
            self.omega_e = float(omega_e0)
        elif self.omega_p > 0.0:
            self.omega_e = self.omega_p
        else:
            self.omega_e = self._w_idle
        self.cl_locked = self.omega_e > 0.0 and abs(self.omega_e - self.omega_p) < 1e-9
        if self.cl_locked:
            cmd.T_CL_req = self._cl_max
            self.T_CL_cap = self._cl_max
        else:
            self.T_CL_cap = 0.0
        self.w_stuck = self.omega_w == 0.0
        self._m_cl = self._m_acl = self._m_w = self._m_e = 0.0
        self._e_stuck = False
        self._tie = False
        self.T_oil = self.vehicle.thermal.T_oil_init_C
        self.acl_thermal = ClutchThermal(ACL_C_J_K, ACL_G_W_K, self.T_oil, self.dt)
        self.cl_thermal = ClutchThermal(CL_C_J_K, CL_G_W_K, self.tolerances.get("clutch.temp_C"), self.dt)
        self._th_mark = (0.0, 0.0, 0)      # E_d_ACL, E_d_CL, k at the last thermal step
        self._wet_row = self._wet.row(self.acl_thermal.T)
        self.mu_ACL_f = slip_lookup(self._wet_row, self.omega_p - self._tau_V * self.omega_s)
        self.mu_CL_f = self._dry.factor(self.cl_thermal.T)
        # engine torque states: air path at the driver demand of the initial speed
        eng = self.engine
        eng.start(self.omega_e)
        self.T_e = eng.T_e
        self.T_ACL = self.T_CL = self.T_gi = self.T_syn_12 = self.T_syn_34 = 0.0
        self.domega_e = self.domega_p = self.domega_s = 0.0
        self.P_e = self.P_d = self.P_s = self.P_in = 0.0
        self.a_veh = 0.0
        e = self.energy
        e.KE0_pt, e.KE0_veh, e.PE0 = self._energies()
        self._outputs()

    def start_engine_at_pedal(self) -> None:
        """A run that starts rolling: the engine at the driver's torque of the present
        pedal (plant.engine.Engine.start_at_pedal)."""
        self.engine.start_at_pedal(self.omega_e, self.driver.pedal)
        self._outputs()

    # the sleeves' state, kept by plant.sleeves.Rails
    @property
    def x_12(self) -> float:
        return self.rails.x[0]

    @property
    def x_34(self) -> float:
        return self.rails.x[1]

    @property
    def _blk(self) -> list:
        return self.rails.blk

    # the engine's state, kept by plant.engine.Engine
    @property
    def T_air(self) -> float:
        return self.engine.T_air

    @property
    def I_isc(self) -> float:
        return self.engine.I_isc

    @property
    def stalled(self) -> bool:
        return self.engine.stalled

    @property
    def rev_cut(self) -> bool:
        return self.engine.rev_cut

    def _energies(self):
        J_E, J_P, J_S, J_W = self._J
        ke_pt = 0.5 * (J_E * self.omega_e ** 2 + J_P * self.omega_p ** 2 + J_S * self.omega_s ** 2)
        ke_v = 0.5 * J_W * self.omega_w ** 2
        if self._bl:
            pe = backlash_energy(self.theta_ds, self._k_ds, self._bl)
        else:
            pe = 0.5 * self._k_ds * self.theta_ds ** 2 if self._comp else 0.0
        if self._slip:
            ke_v += 0.5 * self._J_V * self.omega_v ** 2 + 0.5 * self._J_n * self.omega_n ** 2
        if self._mount:
            ke_pt += self._mount.kinetic()
            pe += self._mount.potential()
        return ke_pt, ke_v, pe

    def wheel_speeds(self) -> tuple[float, float, float, float]:
        """Circumferential speed R |omega| of each wheel FL, FR, RL, RR [m/s]: the driven
        axle turns at omega_w, the other at omega_n (plant.tyres; both wheels of an axle
        alike: no lateral dynamics, an open differential going straight)."""
        R = self.vehicle.vehicle.wheel_radius_m
        d = abs(float(self.omega_w)) * R
        n = abs(float(getattr(self, "omega_n", self.omega_w))) * R
        f, r = (d, n) if self.vehicle.vehicle.drive == "front" else (n, d)
        return (f, f, r, r)

    def _outputs(self) -> None:
        eng = self.engine
        self.T_e_driver = eng.T_drv
        self.T_e_max = eng.T_max
        self.T_e_min = eng.T_min
        self.interv_state = eng.interv
        # the ECU's state on the bus (ECU_Engine1 TqIntervPath, TqReqPending; ECU_Engine2
        # TqLimit, FuelCut): the path of the intervention applied, a request still in the
        # ECU's dead time, what bounds the torque target, injection cut by the rev limiter
        self.interv_path = PATH_FAST if eng.interv_fast else PATH_SLOW
        self.tq_limit = eng.limit
        self.fuel_cut = 1 if eng.rev_cut and not eng.stalled else 0
        self.tq_req_pending = 1 if self._rq_line else 0
        d = self.p_ACL - self._p_kiss
        self.T_ACL_cap = self._k_acl * d if d > 0.0 else 0.0
        self.v_veh = self.omega_v * self._R
        if self.cl_locked:
            self.cl_state = CL_LOCKED
        elif self.T_CL_cap > 0.5:
            self.cl_state = CL_SLIPPING
        else:
            self.cl_state = CL_OPEN
        if self.acl_locked:
            self.acl_state = CL_LOCKED
        elif self.T_ACL_cap > 0.5:
            self.acl_state = CL_SLIPPING
        else:
            self.acl_state = CL_OPEN
        if self.g_mech:
            self.gear_engaged = self.g_mech
        elif self.acl_locked and abs(self.x_12) < self._x_blk and abs(self.x_34) < self._x_blk:
            self.gear_engaged = 5
        else:
            self.gear_engaged = 0
        self.n_idle_target = eng.w_idle(self.T_oil) * RPM
        self.T_ACL_C = self.acl_thermal.T
        self.T_CL_C = self.cl_thermal.T
        self.engine_state = eng.state_code(self.driver.pedal)

    # ------------------------------------------------------------------ API
    def inject_fault(self, name: str, **params) -> None:
        """Activate a fault (see FAULTS); it acts from the next advance().

        Parameters: ``synchro_worn_*`` takes ``factor`` (cone friction left, default the
        vehicle file's ``synchroniser.worn_factor``), ``synchro_glazed_*`` too (default
        GLAZED_FACTOR); the others take none."""
        if name not in FAULTS:
            raise ValueError(f"unknown fault {name!r}; known: {', '.join(sorted(FAULTS))}")
        allowed = {"factor"} if name.startswith(("synchro_worn", "synchro_glazed")) else set()
        bad = set(params) - allowed
        if bad:
            raise ValueError(f"fault {name!r} takes no parameter {', '.join(sorted(bad))}")
        if "factor" in params and not 0.0 <= float(params["factor"]) <= 1.0:
            raise ValueError(f"fault {name!r}: factor must be in [0, 1]")
        self.faults.add(name)
        self.fault_params[name] = dict(params)

    def clear_fault(self, name: str | None = None) -> None:
        """Remove one fault, or all with None (a stalled engine stays stalled)."""
        if name is None:
            self.faults.clear()
            self.fault_params.clear()
        else:
            self.faults.discard(name)
            self.fault_params.pop(name, None)

    def _take_request(self, k: int) -> None:
        """The ECU takes the newest request whose dead time has passed at step k."""
        due = [it for it in self._rq_line if it[0] <= k]
        best = max(due, key=lambda it: it[1])
        if best[1] > self._rq_act[3]:
            self._rq_act = (*best[2], best[1])
        self._rq_line = [it for it in self._rq_line if it[0] > k and it[1] > self._rq_act[3]]

    def settle_actuators(self) -> None:
        """Set every lagged actuator (air and spark torque, CL capacity, ACL pressure) to
        its present target, as if the commands had been applied long ago."""
        cmd = self.cmd
        if "cl_actuator_stuck" not in self.faults:
            self.T_CL_cap = min(max(cmd.T_CL_req, 0.0), self._cl_max)
        if "acl_no_pressure" in self.faults:
            self.p_ACL = 0.0
        elif "acl_pressure_stuck" not in self.faults:
            self.p_ACL = self._acl_p_target(cmd.T_ACL_req)
        self.advance(0, _settle=True)

    def _acl_p_target(self, T_req):
        if T_req <= 0.0:
            return 0.0
        T_req = min(T_req, self._acl_Tmax)
        return min(self._p_kiss + T_req / self._k_acl, self._p_max)

    def _commands(self) -> tuple:
        """The TCU's commands and the faults as one call of advance() uses them: the
        torque request (type, fast path?, value), the CL capacity target and whether its
        actuator is frozen, the ACL pressure target and whether it is frozen, the shift
        force, the free sleeve speed, each cone's friction torque, whether each blocker
        holds, whether each rail is stuck, and the sleeves' target positions."""
        cmd, faults, rails = self.cmd, self.faults, self.rails
        ignore = bool(faults) and "engine_ignores_intervention" in faults
        rq_type = TQ_NONE if ignore else int(cmd.tq_req_type)
        rq_fast = int(cmd.tq_req_path) == PATH_FAST
        rq_val = float(cmd.tq_req_value)
        cl_tgt = min(max(float(cmd.T_CL_req), 0.0), self._cl_max)
        cl_frozen = "cl_actuator_stuck" in faults
        if "acl_no_pressure" in faults:
            p_tgt = 0.0
        else:
            p_tgt = self._acl_p_target(float(cmd.T_ACL_req))
        p_frozen = "acl_pressure_stuck" in faults
        F = max(float(cmd.F_shift), 0.0)
        v_sl = rails.speed(F)
        k_cone = self._k_cone
        cone_ok = [k_cone, k_cone]
        holds = [self._blk_holds_ratio >= 1.0, self._blk_holds_ratio >= 1.0]
        if faults:
            for r, name in ((0, "synchro_worn_12"), (1, "synchro_worn_34")):
                if name in faults:
                    wf = float(self.fault_params.get(name, {}).get("factor", self._worn))
                    cone_ok[r] = k_cone * wf
                    holds[r] = self._blk_holds_ratio * wf >= 1.0
            for r, name in ((0, "synchro_glazed_12"), (1, "synchro_glazed_34")):
                if name in faults:
                    cone_ok[r] = k_cone * float(self.fault_params.get(name, {}).get("factor", GLAZED_FACTOR))
            stuck_rail = ["sleeve_stuck_12" in faults, "sleeve_stuck_34" in faults]
        else:
            stuck_rail = [False, False]
        Fc = [F * cone_ok[0], F * cone_ok[1]]
        tg12, tg34 = int(cmd.sleeve_target_12), int(cmd.sleeve_target_34)
        x_tgt = [rails.target(tg12), rails.target(tg34)]
        return (rq_type, rq_fast, rq_val, cl_tgt, cl_frozen, p_tgt, p_frozen, F, v_sl, Fc, holds,
                stuck_rail, x_tgt)

    def snapshot(self) -> dict:
        """The outputs as a dict (for logs and plots)."""
        names = ("t", "omega_e", "omega_p", "omega_s", "omega_w", "T_e", "T_e_driver", "T_e_max",
                 "T_e_min", "x_12", "x_34", "T_ACL", "T_ACL_cap", "p_ACL", "acl_state", "T_CL",
                 "T_CL_cap", "cl_state", "v_veh", "a_veh", "engine_state", "interv_state",
                 "gear_engaged", "T_oil", "n_idle_target", "T_gi", "T_syn_12", "T_syn_34",
                 "P_e", "P_d", "P_s", "P_in", "T_ACL_C", "T_CL_C", "mu_ACL_f", "mu_CL_f")
        return {n: getattr(self, n) for n in names}

    # ------------------------------------------------------------------ step
    def advance(self, n_steps: int = 1, _settle: bool = False) -> None:
        """Integrate n_steps fixed steps of dt with the present commands and driver."""
        if False:
            # never runs: CPython numbers a function's locals in the order it first meets
            # them, and one numbered 256 or more costs an EXTENDED_ARG at every use; these
            # are the locals of the steps, most used first (counted over the scripted drive)
            x = dt = r = R = wV = ww = we = y = th = w_b = e_min = wN = ws = b_phi = T_a = ud = None
            un = k = T_sd = mS = TW = r0 = tgt = mV = v_n = wN_n = tV = _atan = acl_lk = b_w = bl = None
            p_acl = P_e = tE = T_air = P_s = e_max = cap_cl = T_ecu = sg = T_on = wp = s = ww_n = None
            X_d = air_t = p_ = s_ = wV_n = ws_n = wp_n = mW = Tla = P_d = TP = slip = A2 = pd = None
            T_e = aV = any_blk = t2 = TE = stalled = en = a_v = q_ = t_ = T_isc = aW = we_n = cap_a = None
            DFzd = DFzn = rd = rn = T_aero = rel_mid = mN = av = ok = T_ped = T_fn = rel_m = T_wf = None
            w_stuck = za = g = lim = cl_lk = eng = TS = has_m = aP = r1 = aS = E_acl = I_isc = s1 = None
            seg_lo = m_k = tC = kB = T_drv = v = aE = Tgi = m_h = m_D = S_b = rev_cut = Fd = Fn = None
            S_e = S_e_abs = S_s = S_damp = S_tyre = S_aero = S_v = S_nw = _cos = comp = cap_nw = None
            mP = rb = cap_ct = mE = cap_w = kE = kP = DdFzd = tE1 = u_max = n_umax = r_min = _sin = None
            S_w = tf = Td = mnt = Tlb = itf = cS = T_cl = blk = tie = e_stuck = Tsyn1 = e_type = None
            i2 = Tc = b_phi0 = f_c = interv = Tsyn0 = w_idle = p_kiss = q_ds = rails_idle = seg_hi = None
            has_bl = T_grade = v_low = interv_fast = e_lim = k_th_next = J_V = topo = r1_f = i3 = None
            k_ds = J_P = fl_i = dfl_i = ml_i = dml_i = one = dirty = acl_drag = k_aero = a_cl = None
            a_acl = inv_dw = a_air = a_fast = w_rev = w_stall = pf = DFzd0 = DFzn0 = r_sig = cl_tgt = None
            cl_frozen = p_tgt = p_frozen = k_due = n_vlow = has_touch = J_E = g_sd = isc_rest = None
            c_ds = dt_Jn = broke = T_oil = _ = cap_s = topo_fast = hS = hW = cl_static = i = cmd = None
            wet_row = ic = A = rails = E_cl = T_amb = E_damp = E_roll = E_brk = pw = xt = cP = x_tgt = None
            k_th = k_oil = f_a = ev = kS = cE = cap_n = tj = tau = drv = E_acl_m = E_cl_m = memo_key = None
            E_tyre = E_e = E_e_abs = E_s = E_aero = E_grd = ke_pt = ke_v = pe = mb1 = None
        # the plant's constants, computed once (Plant._hot_constants), in one unpacking
        (dt, J, J_E, J_P, J_S, tau, tV, tf, R, comp, k_ds, c_ds, bl, q_ds, c_rigid, hdt, itf,
         a_cl, a_acl, cl_static, p_kiss, k_acl, wet, dry_f, acl_static, acl_kiss, cl_touch,
         delayed, acl_drag, cap_e, sync_tol, C_oil, h_oil, T_amb, heat_share, oil_decay,
         inv_dw, imax, fl, ml, a_air, a_fast, Kp, Ki, isc_max, w_rev, w_rev_lo, cap_es, dfl, dml,
         w_stall, slip, tyre_c, topo_of, direct) = self._hot
        cmd, drv, en, faults, events = self.cmd, self.driver, self.energy, self.faults, self.events
        mnt, w_b = self._mount, 0.0
        if mnt:
            # the block's roll (plant.mount.Mount.series and .step, inline on locals: its mean
            # speed over a step is b0 + mb1 T_sd; the state is written back after the steps)
            if mnt._dt != dt:
                mnt.series(dt)
            m_h, m_D, m_k, m_c = mnt._h, mnt._D, mnt.k, mnt.c
            b_phi, b_w, b_E = mnt.phi, mnt.w, mnt.E_damp
            b_phi0 = None                 # the block's angle at the start of the last booked step
            S_b = 0.0                     # sum of its squared mean speeds over the steps
            mb1 = -m_h / m_D
        eng = self.engine
        # the ECU (plant.engine.Engine.step, inlined: the same statements on locals; the
        # engine's state is read here and written back after the steps)
        spark_auth = eng.spark_authority
        T_air, I_isc, rev_cut, T_ecu = eng.T_air, eng.I_isc, eng.rev_cut, eng.T_e
        e_max, e_min, T_drv, interv, interv_fast, e_lim = (eng.T_max, eng.T_min, eng.T_drv,
                                                           eng.interv, eng.interv_fast, eng.limit)
        th_a, th_c = self.acl_thermal, self.cl_thermal
        f_a, f_c = self.mu_ACL_f, self.mu_CL_f
        wet_row = self._wet_row
        E_acl_m, E_cl_m, k_th = self._th_mark
        # the next thermal step: the first multiple of TH_STEPS after k_th and after self.k
        k_th_next = -(-(max(self.k, k_th) + 1) // TH_STEPS) * TH_STEPS

        # ---- inputs constant over this call
        pedal = min(max(drv.pedal, 0.0), 1.0)
        pf = eng.pedal_fraction(pedal)
        slip = self._slip
        road_key = (drv.grade, drv.brake_pressure)
        memo_key, road_terms = self._road_memo
        if road_key != memo_key:
            road = self.road
            road.update(drv.grade, drv.brake_pressure)
            T_grade, cap_w, share_brake, k_aero = road.T_grade, road.cap_w, road.share_brake, road.k_aero
            cap_nw = share_n = Fzd0 = Fzn0 = dFzd = 0.0
            if slip:
                # wheel friction per axle: brakes by the brake balance, rolling resistance by
                # the static axle loads; W is the driven axle, N the other one
                front, m_v, g_v, psi_f, hL, bs_d, rs_d = self._axle
                cap_bd = road.cap_brake * bs_d
                cap_rd = road.cap_roll * rs_d
                cap_w = cap_rd + cap_bd
                share_brake = cap_bd / cap_w if cap_w > 0.0 else 0.0
                cap_nw = road.cap_roll + road.cap_brake - cap_w
                share_n = (road.cap_brake - cap_bd) / cap_nw if cap_nw > 0.0 else 0.0
                c_gr, s_gr = math.cos(drv.grade), math.sin(drv.grade)
                Fz_f0 = m_v * g_v * (psi_f * c_gr - hL * s_gr)             # static axle loads (plant.tyres)
                Fz_r0 = m_v * g_v * ((1.0 - psi_f) * c_gr + hL * s_gr)
                # driven / non-driven axle: static load, load transfer per m/s^2 (to the rear)
                Fzd0, Fzn0 = (Fz_f0, Fz_r0) if front else (Fz_r0, Fz_f0)
                dFzd = -m_v * hL if front else m_v * hL
            # the axle loads times the curve's peak factor D: the tyre forces' amplitudes
            tD = self._tyre_c[1]
            road_terms = (T_grade, cap_w, share_brake, k_aero, cap_nw, share_n,
                          Fzd0 * tD, Fzn0 * tD, dFzd * tD)
            self._road_memo = (road_key, road_terms)
        T_grade, cap_w, share_brake, k_aero, cap_nw, share_n, DFzd0, DFzn0, DdFzd = road_terms
        if slip:
            tC, tE, tE1, t_d, v_low, u_max, n_umax, pi_vl, kB, r_sig, r_min, J_V, J_n, dt_Jn = tyre_c
            _atan, _sin, _cos = math.atan, math.sin, math.cos
            n_vlow = -v_low
        # the commands as the steps use them (Plant._commands); without a fault kept from
        # the last call while the commands are the same
        if faults:
            cmds = self._commands()
        else:
            key = (cmd.tq_req_type, cmd.tq_req_path, cmd.tq_req_value, cmd.T_CL_req, cmd.T_ACL_req,
                   cmd.F_shift, cmd.sleeve_target_12, cmd.sleeve_target_34)
            memo_key, cmds = self._cmd_memo
            if key != memo_key:
                cmds = self._commands()
                self._cmd_memo = (key, cmds)
        (rq_type, rq_fast, rq_val, cl_tgt, cl_frozen, p_tgt, p_frozen, F, v_sl, Fc, holds, stuck_rail,
         x_tgt) = cmds
        if delayed and (rq_type, rq_fast, rq_val) != self._rq_last:
            req = (rq_type, rq_fast, rq_val)
            self._rq_last = req
            self._rq_seq += 1
            self._rq_line.append((self.k + self._n_delay[1 if rq_fast else 0], self._rq_seq, req))
            self._rq_line.sort()
        if faults and "engine_stall" in faults and not eng.stalled:
            eng.stalled = True
            events.append(Event(self.t, "stall", "engine", self.omega_e * RPM))
        rails = self.rails
        rails_move = rails.move

        # ---- state into locals
        k = self.k
        we, wp, ws, ww, th = self.omega_e, self.omega_p, self.omega_s, self.omega_w, self.theta_ds
        wV, wN, ud, un = self.omega_v, self.omega_n, self.u_d, self.u_n
        Fd, Fn = self.F_d, self.F_n
        a_v = self.a_veh
        aV = 0.0
        E_tyre = en.E_tyre
        T_e = self.T_e
        stalled = eng.stalled
        cap_cl, p_acl = self.T_CL_cap, self.p_ACL
        cl_lk, acl_lk, w_stuck = self.cl_locked, self.acl_locked, self.w_stuck
        m_cl, m_acl, m_w = self._m_cl, self._m_acl, self._m_w
        g = self.g_mech
        xr = rails.x
        blk = rails.blk
        d_prev = rails.d_prev
        T_oil = self.T_oil
        k_oil = self.k                  # T_oil holds after the cooling of every step before k_oil
        w_idle = eng.w_idle(T_oil)
        w_idle_gov = w_idle + 50.0            # the idle governor acts below this engine speed
        E_e = en.E_e; E_e_abs = en.E_e_abs; E_cl = en.E_d_CL; E_acl = en.E_d_ACL; E_syn = en.E_d_syn
        E_s = en.E_s; E_damp = en.E_damping; E_roll = en.E_rolling; E_brk = en.E_brake
        E_aero = en.E_aero; E_grd = en.E_grade
        rb = tau[g - 1] if g else tV
        topo = topo_of(cl_lk, g or acl_lk, rb, c_rigid)
        cE, cP, cS, kE, kP, kS, i0, i1, i2, i3, one, r1_one = topo
        topo_fast = None                  # the topology of hS, hW, g_sd, r1_f (the driving cluster's)
        r1_f = 0.0
        hS = hW = g_sd = 0.0
        Tc = [0.0, 0.0, 0.0, 0.0]
        A = [0.0, 0.0, 0.0, 0.0]
        e_stuck, m_e = self._e_stuck, self._m_e
        tie = self._tie
        ic = [i0, i1, i2, i3]
        rails_idle = rails.idle(x_tgt)
        any_blk = bool(blk[0] or blk[1])          # a sleeve at its blocker (kept with blk)
        T_cl = T_a = Tsyn0 = Tsyn1 = Tgi = 0.0
        aE = aP = aS = aW = 0.0
        P_e = P_d = P_s = 0.0
        steps = 1 if _settle else n_steps
        dirty = False
        # powers summed over this call's steps [W] (booked as energy after them)
        S_e = S_e_abs = S_s = S_damp = S_tyre = S_aero = S_v = S_nw = S_w = 0.0
        # the request the ECU acts on; with dead times the newest one whose delay has passed
        # (k_due: the step at which the next one in the line falls due)
        K_NEVER = 1 << 62
        if delayed and not _settle:
            rq_line = self._rq_line
            k_due = rq_line[0][0] if rq_line else K_NEVER
            e_type, e_fast, e_val = self._rq_act[:3]
        else:
            k_due = K_NEVER
            e_type, e_fast, e_val = rq_type, rq_fast, rq_val

        has_m, has_bl, n_bl = mnt is not None, bool(bl), -bl     # (bools: cheaper tests per step)
        has_kiss, has_touch = bool(acl_kiss), bool(cl_touch)
        seg_lo, seg_hi = 1.0, 0.0         # the engine curves' segment of the last step (none yet)
        isc_rest = Kp > 0.0 and Ki > 0.0 and isc_max >= 0.0     # the PI rests at 0 above idle
        for _ in range(steps):
            # ======== engine and its ECU
            if k >= k_due:
                # ECU dead time: it acts on the newest request whose delay has passed
                self._take_request(k)
                rq_line = self._rq_line
                k_due = rq_line[0][0] if rq_line else K_NEVER
                e_type, e_fast, e_val = self._rq_act[:3]
            x = we * inv_dw
            if not seg_lo <= x < seg_hi:
                # the speed left the last step's segment of the engine curves
                if x < 0.0:
                    x = 0.0
                i = int(x)
                if i > imax:
                    i = imax
                seg_lo = float(i)
                seg_hi = seg_lo + 1.0 if i < imax else 1e300
                fl_i, dfl_i, ml_i, dml_i = fl[i], dfl[i], ml[i], dml[i]
            x -= seg_lo                                        # (the same number as x - i)
            e_max = fl_i + dfl_i * x                           # full-load curve
            e_min = ml_i + dml_i * x                           # motoring curve (< 0)
            if stalled:
                # a stalled engine is friction only: the motoring curve against the
                # rotation, static friction of the same size at zero speed
                T_drv = T_air = I_isc = 0.0
                interv = 0
                interv_fast = False
                e_lim = LIM_NONE
                sg = 1.0 if we > 0.0 else (-1.0 if we < 0.0 else m_e)
                T_ecu = (e_min if e_min < -cap_es else -cap_es) * sg
            else:
                T_ped = e_min + pf * (e_max - e_min)            # pedal-to-torque map
                if we > w_idle and I_isc == 0.0 and isc_rest:
                    # above idle with the integrator at its lower stop the PI's output
                    # stays at 0 (plant.engine.idle_pi gives exactly this)
                    I_isc = 0.0
                    T_isc = e_min + 0.0
                else:
                    I_isc, u = idle_pi(I_isc, w_idle - we, Kp, Ki, dt, isc_max)   # idle speed control
                    T_isc = e_min + u
                T_drv = T_ped if T_ped > T_isc else T_isc
                # torque intervention (type, value, path)
                e_lim = LIM_NONE
                if e_type == TQ_NONE:
                    # none: the air path follows the driver, the spark path cuts nothing
                    # (Engine.step with fast_t = 1e9: no spark limit, tgt = T_air)
                    interv = 0
                    interv_fast = False
                    air_t = T_drv
                    if air_t > e_max:
                        air_t = e_max
                        e_lim = LIM_FULL_LOAD
                    elif air_t < e_min:
                        air_t = e_min
                        e_lim = LIM_MOTORING
                    T_air += (air_t - T_air) * a_air            # slow air path, first order
                    if _settle:
                        T_air = air_t
                    tgt = T_air
                else:
                    if e_type == TQ_LIMIT_DOWN:
                        tq = e_val if e_val < T_drv else T_drv
                        interv = 1 if e_val < T_drv else 0
                    elif e_type == TQ_RAISE:
                        tq = e_val if e_val > T_drv else T_drv
                        interv = 2 if e_val > T_drv else 0
                    else:
                        tq = e_val
                        interv = 3
                    if e_fast:
                        # spark path: the air keeps the driver's charge (or more), spark cuts
                        air_t = T_drv if e_type == TQ_LIMIT_DOWN else (e_val if e_val > T_drv else T_drv)
                        fast_t = tq
                    else:
                        air_t = tq
                        fast_t = 1e9
                    interv_fast = e_fast and interv != 0
                    if air_t > e_max:
                        air_t = e_max
                        e_lim = LIM_FULL_LOAD
                    elif air_t < e_min:
                        air_t = e_min
                        e_lim = LIM_MOTORING
                    T_air += (air_t - T_air) * a_air            # slow air path, first order
                    if _settle:
                        T_air = air_t
                    if fast_t < T_air - spark_auth:             # spark retard authority
                        fast_t = T_air - spark_auth
                        e_lim = LIM_SPARK
                    tgt = T_air if T_air < fast_t else fast_t   # spark can only reduce
                if tgt < T_isc and we < w_idle_gov:             # idle governor has priority
                    tgt = T_isc
                    e_lim = LIM_IDLE
                # rev limiter (fuel cut with hysteresis)
                if rev_cut:
                    if we < w_rev_lo:
                        rev_cut = False
                elif we > w_rev:
                    rev_cut = True
                    events.append(Event(k * dt, "rev_limit", "engine", we * RPM))
                if rev_cut:
                    tgt = e_min
                    e_lim = LIM_FUEL_CUT
                if tgt > e_max:
                    tgt = e_max
                    e_lim = LIM_FULL_LOAD
                elif tgt < e_min:
                    tgt = e_min
                    e_lim = LIM_MOTORING
                T_ecu += (tgt - T_ecu) * a_fast                 # fast (spark) path
                if _settle:
                    T_ecu = tgt
            T_e = T_ecu

            # ======== actuators
            if not cl_frozen:
                cap_cl += (cl_tgt - cap_cl) * a_cl               # main clutch capacity lag
            if not p_frozen:
                p_acl += (p_tgt - p_acl) * a_acl                 # ACL pressure lag
            # true torque (plant.tolerances, plant.friction): the nominal torque of the
            # pressure past the true kiss point, times the true friction over the nominal one
            # (ACL at this step's slip and pack temperature, main clutch at its temperature)
            if p_acl > p_kiss:
                cap_n = k_acl * (p_acl - p_kiss)
                if has_kiss:                                     # true kiss point
                    cap_n = _offset(cap_n, acl_kiss)
                if wet_row is None:
                    wet_row = wet.row(th_a.T)
                f_a = slip_lookup(wet_row, wp - tV * ws)
                cap_a = cap_n * f_a                              # sliding
                cap_s = cap_n * wet_row[0] * acl_static          # stuck (f_s)
            else:
                cap_a = cap_s = 0.0
            cap_ct = (_offset(cap_cl, cl_touch) if has_touch else cap_cl) * f_c   # true CL capacity
            # ======== tyre forces (explicit: the state at the start of the step)
            if slip:
                v = wV * R
                DFzd = DFzd0 + DdFzd * a_v                             # dynamic load transfer (x D)
                DFzn = DFzn0 - DdFzd * a_v
                if DFzd < 0.0:
                    DFzd = 0.0
                if DFzn < 0.0:
                    DFzn = 0.0
                # magic formula of the transient slip (plant.tyres.Tyre.force, inlined),
                # and the slope share r of the relaxation length (Tyre.slope_share)
                x = kB * ud
                p_ = x - tE * (x - _atan(x))
                q_ = tC * _atan(p_)
                rd = _cos(q_) / (1.0 + p_ * p_) * (tE1 + tE / (1.0 + x * x))
                y = kB * un
                s_ = y - tE * (y - _atan(y))
                t_ = tC * _atan(s_)
                rn = _cos(t_) / (1.0 + s_ * s_) * (tE1 + tE / (1.0 + y * y))
                if n_vlow < v < v_low:
                    # the tread damper at low speed acts on the force's slip only
                    wl = 0.5 * (1.0 + _cos(pi_vl * v)) * t_d
                    x += kB * wl * (R * ww - v)
                    y += kB * wl * (R * wN - v)
                    q_ = tC * _atan(x - tE * (x - _atan(x)))
                    t_ = tC * _atan(y - tE * (y - _atan(y)))
                Fd = DFzd * _sin(q_)
                Fn = DFzn * _sin(t_)
                X_d = Fd * R                                           # at the driven wheels
                T_aero = k_aero * wV * (wV if wV > 0.0 else -wV)
            # ======== torques of the non-rigid elements and the rigid clusters
            broke = 0                     # elements that broke away in this step (bits CL, ACL, W, E)
            if one and not (tie or e_stuck or w_stuck or any_blk):
                if topo is not topo_fast:
                    topo_fast = topo
                    hS, hW, g_sd = self._clusters.shaft(topo)
                    r1_f = r1_one
                    if has_m:
                        r1_f = r1_one + mb1
                        g_sd = 1.0 / (1.0 - q_ds * r1_f)
                # ---- driving: E, P and S one rigid cluster (CL locked, a gear engaged or
                # the ACL locked), W the other behind the compliant half-shaft, nothing held
                # and no blocker. The same arithmetic as the general solve below, without
                # its cluster indices; anything that changes a mode (a break-away, a stick)
                # leaves it to the general solve, which does the step again from the start.
                TE = T_e
                if slip:
                    TW = -X_d
                else:
                    T_aero = k_aero * ww * (ww if ww > 0.0 else -ww)
                    TW = -T_grade - T_aero
                if acl_lk:
                    TP = TS = 0.0
                else:
                    s = wp - tV * ws                            # ACL slip, eq. 4 (rad/s)
                    sg = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else m_acl)
                    T_a = cap_a * sg + acl_drag * s
                    TP = 0.0 - T_a
                    TS = tV * T_a
                Tsyn0 = Tsyn1 = 0.0
                sg = 1.0 if ww > 0.0 else (-1.0 if ww < 0.0 else m_w)
                T_wf = cap_w * sg
                TW -= T_wf
                t2 = TS + TP * kP + TE * kE
                r0 = ws * itf - ww + t2 * hS - TW * hW
                r1 = r1_f
                if has_m:
                    r0 += (b_w - m_h * m_k * b_phi) / m_D      # the block's roll in series
                if has_bl:
                    if th > bl or th < n_bl:
                        za = th - bl if th > bl else th + bl
                        T_sd = (k_ds * za + q_ds * r0) * g_sd
                        rel_m = r0 + r1 * T_sd
                        x = th + rel_m * dt
                        if x > bl if za > 0.0 else x < n_bl:
                            Td = c_ds * rel_m
                        else:
                            T_sd, Td, rel_m = backlash_torque(th, r0, r1, dt, k_ds, c_ds, bl)
                    elif n_bl <= th + r0 * dt <= bl:
                        T_sd = Td = 0.0
                        rel_m = r0
                    else:
                        T_sd, Td, rel_m = backlash_torque(th, r0, r1, dt, k_ds, c_ds, bl)
                else:
                    T_sd = (k_ds * th + q_ds * r0) * g_sd
                    rel_m = r0 + r1 * T_sd
                    Td = c_ds * rel_m
                A2 = (t2 - T_sd * itf) * i2
                aE = kE * A2
                aP = kP * A2
                aS = A2
                aW = (TW + T_sd) * i3
                Tla = TE - J_E * aE                              # torque the locked CL carries
                T_cl = Tla
                lim = cap_ct * cl_static
                Tlb = Tla + TP - J_P * aP                        # torque of the rigid P-S link
                if acl_lk:
                    T_a = Tlb
                    Tgi = 0.0
                    ok = -lim <= Tla <= lim and -cap_s <= Tlb <= cap_s
                else:
                    Tgi = Tlb                                    # T_gi (eq. 5, 9), primary side
                    ok = -lim <= Tla <= lim
                if ok and not _settle:
                    if not acl_lk and cap_a > 1e-3:
                        s = wp - tV * ws
                        s1 = s + (aP - tV * aS) * dt
                        if s * s1 <= 0.0 and sticks(s, s1, m_acl, True):
                            ok = False
                    if cap_w > 0.0:
                        s1 = ww + aW * dt
                        if ww * s1 <= 0.0 and sticks(ww, s1, m_w, True):
                            ok = False
                    if stalled:
                        s1 = we + aE * dt
                        if we * s1 <= 0.0 and sticks(we, s1, m_e, True):
                            ok = False
            elif direct and cE == 0 and cS == 2 and not (tie or e_stuck or any_blk):
                # ---- the CL slipping or open (E alone), P alone (neutral) or with S (a gear
                # or the ACL locked), W behind the compliant half-shaft, free or held: the
                # general solve's arithmetic for this case, in the same order (the same
                # numbers); a mode change leaves it to the general solve as above
                TE = T_e
                TP = 0.0
                TS = 0.0
                if slip:
                    TW = -X_d
                else:
                    T_aero = k_aero * ww * (ww if ww > 0.0 else -ww)
                    TW = -T_grade - T_aero
                s = we - wp
                sg = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else m_cl)
                T_cl = cap_ct * sg
                TE -= T_cl
                TP += T_cl
                if not acl_lk:
                    s = wp - tV * ws                            # ACL slip, eq. 4 (rad/s)
                    sg = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else m_acl)
                    T_a = cap_a * sg + acl_drag * s
                    TP -= T_a
                    TS += tV * T_a
                Tsyn0 = Tsyn1 = 0.0
                if not w_stuck:
                    sg = 1.0 if ww > 0.0 else (-1.0 if ww < 0.0 else m_w)
                    T_wf = cap_w * sg
                    TW -= T_wf
                t2 = 0.0 + TS * kS
                if cP == 2:
                    t2 += TP * kP
                    t1 = 0.0
                else:
                    t1 = 0.0 + TP * kP
                t0 = 0.0 + TE * kE
                if w_stuck:
                    r0 = ws / tf - ww + 0.5 * dt * (t2 * i2 / tf - 0.0)
                    r1 = -0.5 * dt * (i2 / (tf * tf) + 0.0)
                else:
                    r0 = ws / tf - ww + 0.5 * dt * (t2 * i2 / tf - TW * i3)
                    r1 = -0.5 * dt * (i2 / (tf * tf) + i3)
                if has_m:
                    r0 += (b_w - m_h * m_k * b_phi) / m_D
                    r1 += mb1
                if has_bl:
                    if th > bl or th < n_bl:
                        za = th - bl if th > bl else th + bl
                        T_sd = (k_ds * za + q_ds * r0) / (1.0 - q_ds * r1)
                        rel_m = r0 + r1 * T_sd
                        x = th + rel_m * dt
                        if x > bl if za > 0.0 else x < n_bl:
                            Td = c_ds * rel_m
                        else:
                            T_sd, Td, rel_m = backlash_torque(th, r0, r1, dt, k_ds, c_ds, bl)
                    elif n_bl <= th + r0 * dt <= bl:
                        T_sd = Td = 0.0
                        rel_m = r0
                    else:
                        T_sd, Td, rel_m = backlash_torque(th, r0, r1, dt, k_ds, c_ds, bl)
                else:
                    T_sd = (k_ds * th + q_ds * r0) / (1.0 - q_ds * r1)
                    rel_m = r0 + r1 * T_sd
                    Td = c_ds * rel_m
                t2 -= T_sd / tf
                TW += T_sd
                aE = kE * (t0 * i0)
                A2 = t2 * i2
                aP = kP * (A2 if cP == 2 else t1 * i1)
                aS = kS * A2
                ok = True
                if w_stuck:
                    aW = 0.0
                    T_wf = -TW                                  # the wheels held
                    ok = -cap_w <= TW <= cap_w
                else:
                    aW = TW * i3
                Tla = 0.0
                if cP == 2:
                    Tlb = Tla + TP - J_P * aP                    # torque of the rigid P-S link
                    if acl_lk:
                        T_a = Tlb
                        Tgi = 0.0
                        ok = ok and -cap_s <= Tlb <= cap_s
                    else:
                        Tgi = Tlb                                # T_gi (eq. 5, 9), primary side
                else:
                    Tgi = 0.0
                if ok and not _settle:
                    if cap_ct > 1e-3:
                        s = we - wp
                        s1 = s + (aE - aP) * dt
                        if s * s1 <= 0.0 and sticks(s, s1, m_cl, True):
                            ok = False
                    if not acl_lk and cap_a > 1e-3:
                        s = wp - tV * ws
                        s1 = s + (aP - tV * aS) * dt
                        if s * s1 <= 0.0 and sticks(s, s1, m_acl, True):
                            ok = False
                    if not w_stuck and cap_w > 0.0:
                        s1 = ww + aW * dt
                        if ww * s1 <= 0.0 and sticks(ww, s1, m_w, True):
                            ok = False
                    if stalled:
                        s1 = we + aE * dt
                        if we * s1 <= 0.0 and sticks(we, s1, m_e, True):
                            ok = False
            else:
                ok = False
            if not ok:
                # ---- the general solve: any topology, held clusters, mode changes
                for _it in range(20):
                    TE = 0.0 if e_stuck else T_e
                    TP = 0.0
                    TS = 0.0
                    if slip:
                        TW = -X_d                                          # grade and drag act on V
                    else:
                        T_aero = k_aero * ww * (ww if ww > 0.0 else -ww)
                        TW = -T_grade - T_aero
                    if not cl_lk:
                        s = we - wp
                        sg = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else m_cl)
                        T_cl = cap_ct * sg
                        TE -= T_cl
                        TP += T_cl
                    if not acl_lk and not tie:
                        s = wp - tV * ws                            # ACL slip, eq. 4 (rad/s)
                        sg = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else m_acl)
                        T_a = cap_a * sg + acl_drag * s
                        TP -= T_a
                        TS += tV * T_a
                    if blk[0]:
                        tj = tau[blk[0] - 1]
                        d = wp / tj - ws
                        Tsyn0 = Fc[0] if d > 0.0 else (-Fc[0] if d < 0.0 else 0.0)
                        TS += Tsyn0                                 # eq. 10, 11
                        TP -= Tsyn0 / tj
                    else:
                        Tsyn0 = 0.0
                    if blk[1]:
                        tj = tau[blk[1] - 1]
                        d = wp / tj - ws
                        Tsyn1 = Fc[1] if d > 0.0 else (-Fc[1] if d < 0.0 else 0.0)
                        TS += Tsyn1
                        TP -= Tsyn1 / tj
                    else:
                        Tsyn1 = 0.0
                    # wheel friction (rolling + brakes) when sliding
                    if not w_stuck:
                        sg = 1.0 if ww > 0.0 else (-1.0 if ww < 0.0 else m_w)
                        T_wf = cap_w * sg
                        TW -= T_wf
                    Tc[0] = Tc[1] = Tc[2] = 0.0
                    Tc[3] = TW
                    Tc[cS] += TS * kS
                    Tc[cP] += TP * kP
                    Tc[cE] += TE * kE
                    if comp:
                        # half-shaft spring and damper, implicit midpoint (trapezoidal) rule:
                        # T = k_ds (theta + rel_mid dt / 2) + c_ds rel_mid with the mid-step twist
                        # rate rel_mid of this step, so its work equals the change of the spring's
                        # potential energy plus the damper's loss exactly. rel_mid is affine in T
                        # (the clusters S and W are distinct here, kS = 1); held clusters
                        # (tie-up, stuck wheels, stuck engine) do not move.
                        free_S = not ((tie and cP == cS) or (e_stuck and cE == cS))
                        rel = ws / tf - ww
                        r0 = rel + 0.5 * dt * ((Tc[cS] * ic[cS] if free_S else 0.0) / tf
                                               - (0.0 if w_stuck else Tc[3] * ic[3]))
                        r1 = -0.5 * dt * ((ic[cS] / (tf * tf) if free_S else 0.0)
                                          + (0.0 if w_stuck else ic[3]))
                        if has_m:
                            # the block rolls with -T_sd on it: its mean speed b0 + b1 T_sd adds to
                            # the shaft's inboard end (plant.mount.Mount.series)
                            r0 += (b_w - m_h * m_k * b_phi) / m_D
                            r1 += mb1
                        if has_bl:
                            # dead band +-bl in the twist (plant.driveline.backlash_torque; its
                            # first trial, the step that stays on its flank or in the gap, here)
                            if th > bl or th < n_bl:
                                za = th - bl if th > bl else th + bl
                                T_sd = (k_ds * za + q_ds * r0) / (1.0 - q_ds * r1)
                                rel_m = r0 + r1 * T_sd
                                x = th + rel_m * dt
                                if x > bl if za > 0.0 else x < n_bl:
                                    Td = c_ds * rel_m
                                else:
                                    T_sd, Td, rel_m = backlash_torque(th, r0, r1, dt, k_ds, c_ds, bl)
                            elif n_bl <= th + r0 * dt <= bl:
                                T_sd = Td = 0.0
                                rel_m = r0
                            else:
                                T_sd, Td, rel_m = backlash_torque(th, r0, r1, dt, k_ds, c_ds, bl)
                        else:
                            T_sd = (k_ds * th + q_ds * r0) / (1.0 - q_ds * r1)
                            rel_m = r0 + r1 * T_sd
                            Td = c_ds * rel_m
                        Tc[cS] -= T_sd / tf
                        Tc[3] += T_sd
                    A[0] = Tc[0] * ic[0]
                    A[1] = Tc[1] * ic[1]
                    A[2] = Tc[2] * ic[2]
                    A[3] = Tc[3] * ic[3]
                    if tie:
                        # tie-up: ACL pressed with a gear engaged and the shafts at rest
                        # (its slip omega_s (tau_i - tau_V) is zero): it holds the cluster
                        kt = kS * (rb - tV)
                        cap_t = cap_s * kt
                        if cP == 3:
                            cap_t = cap_t + cap_w if w_stuck else cap_t
                        hold = Tc[cP]
                        d = breaks_away(hold, cap_t)
                        if d or not g:
                            tie = False
                            m_acl = 1.0 if hold > 0.0 else -1.0
                            broke |= 2
                            if cP == 3:
                                w_stuck = False
                                m_w = m_acl
                            continue
                        A[cP] = 0.0
                        if cP == 3:
                            T_wf = -max(-cap_w, min(cap_w, hold))   # wheels hold first, the ACL the rest
                            T_a = (hold + T_wf) / kt
                        else:
                            T_a = hold / kt
                    if w_stuck and not (tie and cP == 3):
                        hold = Tc[3]
                        d = 0.0 if -cap_w <= hold <= cap_w else breaks_away(hold, cap_w)
                        if d:
                            w_stuck = False                         # vehicle breaks away
                            m_w = d
                            broke |= 4
                            continue
                        A[3] = 0.0
                        T_wf = -hold
                    if e_stuck:
                        if cE == 3:
                            e_stuck = False                         # held (or not) with the wheels
                            m_e = 0.0
                            continue
                        hold = Tc[cE] / kE                          # torque at the crank to hold still
                        d = breaks_away(hold, cap_e)
                        if d:
                            e_stuck = False                         # a stopped engine is turned over
                            m_e = d
                            broke |= 8
                            T_e = -cap_e * m_e
                            continue
                        A[cE] = 0.0
                        T_e = TE = -hold
                    aE = kE * A[cE]
                    aP = kP * A[cP]
                    aS = kS * A[cS]
                    aW = A[3]
                    if cl_lk:
                        Tla = TE - J_E * aE                          # torque the locked CL carries
                        T_cl = Tla
                        lim = cap_ct * cl_static
                        d = 0.0 if -lim <= Tla <= lim else breaks_away(Tla, lim)
                        if d:
                            cl_lk = False                           # break-away
                            m_cl = d
                            broke |= 1
                            events.append(Event(k * dt, "break_away", "CL", Tla))
                            topo = topo_of(cl_lk, g or acl_lk, rb, c_rigid)
                            cE, cP, cS, kE, kP, kS, i0, i1, i2, i3, one, r1_one = topo
                            ic[0] = i0; ic[1] = i1; ic[2] = i2; ic[3] = i3
                            continue
                    else:
                        Tla = 0.0
                    if g or acl_lk:
                        Tlb = Tla + TP - J_P * aP                    # torque of the rigid P-S link
                        if acl_lk:
                            T_a = Tlb
                            lim = cap_s
                            d = 0.0 if -lim <= Tlb <= lim else breaks_away(Tlb, lim)
                            if d:
                                acl_lk = False
                                m_acl = d
                                broke |= 2
                                events.append(Event(k * dt, "break_away", "ACL", Tlb))
                                topo = topo_of(cl_lk, g, rb, c_rigid)
                                cE, cP, cS, kE, kP, kS, i0, i1, i2, i3, one, r1_one = topo
                                ic[0] = i0; ic[1] = i1; ic[2] = i2; ic[3] = i3
                                continue
                            Tgi = 0.0
                        else:
                            Tgi = Tlb                                # T_gi (eq. 5, 9), primary side
                    else:
                        Tgi = 0.0
                    if not _settle and _it < 19:
                        # a sliding friction element whose torque would reverse its slip within
                        # this step (or, at zero slip, drive it against the direction it slides
                        # in) sticks now (its slip crosses zero inside the step; Modelica
                        # PartialFriction: forward/backward sliding -> stuck): momentum-conserving
                        # merge at the start of the step, the kinetic energy of the slip booked as
                        # the element's loss, then the stuck mode is solved again (it breaks away
                        # there if it cannot hold). Friction never does positive work.
                        ev = 0
                        if not cl_lk and cap_ct > 1e-3:
                            s = we - wp
                            s1 = s + (aE - aP) * dt
                            if s * s1 <= 0.0 and sticks(s, s1, m_cl, not broke & 1):
                                ev = 1
                        if not ev and not acl_lk and not tie and cap_a > 1e-3:
                            s = wp - tV * ws
                            s1 = s + (aP - tV * aS) * dt
                            if s * s1 <= 0.0 and sticks(s, s1, m_acl, not broke & 2):
                                ev = 2
                        if not ev and not w_stuck and cap_w > 0.0:
                            s1 = ww + aW * dt
                            if ww * s1 <= 0.0 and sticks(ww, s1, m_w, not broke & 4):
                                ev = 3
                        if not ev and stalled and not e_stuck and cE != 3:
                            s1 = we + aE * dt
                            if we * s1 <= 0.0 and sticks(we, s1, m_e, not broke & 8):
                                ev = 4
                        if not ev and (blk[0] or blk[1]):
                            for r in (0, 1):
                                if blk[r]:
                                    tj = tau[blk[r] - 1]
                                    s = wp / tj - ws                # cone slip (eq. 10)
                                    s1 = s + (aP / tj - aS) * dt
                                    if s * s1 <= 0.0 and sticks(s, s1, 0.0, False):
                                        ev = 5 + r
                                        break
                        if ev:
                            if ev >= 5:
                                # the cone synchronises within this step: the blocker ring
                                # indexes through and the gear engages now
                                r = ev - 5
                                jb = blk[r]
                                blk[r] = 0
                                any_blk = bool(blk[0] or blk[1])
                                if acl_lk:
                                    acl_lk = False
                                    events.append(Event((k + 1) * dt, "unlock_tieup", "ACL", jb))
                                g = jb
                                rb = tau[jb - 1]
                                rails_idle = False
                                events.append(Event((k + 1) * dt, "engage", "rail12" if r == 0 else "rail34", jb))
                            elif ev == 1:
                                cl_lk = True
                                m_cl = 0.0
                                events.append(Event((k + 1) * dt, "lock_up", "CL", cap_ct))
                            elif ev == 2 and g:
                                tie = True                          # shafts to rest, ACL in gear
                                m_acl = 0.0
                                if cP == 3:
                                    w_stuck = True
                                    m_w = 0.0
                                events.append(Event((k + 1) * dt, "lock_up", "ACL_tieup", cap_a))
                            elif ev == 2:
                                acl_lk = True
                                m_acl = 0.0
                                rb = tV
                                events.append(Event((k + 1) * dt, "lock_up", "ACL", cap_a))
                            elif ev == 3:
                                w_stuck = True                      # the vehicle comes to rest
                                m_w = 0.0
                            else:
                                e_stuck = True                      # the stalled engine comes to rest
                                m_e = 0.0
                            topo = topo_of(cl_lk, g or acl_lk, rb, c_rigid)
                            cE, cP, cS, kE, kP, kS, i0, i1, i2, i3, one, r1_one = topo
                            ic[0] = i0; ic[1] = i1; ic[2] = i2; ic[3] = i3
                            wv = [we, wp, ws, ww]
                            lost = _merge(J, topo, wv, w_stuck, tie, e_stuck)
                            we, wp, ws, ww = wv
                            if ev >= 5:
                                E_syn += lost
                            elif ev == 1:
                                E_cl += lost
                            elif ev == 2:
                                E_acl += lost
                            elif ev == 3:
                                E_brk += lost * share_brake
                                E_roll += lost * (1.0 - share_brake)
                            else:
                                E_e -= lost                         # absorbed by engine friction
                            continue
                    break
                else:
                    raise RuntimeError(f"plant: the friction modes did not settle in 20 iterations at t={k * dt:.3f} s")
            if _settle:
                break

            # ======== semi-implicit Euler
            ww_n = ww + aW * dt
            ws_n = kS * ww_n if cS == 3 else ws + aS * dt
            wp_n = rb * ws_n if g or acl_lk else wp + aP * dt
            we_n = wp_n if cl_lk else we + aE * dt
            # ---- power bookkeeping with mid-step speeds (eq. 12-15)
            mE = 0.5 * (we + we_n)
            mP = 0.5 * (wp + wp_n)
            mS = 0.5 * (ws + ws_n)
            mW = 0.5 * (ww + ww_n)
            P_e = T_e * mE
            S_e += P_e
            S_e_abs += P_e if P_e > 0.0 else -P_e
            P_d = 0.0
            if not cl_lk:
                pd = T_cl * (mE - mP)
                E_cl += pd * dt
                P_d += pd
            if not acl_lk:
                pd = T_a * (mP - tV * mS)
                E_acl += pd * dt
                P_d += pd
                P_s = tV * T_a * mS
            else:
                P_s = tV * T_a * mS
            if any_blk:
                if blk[0]:
                    pd = Tsyn0 * (mP / tau[blk[0] - 1] - mS)
                    E_syn += pd * dt
                    P_d += pd
                    P_s += Tsyn0 * mS
                if blk[1]:
                    pd = Tsyn1 * (mP / tau[blk[1] - 1] - mS)
                    E_syn += pd * dt
                    P_d += pd
                    P_s += Tsyn1 * mS
            if g:
                P_s += Tgi * rb * mS
            S_s += P_s
            if comp:
                if has_m:
                    w_b = (b_w - m_h * (m_k * b_phi + T_sd)) / m_D  # the block's mean speed
                    b_phi0 = b_phi
                    b_phi = b_phi + w_b * dt
                    b_w = 2.0 * w_b - b_w
                    S_b += w_b * w_b                            # the mounts' damper: c w^2 per step
                rel_mid = mS / tf + w_b - mW                    # the half-shaft's mid-step twist rate
                S_damp += Td * rel_mid
            if slip:
                # non-driven axle: its tyre and its friction (rolling + brakes), which holds
                # it at rest up to its capacity and stops it within the step it would reverse
                T_on = -Fn * R
                if cap_nw > 0.0:
                    if wN != 0.0:
                        T_fn = -cap_nw if wN > 0.0 else cap_nw
                        wN_n = wN + (T_on + T_fn) * dt_Jn
                        if wN_n * wN <= 0.0:
                            T_h = -(J_n * wN / dt + T_on)
                            if -cap_nw <= T_h <= cap_nw:
                                T_fn = T_h
                                wN_n = 0.0
                    elif -cap_nw <= T_on <= cap_nw:
                        T_fn = -T_on
                        wN_n = 0.0
                    else:
                        T_fn = -cap_nw if T_on > 0.0 else cap_nw
                        wN_n = (T_on + T_fn) * dt / J_n
                else:
                    T_fn = 0.0
                    wN_n = wN + T_on * dt / J_n
                # the vehicle: both tyres' forces against drag and grade
                aV = (X_d - T_on - T_grade - T_aero) / J_V
                wV_n = wV + aV * dt
                mV = 0.5 * (wV + wV_n)
                mN = 0.5 * (wN + wN_n)
                S_tyre += X_d * (mW - mV) - T_on * (mN - mV)  # slip loss (+ tread deflection)
                S_aero += T_aero * mV
                S_v += mV
                S_nw -= T_fn * mN
                # deflections (plant.tyres.Tyre.deflect, inlined): the relaxation length
                # sigma0 r with r the curve's slope over its slope at zero slip (at least
                # r_min), the decay implicitly
                v_n = wV_n * R
                av = r_sig * (v_n if v_n > 0.0 else -v_n)
                r = rd if rd > r_min else r_min
                ud = (ud * r + (R * ww_n - v_n) * dt) / (r + av)
                r = rn if rn > r_min else r_min
                un = (un * r + (R * wN_n - v_n) * dt) / (r + av)
                if ud > u_max:
                    ud = u_max
                elif ud < n_umax:
                    ud = n_umax
                if un > u_max:
                    un = u_max
                elif un < n_umax:
                    un = n_umax
                wV, wN = wV_n, wN_n
                a_v = aV * R
            else:
                S_aero += T_aero * mW
                S_v += mW
            if not w_stuck:
                S_w += T_wf * mW
            if comp:
                th += rel_mid * dt                              # trapezoidal twist: energy-consistent

            # ---- synchronisation within the tolerance (the cone's zero crossing is the
            # stick test above): the blocker ring indexes through, the gear engages;
            # a momentum-conserving merge, its loss booked to the cone
            if any_blk:
                for r in (0, 1):
                    jb = blk[r]
                    if jb:
                        tj = tau[jb - 1]
                        d1 = wp_n / tj - ws_n
                        d0 = d_prev[r]
                        if (d0 > 0.0 and d1 <= 0.0) or (d0 < 0.0 and d1 >= 0.0) or (-sync_tol < d1 < sync_tol and holds[r]):
                            # synchronised: the blocker ring indexes through, the gear engages
                            blk[r] = 0
                            if acl_lk:
                                acl_lk = False
                                events.append(Event((k + 1) * dt, "unlock_tieup", "ACL", jb))
                            g = jb
                            rb = tj
                            topo = topo_of(cl_lk, True, rb, c_rigid)
                            cE, cP, cS, kE, kP, kS, i0, i1, i2, i3, one, r1_one = topo
                            wv = [we_n, wp_n, ws_n, ww_n]
                            E_syn += _merge(J, topo, wv, w_stuck, tie, e_stuck)
                            we_n, wp_n, ws_n, ww_n = wv
                            events.append(Event((k + 1) * dt, "engage", "rail12" if r == 0 else "rail34", jb))
                            rails_idle = False
                            ic[0] = i0; ic[1] = i1; ic[2] = i2; ic[3] = i3
                        else:
                            d_prev[r] = d1
                any_blk = bool(blk[0] or blk[1])
            we = we_n
            wp = wp_n
            ws = ws_n
            ww = ww_n
            k += 1
            if not stalled and we < w_stall:
                stalled = eng.stalled = True
                events.append(Event(k * dt, "stall", "engine", we * RPM))

            # ======== sleeves (only while one moves or blocks)
            if not rails_idle:
                for r in (0, 1):
                    xt = x_tgt[r]
                    if xr[r] == xt and not blk[r]:
                        continue
                    if stuck_rail[r] or v_sl <= 0.0:
                        continue
                    act = rails_move(r, xt, g, acl_lk, abs(Tgi * rb), wp, ws, F, v_sl, holds[r],
                                     events, k * dt)
                    if act == DISENGAGED:
                        g = 0
                        rb = tV
                        dirty = True
                        if tie:
                            # the shafts rest with the ACL stuck at zero slip: without the
                            # gear the tie-up becomes a locked ACL (break-away against its
                            # static capacity from the next step)
                            tie = False
                            acl_lk = True
                            m_acl = 0.0
                    elif act == ENGAGE:
                        jg = rails.jg
                        if acl_lk:
                            acl_lk = False
                            events.append(Event(k * dt, "unlock_tieup", "ACL", jg))
                        g = jg
                        rb = tau[jg - 1]
                        dirty = True
                        topo = topo_of(cl_lk, True, rb, c_rigid)
                        wv = [we, wp, ws, ww]
                        E_syn += _merge(J, topo, wv, w_stuck, tie, e_stuck)
                        we, wp, ws, ww = wv
                        events.append(Event(k * dt, "engage", RAIL_NAMES[r], jg))
                rails_idle = rails.idle(x_tgt)
                any_blk = bool(blk[0] or blk[1])
            if dirty:
                # topology changed through a lock-up, an engagement or a disengagement
                topo = topo_of(cl_lk, g or acl_lk, rb, c_rigid)
                cE, cP, cS, kE, kP, kS, i0, i1, i2, i3, one, r1_one = topo
                ic[0] = i0; ic[1] = i1; ic[2] = i2; ic[3] = i3
                dirty = False
            # ======== clutch temperatures (plant.clutchthermal) every TH_STEPS steps of the
            # run: heated by the loss booked to each clutch since the last thermal step; the
            # gearbox oil cools the ACL's pack; the friction factors follow the temperatures
            if k >= k_th_next:
                n_th = k - k_th
                T_oil = T_amb + (T_oil - T_amb) * oil_decay ** (k - 1 - k_oil)
                k_oil = k - 1
                q_oil = th_a.step(E_acl - E_acl_m, T_oil, n_th)
                th_c.step(E_cl - E_cl_m, T_amb, n_th)
                E_acl_m, E_cl_m, k_th = E_acl, E_cl, k
                k_th_next = k + TH_STEPS
                T_oil += q_oil * heat_share / C_oil
                wet_row = None                                  # looked up when next needed
                f_c = dry_f(th_c.T)

        if k != k_oil:
            T_oil = T_amb + (T_oil - T_amb) * oil_decay ** (k - k_oil)
        # the powers summed over the steps into energies: engine, secondary shaft, half-shaft
        # damper, tyres, drag, grade, the wheels' friction split into brakes and rolling
        E_e += S_e * dt
        E_e_abs += S_e_abs * dt
        E_s += S_s * dt
        E_damp += S_damp * dt
        if has_m:
            e_b = m_c * S_b * dt                        # the mounts' damper loss over the steps
            E_damp += e_b
        E_tyre += S_tyre * dt
        E_aero += S_aero * dt
        E_grd += T_grade * S_v * dt
        pw = S_nw * dt
        E_brk += pw * share_n
        E_roll += pw * (1.0 - share_n)
        pw = S_w * dt
        E_brk += pw * share_brake
        E_roll += pw * (1.0 - share_brake)
        # ---- locals back into the object
        self.k = k
        self.t = k * dt
        self.omega_e, self.omega_p, self.omega_s, self.omega_w, self.theta_ds = we, wp, ws, ww, th
        if slip:
            self.omega_v, self.omega_n, self.u_d, self.u_n = wV, wN, ud, un
            self.F_d, self.F_n = Fd, Fn
        else:
            self.omega_v = self.omega_n = ww
        en.E_tyre = E_tyre
        self.T_e = eng.T_e = T_e
        eng.T_air, eng.I_isc, eng.rev_cut = T_air, I_isc, rev_cut
        eng.T_max, eng.T_min, eng.T_drv, eng.interv, eng.interv_fast, eng.limit = (
            e_max, e_min, T_drv, interv, interv_fast, e_lim)
        self.T_CL_cap, self.p_ACL = cap_cl, p_acl
        self.cl_locked, self.acl_locked, self.w_stuck = cl_lk, acl_lk, w_stuck
        self._m_cl, self._m_acl, self._m_w = m_cl, m_acl, m_w
        self._e_stuck, self._m_e = e_stuck, m_e
        self._tie = tie
        self.g_mech = g
        self.T_oil = T_oil
        self.mu_ACL_f, self.mu_CL_f = f_a, f_c
        self._wet_row = wet_row                 # None: to be looked up when the ACL is next pressed
        self._th_mark = (E_acl_m, E_cl_m, k_th)
        self.T_CL = T_cl
        self.T_ACL = T_a
        self.T_gi = Tgi
        self.T_syn_12, self.T_syn_34 = Tsyn0, Tsyn1
        self.domega_e, self.domega_p, self.domega_s = aE, aP, aS
        self.a_veh = (aV if slip else aW) * R
        self.P_e, self.P_d, self.P_s = P_e, P_d, P_s
        self.P_in = P_e - P_d - P_s                                  # eq. 13
        en.E_e = E_e; en.E_e_abs = E_e_abs; en.E_d_CL = E_cl; en.E_d_ACL = E_acl; en.E_d_syn = E_syn
        en.E_s = E_s; en.E_damping = E_damp; en.E_rolling = E_roll; en.E_brake = E_brk
        en.E_aero = E_aero; en.E_grade = E_grd
        if mnt and b_phi0 is not None:
            mnt.E_damp = b_E + e_b
            # the last step's mount torque and the half-shaft torque it reacted
            mnt.T_m = m_k * (b_phi0 + 0.5 * w_b * dt) + m_c * w_b
            mnt.T_ds = T_sd
        if mnt:
            mnt.phi, mnt.w = b_phi, b_w
        # kinetic and potential energies (Plant._energies, on the locals)
        ke_pt = 0.5 * (J_E * we ** 2 + J_P * wp ** 2 + J_S * ws ** 2)
        if has_m:
            ke_pt += 0.5 * mnt.J * b_w * b_w                      # Mount.kinetic
        en.E_in = ke_pt - en.KE0_pt
        ke_v = 0.5 * J[3] * ww ** 2
        if slip:
            ke_v += 0.5 * J_V * wV ** 2 + 0.5 * J_n * wN ** 2
        en.E_veh = ke_v - en.KE0_veh
        if has_bl:
            z = th - bl if th > bl else (th + bl if th < n_bl else 0.0)   # backlash_energy
            pe = 0.5 * k_ds * z * z
        else:
            pe = 0.5 * k_ds * th ** 2 if comp else 0.0
        if has_m:
            pe += 0.5 * m_k * b_phi * b_phi                       # Mount.potential
        en.E_spring = pe - en.PE0
        self._outputs()
