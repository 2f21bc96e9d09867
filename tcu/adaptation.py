"""Learned ACL gain over oil temperature: pure functions of the shift record.

The ACL reports the torque its pressure gives at the nominal friction (GBX_Actuators
ACL_TqActual); the pack transmits ``g`` times that, g the friction the TCU does not know
(wear, oil, the part's tolerance). The calibration's map ``adaptation.acl_gain`` over
``adaptation.oil_points_C`` is the prior; a learned correction per oil point multiplies
it. The core sees the ACL torque as g x ACL_TqActual and commands T / g, so with g right
the plateau and the eq. 9 / 24 / 26 torques are the torques the car gets.

What a shift shows: in SYNC the gear is out and the main clutch closed, so eq. 18 with
the engine, read backwards, gives the true ACL torque:

    T_ACL = T_e - J_p* d(omega_p)/dt
    mean over the window:  T_ACL_mean = mean(T_e) - J_p* (omega_p(end) - omega_p(start)) / t

and the measured gain is T_ACL_mean / mean(ACL_TqActual). The window leaves out the
first ``skip_time``; a window shorter than ``min_time`` or with less mean torque than
``min_torque`` gives no measurement, and so does a shift in which, from its SYNC on, any
cycle had a message the record reads (ECU_Engine1, GBX_Speeds, GBX_Actuators) not OK, a
fault detected or LIMP (``spoil``; tcu.core): only a synchronisation with valid inputs
throughout teaches. A shift aborted by its own sync timeout with good inputs does teach
(the record is learned when the re-engagement completes): a wrong correction is what
makes the sync too slow, and it must be able to correct itself. A measurement differing from the map's gain by more
than ``plausible`` (relative) is ignored (counted in ``ad_rejects``), one within
``deadband`` moves nothing. Each accepted
measurement moves the correction of the two neighbouring oil points by their
interpolation weights times ``weight`` x error, limited to ``rate`` per shift. A
correction outside [gain_min, gain_max] (a bad NVM value, say) is a fault: the
correction falls back to 1 (the map) and ``ad_fault`` is set.

State (in TcuState, scalars only): ``ad_c0..ad_c2`` the corrections at the three oil
points (``ad_corr`` reads and sets them as a tuple), ``ad_n``,
``ad_t``, ``ad_Te``, ``ad_Tact``, ``ad_wp0``, ``ad_wp1`` the running record of the
synchronisation, ``ad_shifts``/``ad_rejects`` counters, ``ad_fault``.
"""
from __future__ import annotations


def _weights(points, T_oil: float) -> list[float]:
    """Linear interpolation weights of each oil point at T_oil (flat outside)."""
    n = len(points)
    w = [0.0] * n
    if T_oil <= points[0]:
        w[0] = 1.0
    elif T_oil >= points[-1]:
        w[-1] = 1.0
    else:
        for i in range(n - 1):
            a, b = points[i], points[i + 1]
            if a <= T_oil <= b:
                f = (T_oil - a) / (b - a)
                w[i], w[i + 1] = 1.0 - f, f
                break
    return w


def interp(points, values, T_oil: float) -> float:
    return sum(wi * vi for wi, vi in zip(_weights(points, T_oil), values))


def initial(cal) -> tuple[float, ...]:
    return tuple(1.0 for _ in cal.adaptation.oil_points_C)


def checked(cal, corr) -> tuple[tuple[float, ...], bool]:
    """(corrections, fault): values of the wrong length, not numbers or outside
    [gain_min, gain_max] give the defaults (1) and fault True."""
    ad = cal.adaptation
    try:
        vals = tuple(float(x) for x in corr)
    except (TypeError, ValueError):
        return initial(cal), True
    if len(vals) != len(ad.oil_points_C) or not all(ad.gain_min <= v <= ad.gain_max for v in vals):
        return initial(cal), True
    return vals, False


def gain(cal, corr, T_oil: float) -> float:
    """ACL gain in effect: the map times the learned correction at this oil temperature."""
    ad = cal.adaptation
    g = interp(ad.oil_points_C, ad.acl_gain, T_oil)
    if ad.enable:
        g *= interp(ad.oil_points_C, corr, T_oil)
    return g


def start(s) -> None:
    """A synchronisation starts: an empty record."""
    s.ad_n, s.ad_t, s.ad_Te, s.ad_Tact, s.ad_wp0, s.ad_wp1 = 0, 0.0, 0.0, 0.0, 0.0, 0.0


def spoil(s) -> None:
    """A message the record reads was not OK, a fault was detected or LIMP came during the
    shift: this shift's record gives no measurement (ad_n -1 until the next start)."""
    s.ad_n = -1


def record(s, cal, sync_time: float, T_e: float, T_ACL_act: float, omega_p: float) -> None:
    """One SYNC cycle (T_ACL_act as on the bus: the nominal torque of the pressure)."""
    if s.ad_n < 0 or sync_time < cal.adaptation.skip_time:
        return
    if s.ad_n == 0:
        s.ad_wp0 = omega_p
    else:
        s.ad_t += cal.cycle_time
        s.ad_Te += T_e
        s.ad_Tact += T_ACL_act
    s.ad_wp1 = omega_p
    s.ad_n += 1


def measured_gain(s, cal) -> float | None:
    """Eq. 18 read backwards over the recorded window; None without a measurement."""
    ad = cal.adaptation
    n = s.ad_n - 1
    if n < 1 or s.ad_t < ad.min_time:
        return None
    T_act = s.ad_Tact / n
    if T_act < ad.min_torque:
        return None
    T_true = s.ad_Te / n - cal.J_star * (s.ad_wp1 - s.ad_wp0) / s.ad_t
    return T_true / T_act


def learn(s, cal, T_oil: float) -> None:
    """The shift is done: move the corrections toward what its synchronisation showed."""
    ad = cal.adaptation
    g_meas = measured_gain(s, cal)
    start(s)
    if not ad.enable or g_meas is None:
        return
    g_map = interp(ad.oil_points_C, ad.acl_gain, T_oil)
    c_meas = g_meas / g_map
    c_now = interp(ad.oil_points_C, s.ad_corr, T_oil)
    if abs(c_meas - c_now) > ad.plausible * c_now or not ad.gain_min <= c_meas <= ad.gain_max:
        s.ad_rejects += 1
        return
    if abs(c_meas - c_now) <= ad.deadband * c_now:
        return
    step = max(-ad.rate, min(ad.rate, ad.weight * (c_meas - c_now)))
    w = _weights(ad.oil_points_C, T_oil)
    new = tuple(c + wi * step for c, wi in zip(s.ad_corr, w))
    s.ad_corr, fault = checked(cal, new)
    s.ad_fault = s.ad_fault or fault
    s.ad_shifts += 1


# ---------------------------------------------------------------- persistence
SECTION = "adaptation"


def to_json(s) -> dict:
    return {"acl_corr": list(s.ad_corr), "shifts": int(s.ad_shifts)}


def from_json(cal, data: dict) -> tuple[tuple[float, ...], int, str | None]:
    """(corrections, shifts, problem) from an NVM section; a missing section is no
    problem, a bad one gives the defaults and a one-line problem."""
    if not data:
        return initial(cal), 0, None
    corr, fault = checked(cal, data.get("acl_corr"))
    if fault:
        return corr, 0, (f"adaptation section: acl_corr {data.get('acl_corr')!r} is not "
                         f"{len(cal.adaptation.oil_points_C)} values in [{cal.adaptation.gain_min}, "
                         f"{cal.adaptation.gain_max}]; the defaults")
    shifts = data.get("shifts", 0)
    return corr, int(shifts) if isinstance(shifts, int) else 0, None
