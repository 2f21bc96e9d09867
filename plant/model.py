"""Hybrid fixed-step model of the ACL-AMT driveline (paper Fig. 1, 3, 5).

Bodies (a chain, left to right):
  E  engine + flywheel, J_e, speed omega_e
  P  primary side (clutch disc, primary shaft, ACL driving disks), J_p, omega_p
  S  secondary shaft (+ idle gears, differential), J_s, omega_s
  W  wheels + vehicle at the wheels, J_W = m R^2 + J_wheels, omega_w
Links:
  a  main clutch CL (E-P, ratio 1): friction clutch, stick/slip (Modelica Rotational
     Clutch logic: locks when the slip crosses zero, breaks away when the torque that
     keeps it locked exceeds the static capacity).
  b  P-S: the engaged gear tau_i (rigid dog teeth), or the ACL locked (= 5th gear,
     ratio tau_V); otherwise the ACL slips (wet friction) and a blocking
     synchroniser cone adds its friction torque (eq. 10, 11).
  c  S-W: half-shaft compliance k_ds, c_ds through tau_f (optional); rigid if off.
  W-ground: rolling resistance + brakes as a friction element (sticks at standstill).
Each step: actuators and engine (first-order lags), torques of the non-rigid
elements, rigid clusters of the chain solved for their accelerations, internal
torques checked against the static capacities (break-away), semi-implicit Euler,
then zero crossings of slip speeds (lock-up / synchronisation / standstill) with a
momentum-conserving merge whose small energy loss is booked to the element.
Power bookkeeping after eq. 12 to 15 in ``Plant.energy``; units SI (T_oil in degC,
n_idle_target in rpm).

This module has no dependency on the CAN layer.
"""
from __future__ import annotations

import math
from collections import namedtuple

from .params import Vehicle, load_vehicle

from dbc.protocol import RAD_S_PER_RPM as RAD_S, RPM_PER_RAD_S as RPM  # noqa: E402

# DBC value tables
TQ_NONE, TQ_LIMIT_DOWN, TQ_RAISE, TQ_EXACT = 0, 1, 2, 3
PATH_SLOW, PATH_FAST = 0, 1
ENG_OFF, ENG_RUNNING, ENG_IDLE_CONTROL, ENG_REV_LIMIT, ENG_STALLED = 0, 1, 2, 3, 4
CL_OPEN, CL_SLIPPING, CL_LOCKED = 0, 1, 2
SLEEVE_NEUTRAL, SLEEVE_LOW, SLEEVE_HIGH = 0, 1, 2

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

Event = namedtuple("Event", "t kind where value")
Event.__doc__ = ("A discrete event: t [s]; kind in {lock_up, break_away, clash, stall, engage, "
                 "disengage, blocker, interlock, rev_limit, unlock_tieup}; where = element "
                 "('CL', 'ACL', 'rail12', 'rail34', 'engine'); value = a number (gear, slip rpm, ...)")

_N_MAP = 256                  # uniform resampling of the engine curves


def _interp(xs, ys, x):
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    for i in range(1, len(xs)):
        if x <= xs[i]:
            f = (x - xs[i - 1]) / (xs[i] - xs[i - 1])
            return ys[i - 1] + f * (ys[i] - ys[i - 1])
    return ys[-1]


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


class Energy:
    """Energy bookkeeping after eq. 12 to 15 [J], integrated with mid-step speeds.

    E_e      engine work, integral of T_e omega_e (eq. 12, 1st term)
    E_in     change of kinetic energy of the powertrain inertias E, P, S (eq. 12, 2nd term)
    E_d_CL, E_d_ACL, E_d_syn  clutch / synchroniser dissipation (eq. 12, 3rd term, eq. 8)
    E_s      work delivered to the secondary shaft by gear, ACL and cones (eq. 13, 14)
    E_veh    change of kinetic energy of vehicle and wheels
    E_spring potential energy change of the half-shafts
    E_damping, E_rolling, E_brake, E_aero, E_grade  losses / work against the road
    residual = E_e - (E_in + E_veh + E_spring + dissipations + road terms); closure()
    is |residual| relative to the energy turned over.
    """

    __slots__ = ("E_e", "E_e_abs", "E_in", "E_d_CL", "E_d_ACL", "E_d_syn", "E_s", "E_veh",
                 "E_spring", "E_damping", "E_rolling", "E_brake", "E_aero", "E_grade",
                 "KE0_pt", "KE0_veh", "PE0")

    def __init__(self):
        for k in self.__slots__:
            setattr(self, k, 0.0)

    @property
    def E_d(self) -> float:
        return self.E_d_CL + self.E_d_ACL + self.E_d_syn

    @property
    def residual(self) -> float:
        return self.E_e - (self.E_in + self.E_veh + self.E_spring + self.E_d + self.E_damping
                           + self.E_rolling + self.E_brake + self.E_aero + self.E_grade)

    def closure(self) -> float:
        """|residual| / energy turned over (engine work or, if larger, the sum of all sinks)."""
        sinks = (abs(self.E_in) + abs(self.E_veh) + abs(self.E_spring) + self.E_d + self.E_damping
                 + self.E_rolling + self.E_brake + self.E_aero + abs(self.E_grade))
        denom = max(self.E_e_abs, sinks, 1e-9)
        return abs(self.residual) / denom

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__slots__ if not k.endswith("0") and k != "PE0"}
        d["E_d"] = self.E_d
        d["residual"] = self.residual
        d["closure"] = self.closure()
        return d


def _topology(J, a, b, rb, c, tf):
    """Clusters of the chain for the rigid links a (CL), b (P-S, ratio rb), c (S-W).

    Returns (cE, cP, cS, kE, kP, kS, invJ0..3): cluster index of each body (W is 3),
    speed ratio of each body to its cluster's reference (rightmost) body, and the
    inverse equivalent inertia of each cluster.
    """
    J_E, J_P, J_S, J_W = J
    Jc = [0.0, 0.0, 0.0, J_W]
    if c:
        cS, kS = 3, tf
    else:
        cS, kS = 2, 1.0
    Jc[cS] += J_S * kS * kS
    if b:
        cP, kP = cS, kS * rb
    else:
        cP, kP = 1, 1.0
    Jc[cP] += J_P * kP * kP
    if a:
        cE, kE = cP, kP
    else:
        cE, kE = 0, 1.0
    Jc[cE] += J_E * kE * kE
    inv = [1.0 / j if j > 0.0 else 0.0 for j in Jc]
    return cE, cP, cS, kE, kP, kS, inv[0], inv[1], inv[2], inv[3]


def _merge(J, topo, w, w_stuck=False, tie=False, e_stuck=False):
    """Momentum-conserving inelastic merge of the speeds w = [E, P, S, W] onto the
    rigid clusters of ``topo``; a cluster held to ground (wheels stuck, ACL tie-up,
    stopped engine) comes to rest. Returns the kinetic energy lost (>= 0)."""
    J_E, J_P, J_S, J_W = J
    cE, cP, cS, kE, kP, kS = topo[:6]
    ke0 = 0.5 * (J_E * w[0] ** 2 + J_P * w[1] ** 2 + J_S * w[2] ** 2 + J_W * w[3] ** 2)
    p = [0.0, 0.0, 0.0, 0.0]
    jj = [0.0, 0.0, 0.0, 0.0]
    for Jb, cb, kb, wb in ((J_E, cE, kE, w[0]), (J_P, cP, kP, w[1]), (J_S, cS, kS, w[2]),
                           (J_W, 3, 1.0, w[3])):
        p[cb] += Jb * kb * wb
        jj[cb] += Jb * kb * kb
    ref = [p[i] / jj[i] if jj[i] > 0 else 0.0 for i in range(4)]
    if w_stuck:
        ref[3] = 0.0
    if tie:
        ref[cP] = 0.0
    if e_stuck:
        ref[cE] = 0.0
    w[0] = kE * ref[cE]
    w[1] = kP * ref[cP]
    w[2] = kS * ref[cS]
    w[3] = ref[3]
    ke1 = 0.5 * (J_E * w[0] ** 2 + J_P * w[1] ** 2 + J_S * w[2] ** 2 + J_W * w[3] ** 2)
    return max(ke0 - ke1, 0.0)


class Plant:
    """The driveline plant. See docs/plant.md and docs/INTERFACES.md ("Plant model")."""

    __slots__ = (
        # configuration
        "vehicle", "dt", "cmd", "driver", "energy", "events", "faults", "fault_params",
        "_J", "_tau", "_tau_V", "_tau_f", "_R", "_comp", "_k_ds", "_c_ds",
        "_fl", "_ml", "_inv_dw", "_imax", "_ped_x", "_ped_y",
        "_a_air", "_a_fast", "_a_cl", "_a_acl", "_w_idle", "_w_idle_cold", "_cold_below",
        "_Kp", "_Ki", "_isc_max", "_w_rev", "_w_rev_lo", "_w_stall",
        "_cl_max", "_cl_static", "_k_acl", "_acl_static", "_p_kiss", "_p_max", "_acl_Tmax",
        "_acl_drag", "_x_blk", "_x_eng", "_x_il", "_v_perN", "_v_max", "_k_cone",
        "_blk_holds_ratio", "_worn", "_sync_tol", "_dog_k", "_th",
        # state
        "k", "t", "omega_e", "omega_p", "omega_s", "omega_w", "theta_ds",
        "T_air", "T_e", "I_isc", "stalled", "rev_cut",
        "T_CL_cap", "p_ACL", "cl_locked", "acl_locked", "w_stuck",
        "_m_cl", "_m_acl", "_m_w", "_e_stuck", "_m_e", "_tie",
        "x_12", "x_34", "_blk", "_d_prev", "_clash_armed", "g_mech", "T_oil",
        # outputs
        "T_e_driver", "T_e_max", "T_e_min", "T_ACL", "T_ACL_cap", "acl_state", "T_CL", "cl_state",
        "v_veh", "a_veh", "engine_state", "interv_state", "gear_engaged", "n_idle_target",
        "T_gi", "T_syn_12", "T_syn_34", "domega_e", "domega_p", "domega_s",
        "P_e", "P_d", "P_s", "P_in",
    )

    def __init__(self, vehicle: Vehicle | None = None, dt: float = 0.001, gear: int = 1,
                 v0: float = 0.0, omega_e0: float | None = None, omega_p0: float | None = None):
        if vehicle is None:
            vehicle = load_vehicle()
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
        self._J = (dl.J_e, dl.J_p, dl.J_s, v.J_wheel_side)
        self._comp = bool(dl.compliance)
        self._k_ds = dl.k_ds
        self._c_ds = dl.c_ds
        # engine curves resampled on a uniform speed grid (O(1) lookup in the step)
        w_top = en.speed_rpm[-1] * RAD_S
        xs = [x * RAD_S for x in en.speed_rpm]
        self._inv_dw = (_N_MAP - 1) / w_top
        self._imax = _N_MAP - 2
        grid = [w_top * i / (_N_MAP - 1) for i in range(_N_MAP)]
        self._fl = [_interp(xs, en.full_load_Nm, g) for g in grid]
        self._ml = [_interp(xs, en.motoring_Nm, g) for g in grid]
        self._ped_x = list(en.pedal)
        self._ped_y = list(en.pedal_fraction)
        self._a_air = 1.0 - math.exp(-dt / en.tau_air_s)
        self._a_fast = 1.0 - math.exp(-dt / en.tau_fast_s)
        self._a_cl = 1.0 - math.exp(-dt / cl.tau_s)
        self._a_acl = 1.0 - math.exp(-dt / acl.tau_s)
        self._w_idle = en.idle_rpm * RAD_S
        self._w_idle_cold = (en.idle_rpm + en.idle_cold_extra_rpm) * RAD_S
        self._cold_below = en.idle_cold_below_C
        self._Kp = en.idle_Kp
        self._Ki = en.idle_Ki
        self._isc_max = en.idle_T_max_Nm
        self._w_rev = en.rev_limit_rpm * RAD_S
        self._w_rev_lo = (en.rev_limit_rpm - en.rev_limit_hyst_rpm) * RAD_S
        self._w_stall = en.stall_rpm * RAD_S
        self._cl_max = cl.T_max_Nm
        self._cl_static = cl.static_factor
        self._k_acl = v.k_ACL                       # Nm/Pa at mu_kinetic
        self._acl_static = acl.mu_static / acl.mu_kinetic
        self._p_kiss = acl.p_kiss_bar * 1e5
        self._p_max = acl.p_max_bar * 1e5
        self._acl_Tmax = acl.T_max_Nm
        self._acl_drag = acl.drag_Nm_s
        self._x_blk = sy.x_blocker_mm * 1e-3
        self._x_eng = sy.x_engaged_mm * 1e-3
        self._x_il = sy.x_interlock_mm * 1e-3
        self._v_perN = sy.v_per_N
        self._v_max = sy.v_max
        sin_a = math.sin(math.radians(sy.cone_half_angle_deg))
        self._k_cone = sy.mu_cone * sy.r_cone_m / sin_a          # cone torque per newton [m]
        # blocking condition: cone torque >= indexing torque of the blocker chamfers
        index = sy.r_blocker_m / math.tan(math.radians(sy.blocker_chamfer_deg))
        self._blk_holds_ratio = self._k_cone / index
        self._worn = sy.worn_factor
        self._sync_tol = sy.sync_tol_rpm * RAD_S
        self._dog_k = sy.dog_mu / sy.dog_radius_m                # N per Nm of tooth torque
        self._th = (th.C_oil_J_K, th.h_W_K, th.T_amb_C, th.acl_heat_share)

    def _initial_state(self, gear, v0, omega_e0, omega_p0) -> None:
        tf, R = self._tau_f, self._R
        self.k = 0
        self.t = 0.0
        self.omega_w = v0 / R
        self.omega_s = self.omega_w * tf
        self.theta_ds = 0.0
        self.x_12 = self.x_34 = 0.0
        self._blk = [0, 0]
        self._d_prev = [0.0, 0.0]
        self._clash_armed = [True, True]
        self.g_mech = 0
        self.acl_locked = False
        self.p_ACL = 0.0
        cmd = self.cmd
        if gear in (1, 2, 3, 4):
            self.g_mech = gear
            x = self._x_eng if gear in (2, 4) else -self._x_eng
            if gear <= 2:
                self.x_12 = x
                cmd.sleeve_target_12 = SLEEVE_LOW if gear == 1 else SLEEVE_HIGH
            else:
                self.x_34 = x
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
        self.stalled = False
        self.rev_cut = False
        self.T_oil = self.vehicle.thermal.T_oil_init_C
        # engine torque states: air path at the driver demand of the initial speed
        T_max, T_min = self._maps(self.omega_e)
        if self.omega_e <= self._w_idle * 1.05:
            self.I_isc = min(-T_min, self._isc_max)   # idle controller holds idle
        else:
            self.I_isc = 0.0
        T_drv = max(T_min, T_min + self.I_isc) if self.omega_e <= self._w_idle * 1.05 else T_min
        self.T_air = T_drv
        self.T_e = T_drv
        self.T_ACL = self.T_CL = self.T_gi = self.T_syn_12 = self.T_syn_34 = 0.0
        self.domega_e = self.domega_p = self.domega_s = 0.0
        self.P_e = self.P_d = self.P_s = self.P_in = 0.0
        self.a_veh = 0.0
        e = self.energy
        e.KE0_pt, e.KE0_veh, e.PE0 = self._energies()
        self._outputs(T_drv, T_max, T_min, 0)

    def start_engine_at_pedal(self) -> None:
        """A run that starts rolling starts in steady state: the air path and the engine
        torque at the driver's demand of the present pedal (not at the motoring torque;
        issue 16, point 6). At idle speed the idle controller's start is kept."""
        if self.stalled or self.omega_e <= self._w_idle * 1.05:
            return
        T_max, T_min = self._maps(self.omega_e)
        pf = _interp(self._ped_x, self._ped_y, min(max(self.driver.pedal, 0.0), 1.0))
        self.T_air = self.T_e = T_min + pf * (T_max - T_min)

    def _maps(self, w):
        """Full-load and motoring torque at engine speed w [rad/s]."""
        x = w * self._inv_dw
        if x < 0.0:
            x = 0.0
        i = int(x)
        if i > self._imax:
            i = self._imax
        f = x - i
        fl, ml = self._fl, self._ml
        return fl[i] + (fl[i + 1] - fl[i]) * f, ml[i] + (ml[i + 1] - ml[i]) * f

    def _energies(self):
        J_E, J_P, J_S, J_W = self._J
        ke_pt = 0.5 * (J_E * self.omega_e ** 2 + J_P * self.omega_p ** 2 + J_S * self.omega_s ** 2)
        ke_v = 0.5 * J_W * self.omega_w ** 2
        pe = 0.5 * self._k_ds * self.theta_ds ** 2 if self._comp else 0.0
        return ke_pt, ke_v, pe

    def _outputs(self, T_drv, T_max, T_min, interv) -> None:
        self.T_e_driver = T_drv
        self.T_e_max = T_max
        self.T_e_min = T_min
        self.interv_state = interv
        self.T_ACL_cap = self._k_acl * max(0.0, self.p_ACL - self._p_kiss)
        self.v_veh = self.omega_w * self._R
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
        self.n_idle_target = (self._w_idle_cold if self.T_oil < self._cold_below else self._w_idle) * RPM
        if self.stalled:
            self.engine_state = ENG_STALLED
        elif self.rev_cut:
            self.engine_state = ENG_REV_LIMIT
        elif self.I_isc > 0.5 and T_drv > self._ped_torque(T_max, T_min) + 0.5:
            self.engine_state = ENG_IDLE_CONTROL
        else:
            self.engine_state = ENG_RUNNING

    def _ped_torque(self, T_max, T_min):
        pf = _interp(self._ped_x, self._ped_y, min(max(self.driver.pedal, 0.0), 1.0))
        return T_min + pf * (T_max - T_min)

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

    def snapshot(self) -> dict:
        """The outputs as a dict (for logs and plots)."""
        names = ("t", "omega_e", "omega_p", "omega_s", "omega_w", "T_e", "T_e_driver", "T_e_max",
                 "T_e_min", "x_12", "x_34", "T_ACL", "T_ACL_cap", "p_ACL", "acl_state", "T_CL",
                 "T_CL_cap", "cl_state", "v_veh", "a_veh", "engine_state", "interv_state",
                 "gear_engaged", "T_oil", "n_idle_target", "T_gi", "T_syn_12", "T_syn_34",
                 "P_e", "P_d", "P_s", "P_in")
        return {n: getattr(self, n) for n in names}

    # ------------------------------------------------------------------ step
    def advance(self, n_steps: int = 1, _settle: bool = False) -> None:
        """Integrate n_steps fixed steps of dt with the present commands and driver."""
        dt = self.dt
        cmd, drv, en, faults, events = self.cmd, self.driver, self.energy, self.faults, self.events
        J_E, J_P, J_S, J_W = self._J
        J = self._J
        tau, tV, tf, R = self._tau, self._tau_V, self._tau_f, self._R
        comp, k_ds, c_ds = self._comp, self._k_ds, self._c_ds
        fl, ml, inv_dw, imax = self._fl, self._ml, self._inv_dw, self._imax
        a_air, a_fast, a_cl, a_acl = self._a_air, self._a_fast, self._a_cl, self._a_acl
        Kp, Ki, isc_max = self._Kp, self._Ki, self._isc_max
        w_rev, w_rev_lo, w_stall = self._w_rev, self._w_rev_lo, self._w_stall
        cl_static, acl_static, k_acl, p_kiss = self._cl_static, self._acl_static, self._k_acl, self._p_kiss
        acl_drag = self._acl_drag
        cap_e = self.vehicle.engine.stalled_friction_Nm
        x_blk, x_eng, x_il, sync_tol, dog_k = self._x_blk, self._x_eng, self._x_il, self._sync_tol, self._dog_k
        C_oil, h_oil, T_amb, heat_share = self._th
        veh = self.vehicle.vehicle

        # ---- inputs constant over this call
        pedal = min(max(drv.pedal, 0.0), 1.0)
        pf = _interp(self._ped_x, self._ped_y, pedal)
        grade = drv.grade
        m_g = veh.mass_kg * veh.g
        T_grade = R * m_g * math.sin(grade)                          # at the wheels
        cap_roll = R * veh.rolling_coeff * m_g * math.cos(grade)
        cap_brake = veh.brake_torque_per_bar * max(drv.brake_pressure, 0.0)
        cap_w = cap_roll + cap_brake
        share_brake = cap_brake / cap_w if cap_w > 0.0 else 0.0
        k_aero = 0.5 * veh.air_density * veh.CdA_m2 * R * R * R    # T_aero = k_aero w|w|
        ignore = "engine_ignores_intervention" in faults
        rq_type = TQ_NONE if ignore else int(cmd.tq_req_type)
        rq_fast = int(cmd.tq_req_path) == PATH_FAST
        rq_val = float(cmd.tq_req_value)
        if "engine_stall" in faults and not self.stalled:
            self.stalled = True
            events.append(Event(self.t, "stall", "engine", self.omega_e * RPM))
        cl_tgt = min(max(float(cmd.T_CL_req), 0.0), self._cl_max)
        cl_frozen = "cl_actuator_stuck" in faults
        if "acl_no_pressure" in faults:
            p_tgt = 0.0
        else:
            p_tgt = self._acl_p_target(float(cmd.T_ACL_req))
        p_frozen = "acl_pressure_stuck" in faults
        F = max(float(cmd.F_shift), 0.0)
        v_sl = min(self._v_max, self._v_perN * F)
        k_cone = self._k_cone
        cone_ok = [k_cone, k_cone]
        holds = [self._blk_holds_ratio >= 1.0, self._blk_holds_ratio >= 1.0]
        for r, name in ((0, "synchro_worn_12"), (1, "synchro_worn_34")):
            if name in faults:
                wf = float(self.fault_params.get(name, {}).get("factor", self._worn))
                cone_ok[r] = k_cone * wf
                holds[r] = self._blk_holds_ratio * wf >= 1.0
        for r, name in ((0, "synchro_glazed_12"), (1, "synchro_glazed_34")):
            if name in faults:
                cone_ok[r] = k_cone * float(self.fault_params.get(name, {}).get("factor", GLAZED_FACTOR))
        Fc = [F * cone_ok[0], F * cone_ok[1]]
        stuck_rail = ["sleeve_stuck_12" in faults, "sleeve_stuck_34" in faults]
        tg12, tg34 = int(cmd.sleeve_target_12), int(cmd.sleeve_target_34)
        x_tgt = [0.0 if tg12 == 0 else (-x_eng if tg12 == 1 else x_eng),
                 0.0 if tg34 == 0 else (-x_eng if tg34 == 1 else x_eng)]

        # ---- state into locals
        k = self.k
        we, wp, ws, ww, th = self.omega_e, self.omega_p, self.omega_s, self.omega_w, self.theta_ds
        T_air, T_e, I_isc = self.T_air, self.T_e, self.I_isc
        stalled, rev_cut = self.stalled, self.rev_cut
        cap_cl, p_acl = self.T_CL_cap, self.p_ACL
        cl_lk, acl_lk, w_stuck = self.cl_locked, self.acl_locked, self.w_stuck
        m_cl, m_acl, m_w = self._m_cl, self._m_acl, self._m_w
        g = self.g_mech
        xr = [self.x_12, self.x_34]
        blk = self._blk
        d_prev = self._d_prev
        armed = self._clash_armed
        T_oil = self.T_oil
        w_idle = self._w_idle_cold if T_oil < self._cold_below else self._w_idle
        E_e = en.E_e; E_e_abs = en.E_e_abs; E_cl = en.E_d_CL; E_acl = en.E_d_ACL; E_syn = en.E_d_syn
        E_s = en.E_s; E_damp = en.E_damping; E_roll = en.E_rolling; E_brk = en.E_brake
        E_aero = en.E_aero; E_grd = en.E_grade
        c_rigid = not comp
        rb = tau[g - 1] if g else tV
        topo = _topology(J, cl_lk, g or acl_lk, rb, c_rigid, tf)
        cE, cP, cS, kE, kP, kS, i0, i1, i2, i3 = topo
        Tc = [0.0, 0.0, 0.0, 0.0]
        A = [0.0, 0.0, 0.0, 0.0]
        e_stuck, m_e = self._e_stuck, self._m_e
        tie = self._tie
        ic = [i0, i1, i2, i3]
        rails_idle = (xr[0] == x_tgt[0] and not blk[0]) and (xr[1] == x_tgt[1] and not blk[1])
        T_max = T_min = T_drv = 0.0
        interv = 0
        T_cl = T_a = Tsyn0 = Tsyn1 = Tgi = 0.0
        aE = aP = aS = aW = 0.0
        P_e = P_d = P_s = 0.0
        steps = 1 if _settle else n_steps
        dirty = False

        for _ in range(steps):
            # ======== engine and its ECU
            x = we * inv_dw
            if x < 0.0:
                x = 0.0
            i = int(x)
            if i > imax:
                i = imax
            f = x - i
            T_max = fl[i] + (fl[i + 1] - fl[i]) * f            # full-load curve
            T_min = ml[i] + (ml[i + 1] - ml[i]) * f            # motoring curve (< 0)
            if stalled:
                T_drv = 0.0
                interv = 0
                T_air = 0.0
                I_isc = 0.0
                # a stalled engine is friction only: the motoring curve against the
                # rotation, static friction of the same size at zero speed (below)
                sgn_e = 1.0 if we > 0.0 else (-1.0 if we < 0.0 else m_e)
                T_e = (T_min if T_min < -cap_e else -cap_e) * sgn_e
            else:
                T_ped = T_min + pf * (T_max - T_min)            # pedal-to-torque map
                e_isc = w_idle - we                             # idle speed control (PI)
                I_isc += Ki * e_isc * dt
                if I_isc < 0.0:
                    I_isc = 0.0
                elif I_isc > isc_max:
                    I_isc = isc_max
                u = Kp * e_isc + I_isc
                if u < 0.0:
                    u = 0.0
                elif u > isc_max:
                    u = isc_max
                T_isc = T_min + u
                T_drv = T_ped if T_ped > T_isc else T_isc
                # torque intervention (type, value, path)
                if rq_type == TQ_NONE:
                    air_t = T_drv
                    fast_t = 1e9
                    interv = 0
                else:
                    if rq_type == TQ_LIMIT_DOWN:
                        tq = rq_val if rq_val < T_drv else T_drv
                        interv = 1 if rq_val < T_drv else 0
                    elif rq_type == TQ_RAISE:
                        tq = rq_val if rq_val > T_drv else T_drv
                        interv = 2 if rq_val > T_drv else 0
                    else:
                        tq = rq_val
                        interv = 3
                    if rq_fast:
                        # spark path: the air keeps the driver's charge (or more), spark cuts
                        air_t = T_drv if rq_type == TQ_LIMIT_DOWN else (rq_val if rq_val > T_drv else T_drv)
                        fast_t = tq
                    else:
                        air_t = tq
                        fast_t = 1e9
                if air_t > T_max:
                    air_t = T_max
                elif air_t < T_min:
                    air_t = T_min
                T_air += (air_t - T_air) * a_air                # slow air path, first order
                if _settle:
                    T_air = air_t
                tgt = T_air if T_air < fast_t else fast_t       # spark can only reduce
                if tgt < T_isc and we < w_idle + 50.0:          # idle governor has priority
                    tgt = T_isc
                # rev limiter (fuel cut with hysteresis)
                if rev_cut:
                    if we < w_rev_lo:
                        rev_cut = False
                elif we > w_rev:
                    rev_cut = True
                    events.append(Event(k * dt, "rev_limit", "engine", we * RPM))
                if rev_cut:
                    tgt = T_min
                if tgt > T_max:
                    tgt = T_max
                elif tgt < T_min:
                    tgt = T_min
                T_e += (tgt - T_e) * a_fast                      # fast (spark) path
                if _settle:
                    T_e = tgt

            # ======== actuators
            if not cl_frozen:
                cap_cl += (cl_tgt - cap_cl) * a_cl               # main clutch capacity lag
            if not p_frozen:
                p_acl += (p_tgt - p_acl) * a_acl                 # ACL pressure lag
            cap_a = k_acl * (p_acl - p_kiss) if p_acl > p_kiss else 0.0
            # ======== torques of the non-rigid elements and the rigid clusters
            for _it in range(5):
                TE = 0.0 if e_stuck else T_e
                TP = 0.0
                TS = 0.0
                T_aero = k_aero * ww * (ww if ww > 0.0 else -ww)
                TW = -T_grade - T_aero
                if not cl_lk:
                    s = we - wp
                    sg = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else m_cl)
                    T_cl = cap_cl * sg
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
                if comp:
                    rel = ws / tf - ww                          # half-shaft twist rate
                    Tk = k_ds * (th + 0.5 * rel * dt)           # spring at the predicted mid-step twist
                    Td = c_ds * rel
                    TS -= (Tk + Td) / tf
                    TW += Tk + Td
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
                A[0] = Tc[0] * ic[0]
                A[1] = Tc[1] * ic[1]
                A[2] = Tc[2] * ic[2]
                A[3] = Tc[3] * ic[3]
                if tie:
                    # tie-up: ACL pressed with a gear engaged and the shafts at rest
                    # (its slip omega_s (tau_i - tau_V) is zero): it holds the cluster
                    kt = kS * (rb - tV)
                    cap_t = cap_a * acl_static * kt
                    if cP == 3:
                        cap_t = cap_t + cap_w if w_stuck else cap_t
                    hold = Tc[cP]
                    if hold > cap_t or hold < -cap_t or not g:
                        tie = False
                        m_acl = 1.0 if hold > 0.0 else -1.0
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
                elif w_stuck:
                    hold = Tc[3]
                    if hold > cap_w or hold < -cap_w:
                        w_stuck = False                         # vehicle breaks away
                        m_w = 1.0 if hold > 0.0 else -1.0
                        continue
                    A[3] = 0.0
                    T_wf = -hold
                if e_stuck:
                    if cE == 3:
                        e_stuck = False                         # held (or not) with the wheels
                        m_e = 0.0
                        continue
                    hold = Tc[cE] / kE                          # torque at the crank to hold still
                    if hold > cap_e or hold < -cap_e:
                        e_stuck = False                         # a stopped engine is turned over
                        m_e = 1.0 if hold > 0.0 else -1.0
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
                    lim = cap_cl * cl_static
                    if Tla > lim or Tla < -lim:
                        cl_lk = False                           # break-away
                        m_cl = 1.0 if Tla > 0.0 else -1.0
                        events.append(Event(k * dt, "break_away", "CL", Tla))
                        topo = _topology(J, cl_lk, g or acl_lk, rb, c_rigid, tf)
                        cE, cP, cS, kE, kP, kS, i0, i1, i2, i3 = topo
                        ic[0] = i0; ic[1] = i1; ic[2] = i2; ic[3] = i3
                        continue
                else:
                    Tla = 0.0
                if g or acl_lk:
                    Tlb = Tla + TP - J_P * aP                    # torque of the rigid P-S link
                    if acl_lk:
                        T_a = Tlb
                        lim = cap_a * acl_static
                        if Tlb > lim or Tlb < -lim:
                            acl_lk = False
                            m_acl = 1.0 if Tlb > 0.0 else -1.0
                            events.append(Event(k * dt, "break_away", "ACL", Tlb))
                            topo = _topology(J, cl_lk, g, rb, c_rigid, tf)
                            cE, cP, cS, kE, kP, kS, i0, i1, i2, i3 = topo
                            ic[0] = i0; ic[1] = i1; ic[2] = i2; ic[3] = i3
                            continue
                        Tgi = 0.0
                    else:
                        Tgi = Tlb                                # T_gi (eq. 5, 9), primary side
                else:
                    Tgi = 0.0
                break
            if _settle:
                break

            # ======== semi-implicit Euler
            ws_n = ws + aS * dt
            ww_n = ww + aW * dt
            wp_n = wp + aP * dt
            we_n = we + aE * dt
            if cS == 3:
                ws_n = kS * ww_n
            if g or acl_lk:
                wp_n = rb * ws_n
            if cl_lk:
                we_n = wp_n
            # ---- power bookkeeping with mid-step speeds (eq. 12-15)
            mE = 0.5 * (we + we_n)
            mP = 0.5 * (wp + wp_n)
            mS = 0.5 * (ws + ws_n)
            mW = 0.5 * (ww + ww_n)
            P_e = T_e * mE
            E_e += P_e * dt
            E_e_abs += (P_e if P_e > 0.0 else -P_e) * dt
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
            E_s += P_s * dt
            if comp:
                E_damp += Td * (mS / tf - mW) * dt
            E_aero += T_aero * mW * dt
            E_grd += T_grade * mW * dt
            if not w_stuck:
                pw = T_wf * mW * dt
                E_brk += pw * share_brake
                E_roll += pw * (1.0 - share_brake)
            if comp:
                th += (mS / tf - mW) * dt                       # trapezoidal twist: energy-consistent

            # ---- zero crossings: lock-up, standstill, synchronisation
            if not cl_lk and cap_cl > 1e-3:
                s0 = we - wp
                s1 = we_n - wp_n
                if (s0 > 0.0 and s1 <= 0.0) or (s0 < 0.0 and s1 >= 0.0):
                    cl_lk = True
                    m_cl = 0.0
                    dirty = True
                    topo = _topology(J, True, g or acl_lk, rb, c_rigid, tf)
                    wv = [we_n, wp_n, ws_n, ww_n]
                    E_cl += _merge(J, topo, wv, w_stuck, tie, e_stuck)
                    we_n, wp_n, ws_n, ww_n = wv
                    events.append(Event((k + 1) * dt, "lock_up", "CL", cap_cl))
            if g and not tie and cap_a > 1e-3:
                s0 = wp - tV * ws
                s1 = wp_n - tV * ws_n
                if (s0 > 0.0 and s1 <= 0.0) or (s0 < 0.0 and s1 >= 0.0):
                    # shafts come to rest with the ACL pressed in gear: tie-up sticks
                    tie = True
                    m_acl = 0.0
                    lost = 0.5 * J_P * wp_n * wp_n + 0.5 * J_S * ws_n * ws_n
                    wp_n = ws_n = 0.0
                    if cE == cP:
                        lost += 0.5 * J_E * we_n * we_n
                        we_n = 0.0
                    if cP == 3:
                        lost += 0.5 * J_W * ww_n * ww_n
                        ww_n = 0.0
                        w_stuck = True
                        m_w = 0.0
                    E_acl += lost
                    events.append(Event((k + 1) * dt, "lock_up", "ACL_tieup", cap_a))
            if not acl_lk and not g and cap_a > 1e-3:
                s0 = wp - tV * ws
                s1 = wp_n - tV * ws_n
                if (s0 > 0.0 and s1 <= 0.0) or (s0 < 0.0 and s1 >= 0.0):
                    acl_lk = True
                    m_acl = 0.0
                    rb = tV
                    dirty = True
                    topo = _topology(J, cl_lk, True, rb, c_rigid, tf)
                    wv = [we_n, wp_n, ws_n, ww_n]
                    E_acl += _merge(J, topo, wv, w_stuck, tie, e_stuck)
                    we_n, wp_n, ws_n, ww_n = wv
                    events.append(Event((k + 1) * dt, "lock_up", "ACL", cap_a))
            if not w_stuck and cap_w > 0.0 and ((ww > 0.0 and ww_n <= 0.0) or (ww < 0.0 and ww_n >= 0.0)):
                w_stuck = True
                m_w = 0.0
                lost = 0.5 * J_W * ww_n * ww_n
                ww_n = 0.0
                if cS == 3:
                    lost += 0.5 * J_S * ws_n * ws_n
                    ws_n = 0.0
                if cP == 3:
                    lost += 0.5 * J_P * wp_n * wp_n
                    wp_n = 0.0
                if cE == 3:
                    lost += 0.5 * J_E * we_n * we_n
                    we_n = 0.0
                E_brk += lost * share_brake
                E_roll += lost * (1.0 - share_brake)
            for r in ((0, 1) if (blk[0] or blk[1]) else ()):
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
                        dirty = True
                        topo = _topology(J, cl_lk, True, rb, c_rigid, tf)
                        wv = [we_n, wp_n, ws_n, ww_n]
                        E_syn += _merge(J, topo, wv, w_stuck, tie, e_stuck)
                        we_n, wp_n, ws_n, ww_n = wv
                        events.append(Event((k + 1) * dt, "engage", "rail12" if r == 0 else "rail34", jb))
                        rails_idle = False
                    else:
                        d_prev[r] = d1
            # a stalled engine coming to rest sticks (its friction holds it)
            if stalled and not e_stuck and cE != 3 and ((we > 0.0 and we_n <= 0.0) or (we < 0.0 and we_n >= 0.0)):
                e_stuck = True
                m_e = 0.0
                lost = 0.5 * J_E * we_n * we_n
                we_n = 0.0
                if cP == cE:
                    lost += 0.5 * J_P * wp_n * wp_n
                    wp_n = 0.0
                if cS == cE:
                    lost += 0.5 * J_S * ws_n * ws_n
                    ws_n = 0.0
                E_e -= lost                                     # absorbed by engine friction
            we, wp, ws, ww = we_n, wp_n, ws_n, ww_n
            k += 1
            if not stalled and we < w_stall:
                stalled = True
                events.append(Event(k * dt, "stall", "engine", we * RPM))

            # ======== sleeves (only while one moves or blocks)
            if not rails_idle:
                for r in (0, 1):
                    x = xr[r]
                    xt = x_tgt[r]
                    if x == xt and not blk[r]:
                        continue
                    if stuck_rail[r] or v_sl <= 0.0:
                        continue
                    lo, hi = (1, 2) if r == 0 else (3, 4)
                    rail_gear = g if g in (lo, hi) else 0
                    if rail_gear:
                        xs_ = 1.0 if x > 0.0 else -1.0
                        if xt * xs_ > 0.0 and abs(xt) >= abs(x):
                            x = x + xs_ * v_sl * dt
                            if abs(x) > abs(xt):
                                x = xt
                        else:
                            # pulling out of gear: the loaded dog teeth resist (eq. 9, case 2)
                            F_res = dog_k * abs(Tgi * rb)
                            if F > F_res:
                                v = min(self._v_max, self._v_perN * (F - F_res))
                                x -= xs_ * v * dt
                                if abs(x) < x_blk:
                                    g = 0
                                    rb = tV
                                    dirty = True
                                    events.append(Event(k * dt, "disengage", "rail12" if r == 0 else "rail34", rail_gear))
                                    armed[r] = True
                    elif blk[r]:
                        side = 1.0 if x > 0.0 else -1.0
                        if xt * side <= 0.0:
                            blk[r] = 0                          # target changed: back off
                            x -= side * v_sl * dt
                    else:
                        step = v_sl * dt
                        x_new = x + step if xt > x else x - step
                        if (xt - x) * (xt - x_new) <= 0.0:
                            x_new = xt
                        other = xr[1 - r]
                        if abs(x_new) > x_il and abs(x_new) > abs(x) and abs(other) > x_il:
                            x_new = x_il if x_new > 0.0 else -x_il     # interlock
                            if abs(x) <= x_il and armed[r]:
                                events.append(Event(k * dt, "interlock", "rail12" if r == 0 else "rail34", other))
                                armed[r] = False
                        if abs(x) < x_blk <= abs(x_new):
                            jg = hi if x_new > 0.0 else lo
                            tj = tau[jg - 1]
                            d = wp / tj - ws
                            if g or acl_lk:
                                other_ok = not g
                            else:
                                other_ok = True
                            if -sync_tol < d < sync_tol and other_ok:
                                if acl_lk:
                                    acl_lk = False
                                    events.append(Event(k * dt, "unlock_tieup", "ACL", jg))
                                g = jg
                                rb = tj
                                dirty = True
                                topo = _topology(J, cl_lk, True, rb, c_rigid, tf)
                                wv = [we, wp, ws, ww]
                                E_syn += _merge(J, topo, wv, w_stuck, tie, e_stuck)
                                we, wp, ws, ww = wv
                                events.append(Event(k * dt, "engage", "rail12" if r == 0 else "rail34", jg))
                            else:
                                x_new = x_blk if x_new > 0.0 else -x_blk
                                blk[r] = jg
                                d_prev[r] = d
                                if not holds[r]:
                                    if armed[r]:
                                        events.append(Event(k * dt, "clash", "rail12" if r == 0 else "rail34", d * RPM))
                                        armed[r] = False
                                else:
                                    events.append(Event(k * dt, "blocker", "rail12" if r == 0 else "rail34", d * RPM))
                        if abs(x_new) < x_il:
                            armed[r] = True
                        x = x_new
                    xr[r] = x
                rails_idle = (xr[0] == x_tgt[0] and not blk[0]) and (xr[1] == x_tgt[1] and not blk[1])
            if dirty:
                # topology changed through a lock-up, an engagement or a disengagement
                topo = _topology(J, cl_lk, g or acl_lk, rb, c_rigid, tf)
                cE, cP, cS, kE, kP, kS, i0, i1, i2, i3 = topo
                ic[0] = i0; ic[1] = i1; ic[2] = i2; ic[3] = i3
                dirty = False
            # ======== gearbox oil temperature
            T_oil += ((T_a * (wp - tV * ws) if not acl_lk else 0.0) * heat_share
                      - h_oil * (T_oil - T_amb)) * dt / C_oil

        # ---- locals back into the object
        self.k = k
        self.t = k * dt
        self.omega_e, self.omega_p, self.omega_s, self.omega_w, self.theta_ds = we, wp, ws, ww, th
        self.T_air, self.T_e, self.I_isc = T_air, T_e, I_isc
        self.stalled, self.rev_cut = stalled, rev_cut
        self.T_CL_cap, self.p_ACL = cap_cl, p_acl
        self.cl_locked, self.acl_locked, self.w_stuck = cl_lk, acl_lk, w_stuck
        self._m_cl, self._m_acl, self._m_w = m_cl, m_acl, m_w
        self._e_stuck, self._m_e = e_stuck, m_e
        self._tie = tie
        self.g_mech = g
        self.x_12, self.x_34 = xr
        self.T_oil = T_oil
        self.T_CL = T_cl
        self.T_ACL = T_a
        self.T_gi = Tgi
        self.T_syn_12, self.T_syn_34 = Tsyn0, Tsyn1
        self.domega_e, self.domega_p, self.domega_s = aE, aP, aS
        self.a_veh = aW * R
        self.P_e, self.P_d, self.P_s = P_e, P_d, P_s
        self.P_in = P_e - P_d - P_s                                  # eq. 13
        en.E_e = E_e; en.E_e_abs = E_e_abs; en.E_d_CL = E_cl; en.E_d_ACL = E_acl; en.E_d_syn = E_syn
        en.E_s = E_s; en.E_damping = E_damp; en.E_rolling = E_roll; en.E_brake = E_brk
        en.E_aero = E_aero; en.E_grade = E_grd
        ke_pt, ke_v, pe = self._energies()
        en.E_in = ke_pt - en.KE0_pt
        en.E_veh = ke_v - en.KE0_veh
        en.E_spring = pe - en.PE0
        self._outputs(T_drv, T_max, T_min, interv)
