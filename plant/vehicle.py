"""The vehicle at the wheels: road load and the wheel brakes (reference vehicle,
docs/plant.md; plant.params section ``vehicle``).

Grade and aerodynamic drag act as applied torques at the wheels; rolling resistance
and the service brakes together are a friction element on the wheels (plant.friction:
they hold the car at standstill up to their capacity). Units SI; torques at the
wheels (both sides), grade in rad (positive uphill), brake pressure in bar.
"""
from __future__ import annotations

import math


class RoadLoad:
    """Road load for the present driver inputs; :meth:`update` once per command change."""

    __slots__ = ("R", "m_g", "f_roll", "brake_per_bar", "k_aero",
                 "T_grade", "cap_roll", "cap_brake", "cap_w", "share_brake")

    def __init__(self, veh):
        """``veh``: the vehicle file's ``vehicle`` section."""
        R = veh.wheel_radius_m
        self.R = R
        self.m_g = veh.mass_kg * veh.g
        self.f_roll = veh.rolling_coeff
        self.brake_per_bar = veh.brake_torque_per_bar
        self.k_aero = 0.5 * veh.air_density * veh.CdA_m2 * R * R * R   # T_aero = k_aero w|w|
        self.update(0.0, 0.0)

    def update(self, grade: float, brake_bar: float) -> None:
        R, m_g = self.R, self.m_g
        self.T_grade = R * m_g * math.sin(grade)                      # at the wheels
        self.cap_roll = R * self.f_roll * m_g * math.cos(grade)
        self.cap_brake = self.brake_per_bar * max(brake_bar, 0.0)
        self.cap_w = self.cap_roll + self.cap_brake
        self.share_brake = self.cap_brake / self.cap_w if self.cap_w > 0.0 else 0.0

    def aero(self, w: float) -> float:
        """Aerodynamic drag torque at wheel speed w [rad/s] (sign of w)."""
        return self.k_aero * w * (w if w > 0.0 else -w)
