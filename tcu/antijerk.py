"""Anti-jerk: active damping of the driveline shuffle through the engine's fast torque path.

The production "active surge damping": the half-shafts are a spring between the engine
side (engine, gearbox, referred to the wheels J_1 = J* (tau tau_f)^2) and the car
(J_2 = m R^2). Their twist rate, the engine speed over the total ratio minus the driven
wheels' speed,

    v = omega_e / (tau tau_f) - omega_w          [rad/s at the wheels]

is the shuffle's velocity. An engine torque dT_e = -K v (through tau tau_f onto J_1)
acts on the mode like a damper across the spring, c_add = K tau tau_f J_2 / (J_1 + J_2);
for an added damping ratio zeta_add of the mode at omega (c_add = 2 zeta_add omega J_red,
J_red = J_1 J_2 / (J_1 + J_2)) this gives the gain scheduled by gear

    K = 2 zeta_add omega J* tau tau_f              [Nm per rad/s]

from the TCU's own model (J*, ratios) and the mode's frequency (comfort.shuffle_hz).

The loop has dead time: the request acts a bus cycle later, the spark path one or two
combustion events after that (the plant's engine.spark_delay_s: 0 .. 40 ms). A velocity
feedback delayed by L at omega damps with cos(omega L) and turns negative beyond a
quarter period (2nd gear, 5 Hz, at 50 ms; 4th, 9.3 Hz, at 27 ms). So the twist rate is
predicted over the dead time (a Smith predictor on the mode): the free oscillation it
is, v(t + L) = v cos(omega L) + (v' / omega) sin(omega L), plus what the corrections
already sent and still on their way (j dt < L) will do to it, each a torque step u_j
(sent j cycles ago, acting for (j + 1/2) cycles at t + L) on J_1:

    v(t + L) += sum_j u_j sin(omega (j + 1/2) dt) / (omega J* tau tau_f)

L is the dead time the TCU measured on the bus (the SYNC's torque step against
ECU_Engine1's actual, TcuState.sync_L: tcu.core._sync_dead_time), antijerk.delay until
a synchronisation has measured it. Without the in-flight term DRIVE's gain in 1st with
a 30 ms loop keeps only the bare driveline's damping; beyond a quarter period of the
mode the gain is halved (taper).

A band-pass at the gear's mode (antijerk.band its damping ratio; gain 1 and phase 0 at
the mode) removes what is no shuffle: a steady twist rate offset (tyre slip, a
quantised wheel speed), the slow part of a planned torque change and the noise above
the mode, which a plain difference would amplify into a chatter at the cycle rate; the
twist rate a planned trajectory needs (v_ref, from its wheel-torque rate) is
subtracted first. The
output is bounded (antijerk.T_max); the caller applies it only where the engine's
fast path can (it can only cut below the air path's torque: in DRIVE a damper for half
of each cycle).

Pure functions; the filter memory and the corrections in flight are scalars the caller
keeps (TcuState).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from tcu.types import MsgStatus, TcuInputs


@dataclass
class Memory:
    """The band-pass filter's memory between cycles (the core keeps it in TcuState)."""
    x1: float = 0.0          # rad/s input a cycle before
    x2: float = 0.0          # rad/s input two cycles before
    y1: float = 0.0          # rad/s output a cycle before
    y2: float = 0.0          # rad/s output two cycles before
    on: bool = False         # the memory holds samples of this gear
    u: tuple[float, ...] = ()   # Nm corrections sent 1, 2, .. cycles ago (at most N_FLIGHT)


N_FLIGHT = 8                 # cycles of corrections kept: dead times up to 80 ms


def on_trajectory(cal, gear: int, L: float, release: bool = False) -> bool:
    """The anti-jerk acts on the handover's trajectory only while the dead time is a small
    part of the mode's period: omega (L + dt/2) <= antijerk.traj_phase_max. The handover
    of a drive's first shift starts before any dead time is measured (sync_L: antijerk.
    delay until the SYNC), and its twist rate's error against the plan is then partly the
    engine's own lateness, which a correction arriving L later adds to; the 1-2's duration
    also hangs on what the anti-jerk does there (docs/comfort.md). On the release
    (``release``) up to antijerk.release_phase_max, the gain tapered like DRIVE's (taper):
    the release runs on the dead time the SYNC measured and its trajectory leads the
    engine by it (tcu.core.engine_lead), so the error is the shuffle's; there it took the
    1-2's first shuffle at 40 ms of spark delay from 0.39 to 0.32 (reference) and 1.00 to
    0.85 m/s^2 (city car). Beyond about 2 rad the prediction no longer shortens the
    settling of a release's ramp (4th gear at 50 ms: tests/tcu/test_tcu_antijerk.py). In
    DRIVE after the engagement (no plan) it always acts."""
    limit = cal.antijerk.release_phase_max if release else cal.antijerk.traj_phase_max
    return omega_mode(cal, gear) * (L + 0.5 * cal.cycle_time) <= limit


def taper(cal, phase: float, scale: float = 1.0) -> float:
    """Share of the gain at the mode's phase over the dead time, omega (L + dt/2): ``scale``
    (DRIVE's antijerk.drive_gain) while the prediction is short (phase <= antijerk.
    traj_phase_max), all of zeta_add up to a quarter period, half beyond (there the free
    oscillation's prediction misses more: the 2nd gear's 5 Hz mode with 50 ms kept 0.02
    of damping ratio at the full gain, 0.13 at half; a doubled gain in 1st with 50 ms
    drives the mode; tests/tcu/test_tcu_antijerk.py)."""
    if phase <= cal.antijerk.traj_phase_max:
        return scale
    return 1.0 if phase <= 0.5 * math.pi else 0.5


def dead_time(cal, measured: float) -> float:
    """s, the loop's dead time: the one measured on the bus (> 0), else antijerk.delay."""
    return measured if measured > 0.0 else cal.antijerk.delay


def omega_mode(cal, gear: int) -> float:
    """rad/s, the shuffle mode with the engine coupled through gear (comfort.shuffle_hz)."""
    return 2.0 * math.pi * cal.comfort.shuffle_hz[gear - 1] if 1 <= gear <= 5 else 0.0


def gain(cal, gear: int, zeta_add: float | None = None) -> float:
    """Nm of engine torque per rad/s of twist rate at the wheels: K = 2 zeta_add omega
    J* tau tau_f (see the module text); 0 in neutral."""
    if not 1 <= gear <= 5:
        return 0.0
    z = cal.antijerk.zeta_add[gear - 1] if zeta_add is None else zeta_add
    return 2.0 * z * omega_mode(cal, gear) * cal.J_star * cal.tau(gear) * cal.vehicle.final_ratio


def wheel_speed(inp: TcuInputs, cal) -> float:
    """rad/s of the driven (front) wheels: ESP_WheelSpeeds when it is valid and plausible
    (within supervision.speed_tol_v of the vehicle speed), else the vehicle speed over
    the wheel radius."""
    v = cal.vehicle
    if inp.st_esp_wheel_speeds == MsgStatus.OK and len(inp.v_wheels) >= 2:
        front = 0.5 * (inp.v_wheels[0] + inp.v_wheels[1])
        if abs(front - inp.v_veh) <= cal.supervision.speed_tol_v:
            return front / v.wheel_radius
    return inp.v_veh / v.wheel_radius


def twist_rate(inp: TcuInputs, cal, gear: int) -> float:
    """rad/s at the wheels: omega_e / (tau tau_f) - omega_w (0 in neutral)."""
    if not 1 <= gear <= 5:
        return 0.0
    return inp.omega_e / (cal.tau(gear) * cal.vehicle.final_ratio) - wheel_speed(inp, cal)


def ref_twist_rate(cal, gear: int, dW_dt: float) -> float:
    """rad/s of twist rate a planned wheel-torque change needs (dW_dt in Nm/s on the
    secondary side, W = T_g tau + T_ACL tau_V): the spring k = omega^2 J_red carries
    J_2 / (J_1 + J_2) of the torque, so v_ref = dW_dt tau_f / (omega^2 J_1)."""
    if not 1 <= gear <= 5:
        return 0.0
    w = omega_mode(cal, gear)
    J1 = cal.J_star * (cal.tau(gear) * cal.vehicle.final_ratio) ** 2
    return dW_dt * cal.vehicle.final_ratio / (w * w * J1)


def band_pass(omega: float, zeta_f: float, dt: float) -> tuple[float, float, float, float, float]:
    """(b0, b1, b2, a1, a2) of H(s) = 2 zeta_f omega s / (s^2 + 2 zeta_f omega s + omega^2),
    bilinear with the centre frequency prewarped: gain 1 and phase 0 at omega, no DC."""
    w = 2.0 / dt * math.tan(omega * dt / 2.0)          # prewarped
    K = 2.0 / dt
    a0 = K * K + 2.0 * zeta_f * w * K + w * w
    b0 = 2.0 * zeta_f * w * K / a0
    return b0, 0.0, -b0, (2.0 * w * w - 2.0 * K * K) / a0, (K * K - 2.0 * zeta_f * w * K + w * w) / a0


def step(cal, gear: int, v: float, v_ref: float, mem: Memory,
         L: float | None = None, scale: float = 1.0) -> tuple[float, Memory]:
    """One cycle: (Nm engine torque correction, new memory). The twist rate error
    v - v_ref through a band-pass at the gear's mode (antijerk.band: its damping ratio;
    it removes the steady offsets and the noise above the mode), predicted over the dead
    time L (antijerk.delay when None) from the oscillator it is and the corrections in
    flight (mem.u), times -K (gain) x taper (scale: antijerk.drive_gain in DRIVE), bounded
    by T_max. 0 and a cleared memory in neutral
    (gear 0) or with the anti-jerk disabled. The caller puts the correction it applied
    into the new memory's u (push)."""
    aj = cal.antijerk
    if not aj.enable or not 1 <= gear <= 5:
        return 0.0, Memory()
    dt = cal.cycle_time
    L = aj.delay if L is None else L
    x = v - v_ref
    if not mem.on:                              # first sample: no step into the filter
        mem = Memory(x1=x, x2=x, y1=0.0, y2=0.0, on=True)
    w = omega_mode(cal, gear)
    b0, b1, b2, a1, a2 = band_pass(w, aj.band, dt)
    y = b0 * x + b1 * mem.x1 + b2 * mem.x2 - a1 * mem.y1 - a2 * mem.y2
    td = L + 0.5 * dt                           # the loop's dead time + the difference's half cycle
    y_dot = (y - mem.y1) / dt
    y_pred = y * math.cos(w * td) + y_dot / w * math.sin(w * td)
    b = 1.0 / (cal.J_star * cal.tau(gear) * cal.vehicle.final_ratio)   # rad/s^2 at the wheels per Nm
    for j, u in enumerate(mem.u, start=1):      # sent j cycles ago: still on its way while j dt < L
        if j * dt >= L - 1e-9:
            break
        y_pred += b * u * math.sin(w * (j + 0.5) * dt) / w
    T = -gain(cal, gear) * taper(cal, w * td, scale) * y_pred
    T = max(-aj.T_max, min(aj.T_max, T))
    return T, Memory(x1=x, x2=mem.x1, y1=y, y2=mem.y1, on=True, u=mem.u)


def push(mem: Memory, T_applied: float) -> Memory:
    """The memory with this cycle's applied correction in flight (the oldest dropped)."""
    return Memory(mem.x1, mem.x2, mem.y1, mem.y2, mem.on, ((T_applied,) + mem.u)[:N_FLIGHT])
