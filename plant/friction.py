"""One friction element after the Modelica Standard Library's
``Modelica.Mechanics.Rotational.Interfaces.PartialFriction`` (Otter, Elmqvist, Mattsson,
"Hybrid modeling in Modelica based on the synchronous data flow principle", CACSD 1999).

Modes: sliding forward (slip s > 0, torque +T_kinetic), sliding backward (s < 0,
-T_kinetic), stuck (s = 0, the torque that keeps it stuck, |T| <= T_static). The plant
uses it for the main clutch, the ACL, the synchroniser cones, the wheel brakes with
rolling resistance, and the crankshaft of a stalled engine. In a fixed-step scheme
(plant.model):

- :func:`sliding_sign`: the sign of the sliding torque: the slip's, or at exactly zero
  slip the direction the element broke away in (its sign memory ``m``; 0 = none).
- :func:`sticks`: whether a sliding element sticks in this step: its torque would
  reverse the slip within the step, or at zero slip it would drive the slip against
  the direction it slides in (Modelica: forward sliding ends when w_rel reaches 0 and
  a_rel < 0). ``may_stick`` is False for an element that broke away in this step, so
  that a coupled set of elements cannot cycle stuck -> sliding -> stuck.
- :func:`breaks_away`: a stuck element whose holding torque exceeds its static
  capacity breaks away (Modelica: startForward when the torque exceeds tau0_max),
  in the direction of that torque.
- :func:`lock_loss`: the kinetic energy a momentum-conserving lock-up of two inertias
  dissipates, 0.5 J1 J2 / (J1 + J2) s^2 (the loss booked to the element).

The element alone is :class:`Friction` (state ``locked``, ``m``); plant.model keeps the
same state in local variables for speed and calls these functions for every element.
"""
from __future__ import annotations


def sliding_sign(s: float, m: float) -> float:
    """Sign of the sliding friction torque at slip s with sign memory m."""
    return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else m)


def sticks(s: float, s1: float, m: float, may_stick: bool = True) -> bool:
    """True if an element sliding with slip s now and s1 at the end of the step (with
    the sliding torque applied over the whole step) sticks within this step."""
    return s * s1 < 0.0 or (s != 0.0 and s1 == 0.0) or (
        s == 0.0 and may_stick and (m * s1 < 0.0 or (m == 0.0 and s1 != 0.0)))


def breaks_away(T_hold: float, T_static: float) -> float:
    """+1 or -1 if a stuck element must carry more than its static capacity (the
    direction it starts sliding in), else 0."""
    if T_hold > T_static:
        return 1.0
    if T_hold < -T_static:
        return -1.0
    return 0.0


def lock_loss(J1: float, J2: float, s: float) -> float:
    """Kinetic energy lost when inertias J1, J2 with relative speed s lock [J]."""
    return 0.5 * J1 * J2 / (J1 + J2) * s * s


class Friction:
    """A friction element between two inertias, stepped alone (for tests and for
    reading the mode logic in one place): kinetic capacity ``T_kin``, static
    ``T_static`` >= T_kin."""

    __slots__ = ("T_kin", "T_static", "locked", "m", "T", "E_d")

    def __init__(self, T_kin: float, T_static: float):
        if not 0.0 <= T_kin <= T_static:
            raise ValueError("friction: need 0 <= T_kin <= T_static")
        self.T_kin = T_kin
        self.T_static = T_static
        self.locked = False
        self.m = 0.0
        self.T = 0.0
        self.E_d = 0.0

    def step(self, J1: float, J2: float, w1: float, w2: float, T1: float, T2: float, dt: float):
        """One semi-implicit Euler step of two inertias J1 (speed w1, external torque
        T1) and J2 (w2, T2) coupled by this element; returns (w1, w2). The element's
        dissipation is added to ``E_d`` (always >= 0)."""
        broke = False
        for _ in range(3):
            if self.locked:
                a = (T1 + T2) / (J1 + J2)
                T = T1 - J1 * a                     # what the element carries
                d = breaks_away(T, self.T_static)
                if d:
                    self.locked = False
                    self.m = d
                    broke = True
                    continue
                self.T = T
                return w1 + a * dt, w2 + a * dt
            s = w1 - w2
            T = self.T_kin * sliding_sign(s, self.m)
            a1 = (T1 - T) / J1
            a2 = (T2 + T) / J2
            s1 = s + (a1 - a2) * dt
            if sticks(s, s1, self.m, not broke):
                self.E_d += lock_loss(J1, J2, s)
                w = (J1 * w1 + J2 * w2) / (J1 + J2)
                w1 = w2 = w
                self.locked = True
                self.m = 0.0
                continue
            self.T = T
            self.E_d += T * (s + 0.5 * (a1 - a2) * dt) * dt
            return w1 + a1 * dt, w2 + a2 * dt
        raise RuntimeError("friction: the mode did not settle")
