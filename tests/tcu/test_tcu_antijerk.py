"""The anti-jerk alone (tcu/antijerk.py) on a two-mass driveline: the engine side
J_1 = J* (tau tau_f)^2 and the car J_2 = m R^2 on the half-shaft spring k = omega^2 J_red,
the engine torque through tau tau_f onto J_1, the correction acting after a bus cycle
plus the spark path's dead time (engine.spark_delay_s: 0 .. 40 ms), the dead time the
SYNC measures on the bus (a cycle + the spark's) given to the predictor."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from tcu import antijerk
from tcu.calibration import load_calibration
from tcu.types import MsgStatus, TcuInputs

CAL = load_calibration()


def _decay(gear: int, scale: float, spark_delay: float = 0.01, zeta0: float = 0.05, T: float = 1.5,
           L: float | None = None, in_flight: bool = True, drive: float = 1.0):
    """Damping ratio of the shuffle after an initial twist, with the anti-jerk's gain
    scaled by ``scale`` (0 = off): fitted to the envelope of the shaft torque."""
    cal = replace(CAL, antijerk=replace(CAL.antijerk, zeta_add=tuple(z * scale for z in CAL.antijerk.zeta_add),
                                        T_max=1.0e6))
    tau, tf, R = cal.tau(gear), cal.vehicle.final_ratio, cal.vehicle.wheel_radius
    J1 = cal.J_star * (tau * tf) ** 2
    J2 = cal.vehicle.mass * R * R
    Jr = J1 * J2 / (J1 + J2)
    w = antijerk.omega_mode(cal, gear)
    k, c = w * w * Jr, 2.0 * zeta0 * w * Jr
    h, dt = 1.0e-4, cal.cycle_time
    n_sub = int(round(dt / h))
    th, w1, w2 = 0.01, 0.0, 0.0                    # initial twist [rad at the wheels]
    queue = [0.0] * (1 + int(round(spark_delay / dt)))   # a bus cycle + the spark's dead time
    L = dt + spark_delay if L is None else L              # what the SYNC measures (TcuState.sync_L)
    mem = antijerk.Memory()
    Ts = []
    for _ in range(int(T / dt)):
        v = w1 - w2
        dT, mem = antijerk.step(cal, gear, v, 0.0, mem, L, drive)
        if in_flight:
            mem = antijerk.push(mem, dT)
        queue.append(dT)
        T_e = queue.pop(0)
        for _ in range(n_sub):
            T_s = k * th + c * (w1 - w2)
            w1 += h * (T_e * tau * tf - T_s) / J1
            w2 += h * T_s / J2
            th += h * (w1 - w2)
        Ts.append(k * th)
    Ts = np.array(Ts)
    assert np.abs(Ts[-30:]).max() < 0.1 * abs(Ts[0]) or scale == 0.0, "the shuffle did not decay"
    pk = [i for i in range(1, len(Ts) - 1) if Ts[i] > Ts[i - 1] and Ts[i] >= Ts[i + 1] and Ts[i] > 0]
    amp = Ts[pk]
    amp = amp[amp > amp[0] * 1e-3]
    if len(amp) < 3:
        return 1.0                                  # decayed without a second swing: overdamped
    t_pk = np.array(pk[:len(amp)]) * dt
    sigma = -np.polyfit(t_pk, np.log(amp), 1)[0]    # envelope e^(-zeta omega t)
    return sigma / w


@pytest.mark.parametrize("gear", [1, 2, 3, 4])
@pytest.mark.parametrize("spark_delay", [0.0, 0.01])
def test_damping_ratio_rises_with_the_gain_and_stays_stable_with_dead_time(gear, spark_delay):
    z = [_decay(gear, s, spark_delay) for s in (0.0, 0.5, 1.0)]
    assert z[0] == pytest.approx(0.05, abs=0.02)                 # the bare driveline
    assert z[0] < z[1] and z[0] < z[2], z                        # the gain damps (1.0: overdamped)
    assert z[2] >= 0.05 + 0.5 * CAL.antijerk.zeta_add[gear - 1], z   # at least half of what it is set to add


@pytest.mark.parametrize("gear", [1, 2, 3, 4])
@pytest.mark.parametrize("spark_delay", [0.02, 0.04])
def test_a_long_dead_time_measured_on_the_bus_still_damps(gear, spark_delay):
    """The campaign's slow end (engine.spark_delay_s 0.04: 50 ms loop, a quarter period
    of the 1st gear's 5 Hz mode): predicted over the dead time with the corrections in
    flight the loop stays stable and still damps (at least 1.5x the bare driveline)."""
    z = _decay(gear, 1.0, spark_delay, T=2.5)
    assert z >= 1.5 * 0.05, z


@pytest.mark.parametrize("gear", [1, 2, 3, 4])
@pytest.mark.parametrize("spark_delay", [0.0, 0.02, 0.04])
def test_drives_larger_gain_stays_stable_over_the_campaigns_dead_times(gear, spark_delay):
    """DRIVE after the engagement: zeta_add x antijerk.drive_gain where the prediction is
    short, tapered beyond (the 1st gear's doubled gain with 50 ms drove its mode)."""
    z = _decay(gear, 1.0, spark_delay, T=2.5, drive=CAL.antijerk.drive_gain)
    assert z >= 1.5 * 0.05, z


def test_without_the_corrections_in_flight_the_1st_gears_loop_loses_its_damping():
    """The Smith predictor's in-flight term: DRIVE's gain in 1st with 30 ms of loop (the
    launch lock-up at engine.spark_delay_s 0.02) damps at about 0.27 with it, near the
    bare driveline's 0.05 without."""
    with_ = _decay(1, 1.0, 0.02, T=2.5, drive=CAL.antijerk.drive_gain)
    without = _decay(1, 1.0, 0.02, T=2.5, drive=CAL.antijerk.drive_gain, in_flight=False)
    assert with_ >= 0.2 and without <= 0.1, (with_, without)


def test_output_is_bounded_by_T_max():
    mem = antijerk.Memory()
    for v in (0.0, 50.0, -50.0, 50.0, -50.0):                    # a violent twist rate
        dT, mem = antijerk.step(CAL, 2, v, 0.0, mem)
        assert abs(dT) <= CAL.antijerk.T_max
    assert abs(dT) == CAL.antijerk.T_max


def test_off_in_neutral_and_when_disabled():
    mem = antijerk.Memory(x1=1.0, x2=1.0, y1=1.0, y2=1.0, on=True)
    dT, new = antijerk.step(CAL, 0, 5.0, 0.0, mem)
    assert dT == 0.0 and not new.on and antijerk.gain(CAL, 0) == 0.0
    off = replace(CAL, antijerk=replace(CAL.antijerk, enable=False))
    assert antijerk.step(off, 2, 5.0, 0.0, mem)[0] == 0.0
    assert antijerk.twist_rate(TcuInputs(omega_e=300.0, v_veh=10.0), CAL, 0) == 0.0


def test_a_steady_twist_rate_is_no_shuffle():
    """A constant offset (tyre slip, a wheel-speed quantum) decays out of the band-pass."""
    mem, dT = antijerk.Memory(), 0.0
    for _ in range(300):
        dT, mem = antijerk.step(CAL, 2, 0.5, 0.0, mem)
    assert abs(dT) < 0.01


def test_gain_is_scheduled_by_gear_from_the_model():
    for g in range(1, 6):
        K = 2.0 * CAL.antijerk.zeta_add[g - 1] * antijerk.omega_mode(CAL, g) * CAL.J_star * CAL.tau(g) \
            * CAL.vehicle.final_ratio
        assert antijerk.gain(CAL, g) == pytest.approx(K)
    assert antijerk.gain(CAL, 1) > antijerk.gain(CAL, 4)


def test_wheel_speed_falls_back_to_the_vehicle_speed_when_implausible():
    inp = TcuInputs(v_veh=20.0, v_wheels=(20.5, 20.3, 20.0, 20.0), st_esp_wheel_speeds=MsgStatus.OK)
    assert antijerk.wheel_speed(inp, CAL) == pytest.approx(20.4 / CAL.vehicle.wheel_radius)
    stale = replace(inp, v_wheels=(0.0, 0.0, 0.0, 0.0))
    assert antijerk.wheel_speed(stale, CAL) == pytest.approx(20.0 / CAL.vehicle.wheel_radius)
    gone = replace(inp, st_esp_wheel_speeds=MsgStatus.TIMEOUT)
    assert antijerk.wheel_speed(gone, CAL) == pytest.approx(20.0 / CAL.vehicle.wheel_radius)
    w_e = 2500 * math.pi / 30
    assert antijerk.twist_rate(replace(inp, omega_e=w_e), CAL, 2) == pytest.approx(
        w_e / (CAL.tau(2) * CAL.vehicle.final_ratio) - 20.4 / CAL.vehicle.wheel_radius)


def _release_ramp(gear: int, spark_delay: float, on: bool = True, zeta0: float = 0.13,
                  T_step: float = 100.0, t_ramp: float = 0.12, T: float = 2.0):
    """The release's torque transfer on the two-mass driveline (bare damping ratio
    zeta0, the plant's 0.13 .. 0.22): the wheel torque rises by T_step (Nm of engine torque
    through tau tau_f) along a ramp of t_ramp (about half the 2nd gear's period: what
    excites the mode most), the anti-jerk as on the release (scale 1, predicted over the
    bus cycle + the spark's dead time, its real T_max). Returns (first peak-to-peak of the
    car's acceleration after the ramp / the step, s until it stays within 5 % of the
    step, largest correction)."""
    cal = CAL
    tau, tf, R = cal.tau(gear), cal.vehicle.final_ratio, cal.vehicle.wheel_radius
    J1 = cal.J_star * (tau * tf) ** 2
    J2 = cal.vehicle.mass * R * R
    Jr = J1 * J2 / (J1 + J2)
    w = antijerk.omega_mode(cal, gear)
    k, c = w * w * Jr, 2.0 * zeta0 * w * Jr
    h, dt = 1.0e-4, cal.cycle_time
    n_sub = int(round(dt / h))
    th = w1 = w2 = 0.0
    queue = [0.0] * (1 + int(round(spark_delay / dt)))
    L = dt + spark_delay
    mem, acc, u_max = antijerk.Memory(), [], 0.0
    for n in range(int(T / dt)):
        dT = 0.0
        if on:
            dT, mem = antijerk.step(cal, gear, w1 - w2, 0.0, mem, L, 1.0)
            mem = antijerk.push(mem, dT)
            u_max = max(u_max, abs(dT))
        queue.append(dT)
        T_c = queue.pop(0)
        for i in range(n_sub):
            t = n * dt + i * h
            T_ext = T_step * min(max(t - 0.1, 0.0) / t_ramp, 1.0)
            T_s = k * th + c * (w1 - w2)
            w1 += h * ((T_ext + T_c) * tau * tf - T_s) / J1
            w2 += h * T_s / J2
            th += h * (w1 - w2)
        acc.append(k * th / (cal.vehicle.mass * R))
    a = np.array(acc)
    fin = T_step * tau * tf / ((J1 + J2) / R)          # m/s^2: the step's steady acceleration
    tail = a[int(round((0.1 + t_ramp) / dt)):]
    ext = [i for i in range(1, len(tail) - 1) if (tail[i] - tail[i - 1]) * (tail[i + 1] - tail[i]) < 0]
    pp = abs(tail[ext[0]] - tail[ext[1]]) / fin if len(ext) >= 2 else 0.0
    out = np.nonzero(np.abs(tail - fin) > 0.05 * fin)[0]
    settle = (out[-1] + 1) * dt if len(out) else 0.0
    assert np.abs(tail[-20:] - fin).max() < 0.05 * fin, "the loop did not settle: unstable"
    return pp, settle, u_max


@pytest.mark.parametrize("gear", [1, 2, 3, 4])
@pytest.mark.parametrize("spark_delay", [0.0, 0.02, 0.04])
def test_the_release_ramps_shuffle_settles_faster_and_the_loop_stays_stable(gear, spark_delay):
    """A release-like torque ramp at the grid's dead times (a bus cycle + 0 / 20 / 40 ms):
    where the anti-jerk acts on the release (omega (L + dt/2) <= antijerk.release_phase_max,
    tapered) the shuffle settles faster than the bare driveline's (in gears 1-3 its first
    swing is smaller too; 4th's, a ramp near its period, within 5 %), the loop stays
    stable (_release_ramp asserts the settling) and the correction within T_max. Off
    beyond: only 4th gear at 40 ms, where the prediction no longer shortened the settling."""
    L = CAL.cycle_time + spark_delay
    acts = antijerk.on_trajectory(CAL, gear, L, release=True)
    pp0, st0, _ = _release_ramp(gear, spark_delay, on=False)
    if not acts:
        assert (gear, spark_delay) == (4, 0.04)
        return
    pp, st, u = _release_ramp(gear, spark_delay)
    assert st < 0.8 * st0 and pp < (1.0 if gear <= 3 else 1.05) * pp0, (pp0, st0, pp, st)
    assert u <= CAL.antijerk.T_max + 1e-9


def test_the_first_swing_after_a_release_is_set_before_a_late_correction_lands():
    """What the loop cannot do (docs/comfort.md, the acceptance grid's misses): the first
    swing after the ramp happens within about a quarter period, so with 40 ms of spark
    delay (50 ms of loop, a quarter of the 2nd gear's period) the anti-jerk takes much
    less off it than with none, while it still shortens the settling at both."""
    pp_off = _release_ramp(2, 0.0, on=False)[0]
    cut = {sd: 1.0 - _release_ramp(2, sd)[0] / pp_off for sd in (0.0, 0.04)}
    assert cut[0.0] > 0.4 and cut[0.04] < 0.6 * cut[0.0], cut


def test_the_gate_on_the_dead_time_is_the_handovers_and_wider_on_the_release():
    """omega (L + dt/2) <= antijerk.traj_phase_max gates the handover (2nd gear's mode:
    about 27 ms), antijerk.release_phase_max the release: the 1-2's and 2-3's releases act
    at all the grid's dead times (a bus cycle + 0 .. 40 ms)."""
    for g in (1, 2, 3, 4):
        for L in (0.01, 0.03, 0.05, 0.08):
            ph = antijerk.omega_mode(CAL, g) * (L + 0.5 * CAL.cycle_time)
            assert antijerk.on_trajectory(CAL, g, L) is (ph <= CAL.antijerk.traj_phase_max)
            assert antijerk.on_trajectory(CAL, g, L, release=True) is (ph <= CAL.antijerk.release_phase_max)
    assert antijerk.on_trajectory(CAL, 2, 0.01) and not antijerk.on_trajectory(CAL, 2, 0.05)
    assert all(antijerk.on_trajectory(CAL, g, L, release=True) for g in (2, 3) for L in (0.01, 0.03, 0.05))
