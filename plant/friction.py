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

from bisect import bisect_right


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


# ---------------------------------------------------------------------------------------
# Friction coefficients: what the clutches' friction really is (the truth the TCU does not
# know). The actuators use the nominal map (mu_kinetic of the vehicle file for the ACL, the
# commanded capacity for the main clutch); the elements transmit the nominal capacity times
# the factors below. Both factors are 1 at the nominal point, so the reference case is the
# TCU's calibration there.

def _axis_index(axis, x):
    """(i, w): x lies between axis[i] and axis[i+1] at weight w in [0, 1]; outside the
    axis it is clamped to the end points (no extrapolation)."""
    n = len(axis)
    if x <= axis[0]:
        return 0, 0.0
    if x >= axis[-1]:
        return n - 2, 1.0
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if axis[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo, (x - axis[lo]) / (axis[lo + 1] - axis[lo])


def interp1(axis, values, x: float) -> float:
    """Piecewise-linear table look-up, clamped outside the axis."""
    i, w = _axis_index(axis, x)
    return values[i] + w * (values[i + 1] - values[i])


def interp2(x_axis, y_axis, table, x: float, y: float) -> float:
    """Bilinear look-up in ``table[j][i]`` (row j: y_axis[j], column i: x_axis[i]),
    clamped to the table's edges outside either axis."""
    i, u = _axis_index(x_axis, x)
    j, v = _axis_index(y_axis, y)
    r0, r1 = table[j], table[j + 1]
    a = r0[i] + u * (r0[i + 1] - r0[i])
    b = r1[i] + u * (r1[i + 1] - r1[i])
    return a + v * (b - a)


#: ACL wet friction, slip speed axis [rad/s] (ACL slip, eq. 4). At the reference ACL's
#: mean radius 0.06 m: 0, 0.3, 0.6, 1.2, 3, 6, 12, 18 m/s sliding speed.
WET_SLIP_RAD_S = (0.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 300.0)
#: ACL wet friction, temperature axis [degC] (the pack's friction-surface temperature,
#: plant.clutchthermal; at rest it is the oil's).
WET_TEMP_C = (20.0, 40.0, 80.0, 120.0)
#: mu / mu(WET_S_REF, WET_T_REF), one row per WET_TEMP_C, one column per WET_SLIP_RAD_S.
#: Shape (docs/plant.md "ACL wet friction"): a positive mu-v slope, most of the rise below
#: about 1 m/s, as organic linings in ATF show (Strobl, Schneider, Voelkel, Stahl, "Influence
#: of the steel plate on the friction behavior of automotive wet disk clutches", Forschung
#: im Ingenieurwesen 87 (2023) 541-554: low CoF at low, high CoF at high sliding speed, the
#: positive slope wanted against shudder); mu over slip speed and friction-surface
#: temperature as Ivanovic, Herold, Deur, Hancock, Assadian characterise it ("Experimental
#: characterization of wet clutch friction behaviors including thermal dynamics", SAE Int.
#: J. Engines 2(1), 2009, 2009-01-1360). The numbers are assumed (no published map of this
#: ACL): flat above 50 rad/s (3 m/s), low-slip mu 10 % under that plateau at 80 degC, the
#: dip deeper in cold oil, the plateau falling by about 6 % from 20 to 120 degC.
WET_MU_REL = (
    (0.84, 0.89, 0.93, 0.98, 1.04, 1.04, 1.04, 1.04),    # 20 degC
    (0.87, 0.91, 0.94, 0.98, 1.02, 1.02, 1.02, 1.02),    # 40 degC
    (0.90, 0.93, 0.95, 0.97, 1.00, 1.00, 1.00, 1.00),    # 80 degC
    (0.89, 0.91, 0.93, 0.95, 0.98, 0.98, 0.98, 0.98),    # 120 degC
)
#: the slip speed [rad/s] at which the nominal map's mu_kinetic holds (inside the gearless
#: phase of every upshift, where the ACL carries the load: 60-330 rad/s on the reference car)
WET_S_REF = 100.0
#: drop of mu per unit of lining wear (acl.wear = 1: end of life). Degradation lowers the
#: Stribeck curve's levels (Ompusunggu, Sas, Van Brussel, "Friction behavior of a wet clutch
#: subjected to accelerated degradation", ISRN Tribology 2013, 607279); 15 % is assumed.
WET_WEAR_DROP = 0.15

#: main clutch (dry, organic facing): temperature axis [degC] of the friction surface
DRY_TEMP_C = (20.0, 50.0, 200.0, 250.0, 300.0, 350.0, 400.0)
#: mu / mu(nominal) over DRY_TEMP_C: flat in the working range, fading above 250 degC where
#: the phenolic resin of the facing decomposes (Pisaturo, Senatore, "Simulation of
#: engagement control in automotive dry-clutch and temperature field analysis through
#: finite element model", Applied Thermal Engineering 93 (2016) 958-966: a sharp decline of
#: the friction coefficient above 250-300 degC). Numbers assumed (the shape of that source).
DRY_MU_REL = (0.97, 1.00, 1.00, 0.96, 0.82, 0.70, 0.60)
#: drop of the main clutch's mu per unit of facing wear (assumed)
DRY_WEAR_DROP = 0.10


class WetMu:
    """The ACL's true friction coefficient over its nominal one (the vehicle file's
    mu_kinetic, which the valve map and the TCU's calibration assume):

        f_k(s, T) = mu_scale (1 - WET_WEAR_DROP wear) mu_rel(|s|, T) / mu_rel(WET_S_REF, T_nom)
        f_s(T)    = static_ratio f_k(0, T)

    with mu_rel the table WET_MU_REL and T_nom the nominal (calibration) temperature.
    static_ratio <= 1 is a well-behaved fluid (static mu no higher than the low-slip kinetic
    mu); > 1 is a judder-prone pair (break-away onto a lower sliding friction)."""

    __slots__ = ("mu_scale", "wear", "static_ratio", "T_nom", "_k", "_table")

    def __init__(self, T_nom_C: float, mu_scale: float = 1.0, wear: float = 0.0,
                 static_ratio: float = 1.0, table: bool = True):
        self.T_nom = float(T_nom_C)
        self.mu_scale = float(mu_scale)
        self.wear = float(wear)
        self.static_ratio = float(static_ratio)
        # table False (acl.mu_model = 0): mu constant at its nominal value
        self._table = WET_MU_REL if table else tuple((1.0,) * len(WET_SLIP_RAD_S) for _ in WET_TEMP_C)
        ref = interp2(WET_SLIP_RAD_S, WET_TEMP_C, self._table, WET_S_REF, self.T_nom)
        self._k = self.mu_scale * (1.0 - WET_WEAR_DROP * self.wear) / ref

    def kinetic(self, s: float, T_C: float) -> float:
        """f_k at slip s [rad/s] (either sign) and pack temperature T_C [degC]."""
        return self._k * interp2(WET_SLIP_RAD_S, WET_TEMP_C, self._table, s if s >= 0.0 else -s, T_C)

    def static(self, T_C: float) -> float:
        """f_s: static capacity over the nominal (kinetic) capacity."""
        return self.static_ratio * self.kinetic(0.0, T_C)

    def row(self, T_C: float) -> tuple:
        """f_k over WET_SLIP_RAD_S at temperature T_C, for :func:`slip_lookup` (the plant
        refreshes it with the temperature and looks slip up every step)."""
        j, v = _axis_index(WET_TEMP_C, T_C)
        r0, r1, k = self._table[j], self._table[j + 1], self._k
        return tuple(k * (a + v * (b - a)) for a, b in zip(r0, r1))


def slip_lookup(row, s: float) -> float:
    """f_k at slip s from a row of :meth:`WetMu.row` (linear, clamped): the same number as
    ``WetMu.kinetic(s, T)`` for the row's T, cheaper."""
    if s < 0.0:
        s = -s
    axis = WET_SLIP_RAD_S
    if s >= axis[-1]:
        return row[-1]
    i = bisect_right(axis, s) - 1
    a = row[i]
    return a + (s - axis[i]) / (axis[i + 1] - axis[i]) * (row[i + 1] - a)


class DryMu:
    """The main clutch's true friction coefficient over the nominal one (the release
    actuator is positioned for the commanded capacity at nominal mu):

        f(T) = mu_scale (1 - DRY_WEAR_DROP wear) mu_rel(T) / mu_rel(T_nom)"""

    __slots__ = ("mu_scale", "wear", "T_nom", "_k", "_seg")

    def __init__(self, T_nom_C: float, mu_scale: float = 1.0, wear: float = 0.0):
        self.T_nom = float(T_nom_C)
        self.mu_scale = float(mu_scale)
        self.wear = float(wear)
        self._k = self.mu_scale * (1.0 - DRY_WEAR_DROP * self.wear) / interp1(DRY_TEMP_C, DRY_MU_REL, self.T_nom)
        self._seg = (1.0, 0.0, 0.0, 1.0, 0.0, 0.0)   # the last look-up's segment (none yet)

    def factor(self, T_C: float) -> float:
        """f at the friction-surface temperature T_C [degC]. The plant asks every few
        milliseconds at a slowly changing temperature: the last segment of the table is
        kept, and inside it the look-up is interp1's arithmetic without the search."""
        lo, hi, a, da, v, dv = self._seg
        if lo <= T_C < hi:
            return self._k * (v + (T_C - a) / da * dv)
        axis, vals = DRY_TEMP_C, DRY_MU_REL
        if axis[0] <= T_C < axis[-1]:
            i, _ = _axis_index(axis, T_C)
            self._seg = (axis[i], axis[i + 1], axis[i], axis[i + 1] - axis[i], vals[i], vals[i + 1] - vals[i])
        return self._k * interp1(axis, vals, T_C)
