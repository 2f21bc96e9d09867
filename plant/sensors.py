"""Sensors as a TCU gets them: speed sensors over a toothed wheel measure the period
between tooth edges, so their error is the timer jitter over that period (relative
error jitter * teeth * omega / 2 pi), and below one tooth per 10 ms cycle they read 0
(no edge in the cycle: the tooth-count limit); the acceleration sensor adds white
noise. Seeded (``sensors.seed``), so a lockstep run stays deterministic. With the
defaults (no jitter, no noise) the sensors are exact.

Speed sensors with period measurement and their jitter limit: e.g. Bosch, "Automotive
Handbook", 9th ed., 2014, section "Sensors: rotational-speed sensors".
"""
from __future__ import annotations

import math
import random

CYCLE_S = 0.01
WHEEL_TEETH = 48              # ABS tone wheel (typical 43..48)
_SHAFT_SIGNALS = (("ECU_Engine1", "EngineSpeed"), ("GBX_Speeds", "PrimaryShaftSpeed"),
                  ("GBX_Speeds", "SecondaryShaftSpeed"))
_WHEEL_SIGNALS = ("WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL", "WheelSpeedRR")


class Sensors:
    __slots__ = ("jitter_s", "teeth", "accel_noise", "rng", "wheel_radius_m", "active")

    def __init__(self, jitter_us: float = 0.0, teeth: float = 60.0, accel_noise_mps2: float = 0.0,
                 seed: float = 0.0, wheel_radius_m: float = 0.3):
        self.jitter_s = jitter_us * 1e-6
        self.teeth = int(round(teeth))
        self.accel_noise = accel_noise_mps2
        self.rng = random.Random(int(seed))
        self.wheel_radius_m = wheel_radius_m
        self.active = self.jitter_s > 0.0 or self.accel_noise > 0.0

    def speed(self, omega: float, teeth: int) -> float:
        """A measured speed [rad/s] for the true speed omega."""
        w = abs(omega)
        if w * CYCLE_S * teeth < 2.0 * math.pi:              # no tooth edge in this cycle
            return 0.0
        rel = self.jitter_s * teeth * w / (2.0 * math.pi)    # jitter over one tooth period
        return omega * (1.0 + self.rng.gauss(0.0, rel))

    def apply(self, vals: dict) -> None:
        """Turn the exact sensor values of one cycle (plant.restbus) into measured ones."""
        if not self.active:
            return
        rpm = 30.0 / math.pi
        for msg, sig in _SHAFT_SIGNALS:
            v = vals.get(msg)
            if v is not None and sig in v:
                v[sig] = self.speed(v[sig] / rpm, self.teeth) * rpm
        ws = vals.get("ESP_WheelSpeeds")
        if ws is not None:
            k = 3.6 * self.wheel_radius_m                    # km/h per rad/s of the wheel
            for sig in _WHEEL_SIGNALS:
                ws[sig] = abs(self.speed(ws[sig] / k, WHEEL_TEETH) * k)
        vd = vals.get("VEH_Dynamics")
        if vd is not None and self.accel_noise > 0.0:
            vd["LongAccel"] = vd["LongAccel"] + self.rng.gauss(0.0, self.accel_noise)
