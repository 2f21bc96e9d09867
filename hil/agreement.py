"""The vehicle file and the TCU calibration must describe the same car.

The TCU holds its own model of the car in its calibration (``vehicle.*``, ``engine.*``,
and a few actuator limits); the plant reads the vehicle file. They meet only on the bus,
so nothing else would notice a calibration written for another car: a 330 Nm engine
with the shipped calibration has every handover cut at the calibration's 255 Nm, a
wrong 2nd-gear ratio makes the TCU synchronise to the wrong speed.

``COUPLED`` is the one list of the keys that must agree (the calibration key, what of
the vehicle file it must equal or bound, the unit); ``check(vehicle, cal)`` compares
them, ``derive(vehicle, base_text)`` writes a calibration whose coupled keys come
from the vehicle file (``hil calibrate``), every other key from a base calibration.
This module is in the bench layer: the plant and the TCU never import each other.
"""
from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from typing import Any, Callable

from plant.params import Vehicle
from tcu.calibration import Calibration, CalibrationError, validate

REL_TOL = 1e-6


@dataclass(frozen=True)
class Coupling:
    cal_key: str                      # "section.key" of tcu/calibration.py SCHEMA
    vehicle_key: str                  # what of the vehicle file, as a user reads it
    value: Callable[[Vehicle], Any]   # that quantity from a loaded vehicle
    relation: str                     # "eq" (must equal: derived), "le"/"ge" (must be <= / >=)
    unit: str
    why: str
    rel_tol: float = 0.0              # "eq" within this relative band (a quantity a car varies in use)


def _v(section: str, key: str) -> Callable[[Vehicle], Any]:
    return lambda veh: getattr(getattr(veh, section), key)


COUPLED: tuple[Coupling, ...] = (
    Coupling("vehicle.gear_ratios", "driveline.tau", lambda v: tuple(v.driveline.tau), "eq", "-",
             "the TCU synchronises the primary shaft to omega_s * tau_(i+1) (eq. 1, 25)"),
    Coupling("vehicle.final_ratio", "driveline.tau_f", _v("driveline", "tau_f"), "eq", "-",
             "vehicle speed from the secondary shaft (plausibility)"),
    Coupling("vehicle.wheel_radius", "vehicle.wheel_radius_m", _v("vehicle", "wheel_radius_m"), "eq", "m",
             "vehicle speed from the secondary shaft (plausibility)"),
    Coupling("vehicle.J_e", "driveline.J_e", _v("driveline", "J_e"), "eq", "kg m^2",
             "J* of the eq. 24 feed-forward"),
    Coupling("vehicle.J_p", "driveline.J_p", _v("driveline", "J_p"), "eq", "kg m^2",
             "J* of the eq. 24 feed-forward"),
    Coupling("engine.T_max", "max(engine.full_load_Nm)", lambda v: max(v.engine.full_load_Nm), "eq", "Nm",
             "ceiling of every torque request: a lower one cuts the engine in every handover"),
    Coupling("vehicle.mass", "vehicle.mass_kg + vehicle.J_wheels / vehicle.wheel_radius_m^2",
             lambda v: v.vehicle.mass_kg + v.vehicle.J_wheels / v.vehicle.wheel_radius_m ** 2, "eq", "kg",
             "the ACL's push on the car in the gap (eq. 22), which the sync plan must follow; the jerk-"
             "limited shift trajectories and the kick-down's predicted acceleration; a loaded car "
             "weighs more than its nominal mass, so within 40 % it agrees", rel_tol=0.4),
    Coupling("engine.full_load_rpm", "engine.speed_rpm", lambda v: tuple(v.engine.speed_rpm), "eq", "rpm",
             "the TCU's full-load model: the ACL plateau planned on the engine's torque at the sync's "
             "end (tcu.planning), the kick-down's predicted acceleration"),
    Coupling("engine.full_load_Nm", "engine.full_load_Nm", lambda v: tuple(v.engine.full_load_Nm), "eq", "Nm",
             "the TCU's full-load model (with engine.full_load_rpm)"),
    Coupling("engine.idle_rpm", "engine.idle_rpm", _v("engine", "idle_rpm"), "eq", "rpm",
             "idle speed assumed when the ECU sends none"),
    Coupling("engine.response_time", "engine.tau_air_s", _v("engine", "tau_air_s"), "eq", "s",
             "expected torque response (supervision: TORQUE_INTERVENTION_IGNORED)"),
    Coupling("engine.response_time_fast", "engine.tau_fast_s", _v("engine", "tau_fast_s"), "eq", "s",
             "expected torque response of a shift's fast-path requests (supervision: TORQUE_INTERVENTION_IGNORED)"),
    Coupling("engine.max_rpm", "engine.rev_limit_rpm", _v("engine", "rev_limit_rpm"), "ge", "rpm",
             "a speed over the plausibility ceiling is a fault: the limiter must lie under it"),
    Coupling("schedule.upshift_rpm", "engine.rev_limit_rpm", _v("engine", "rev_limit_rpm"), "le", "rpm",
             "an upshift line over the rev limiter is never reached"),
    Coupling("traction.driven_axle", "vehicle.drive", _v("vehicle", "drive"), "eq", "-",
             "the wheel-slip control compares the driven axle's wheel speeds with the other axle's"),
    Coupling("clutch.T_full", "clutch.T_max_Nm", _v("clutch", "T_max_Nm"), "eq", "Nm",
             "main clutch capacity commanded in gear"),
    Coupling("acl.T_cap", "acl.T_max_Nm", _v("acl", "T_max_Nm"), "eq", "Nm",
             "largest ACL request"),
    Coupling("supervision.acl_response_time", "acl.tau_s", _v("acl", "tau_s"), "eq", "s",
             "expected ACL pressure response (supervision: ACL_NOT_FOLLOWING)"),
    Coupling("sleeve.blocker_mm", "synchroniser.x_blocker_mm", _v("synchroniser", "x_blocker_mm"), "eq", "mm",
             "blocker-ring contact"),
    Coupling("sleeve.engaged_mm", "synchroniser.x_engaged_mm", _v("synchroniser", "x_engaged_mm"), "le", "mm",
             "the engaged threshold must be reachable by the sleeve"),
)


@dataclass(frozen=True)
class Mismatch:
    coupling: Coupling
    cal_value: Any
    vehicle_value: Any

    def text(self) -> str:
        c = self.coupling
        rel = {"eq": "!=", "le": "must be <=", "ge": "must be >="}[c.relation]
        unit = "" if c.unit == "-" else f" {c.unit}"
        cv, vv, ck, vk = self.cal_value, self.vehicle_value, c.cal_key, c.vehicle_key
        if isinstance(cv, (list, tuple)) and isinstance(vv, (list, tuple)) and len(cv) == len(vv):
            i = next(i for i, (a, b) in enumerate(zip(cv, vv)) if not _close(a, b))
            cv, vv, ck, vk = cv[i], vv[i], f"{ck}[{i}]", f"{vk}[{i}]"
        elif isinstance(cv, (list, tuple)) and not isinstance(vv, (list, tuple)):
            bad = [x for x in cv if not _agrees(c, x, vv)]
            cv = bad[0] if bad else cv
        band = f" (beyond +-{c.rel_tol:.0%})" if c.rel_tol else ""
        return f"{ck} = {_show(cv)}{unit} {rel} the vehicle's {vk} = {_show(vv)}{unit}{band}"


def _show(v: Any) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_show(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _cal_value(cal: Calibration, key: str) -> Any:
    sec, _, k = key.partition(".")
    return getattr(getattr(cal, sec), k)


def _close(a: float, b: float, rel_tol: float = REL_TOL) -> bool:
    return math.isclose(float(a), float(b), rel_tol=max(rel_tol, REL_TOL), abs_tol=1e-12)


def _agrees(c: Coupling, cv: Any, vv: Any, strict: bool = False) -> bool:
    """Whether the calibration's value ``cv`` fits the vehicle's ``vv``; ``strict``: an
    "eq" key exactly (what a derived calibration writes), else within its rel_tol."""
    if isinstance(vv, str):
        return cv == vv
    if c.relation == "eq":
        tol = REL_TOL if strict else c.rel_tol
        if isinstance(vv, (list, tuple)):
            return len(cv) == len(vv) and all(_close(a, b, tol) for a, b in zip(cv, vv))
        return _close(cv, vv, tol)
    values = cv if isinstance(cv, (list, tuple)) else (cv,)
    if c.relation == "le":
        return all(x <= vv or _close(x, vv) for x in values)
    return all(x >= vv or _close(x, vv) for x in values)


def check(vehicle: Vehicle, cal: Calibration) -> list[Mismatch]:
    """Every coupled key on which the calibration and the vehicle disagree."""
    out = []
    for c in COUPLED:
        cv, vv = _cal_value(cal, c.cal_key), c.value(vehicle)
        if not _agrees(c, cv, vv):
            out.append(Mismatch(c, cv, vv))
    return out


def mismatch_line(mismatches: list[Mismatch], vehicle_src: str, cal_src: str) -> str:
    """One line naming every disagreement and the way out."""
    what = "; ".join(m.text() for m in mismatches)
    return (f"calibration {cal_src} does not fit vehicle {vehicle_src}: {what} "
            f"(derive one: hil calibrate --vehicle {vehicle_src} --out hil-out/my_cal.toml; "
            f"or run anyway with --allow-mismatch)")


# --------------------------------------------------- control keys scaled to the car
# The sync PID and the trajectories' shuffle modes are tuned on the car the base calibration was made
# for (the shipped one: the reference sedan); a derived calibration scales them with the
# physics that set them, so that another car gets the same loop and the same shaping:
#
#   sync.kp, sync.ki    x J*_car / J*_base   (J* = J_e + J_p, eq. 18: the same closed-loop
#                       time constant J*/kp and integral time kp/ki of the eq. 26 PID)
#   sync.i_limit, sync.out_limit  x T_max_car / T_max_base  (the same share of the engine)
#   upshift.T_acl_max   the larger of the base's gap acceleration (eq. 22: x m R / (tau_V tau_f))
#                       and the base's share of the engine (x T_max_car / T_max_base), at most
#                       the ACL's capacity acl.T_cap (tcu/planning.py narrows it per shift)
#   comfort.shuffle_hz[i]  x f_i,car / f_i,base  (the shuffle mode the torque trajectories
#                       shape against: the mode of the half-shafts k_ds between the
#                       vehicle, m R^2 + J_wheels, and the driveline coupled through gear i,
#                       J* (tau_i tau_f)^2 + J_s tau_f^2: f_i = sqrt(k (1/J_1 + 1/J_2)) / 2 pi,
#                       k = k_ds, or k_ds in series with an elastic mount's k_m = J_m (2 pi f_m)^2;
#                       the base's tuned values carry what the formula leaves out)
#   launch.spin_kp, launch.spin_ki  x K_base / K_car, K = tau_1 tau_f R / J_drv: the slip
#                       acceleration of the driven wheels per Nm of slipping-clutch torque
#                       (J_drv: the driven side at the wheels, J_p (tau_1 tau_f)^2 + J_s tau_f^2
#                       + half of J_wheels): the same loop of the launch's traction cap
#   launch.rpm_target_max  at most n_fall_car - (n_fall_base - base value), n_fall the speed
#                       over the torque peak where the full load falls under FALL_SHARE of
#                       the peak: the launch locks up, and runs the 0.5 s after it, on the
#                       flat of the curve as on the base car (an estate's curve that falls
#                       from 2500 rpm gets its launch held lower; never over the base's value)
#
# The base car is the vehicle file the base calibration was tuned on (BASE_VEHICLE for
# the shipped calibration). Values are rounded to 4 significant digits.
SCALED_KEYS = ("sync.kp", "sync.ki", "sync.i_limit", "sync.out_limit", "upshift.T_acl_max",
               "comfort.shuffle_hz", "launch.spin_kp", "launch.spin_ki", "launch.rpm_target_max")
FALL_SHARE = 0.97


def J_star(vehicle: Vehicle) -> float:
    return vehicle.driveline.J_e + vehicle.driveline.J_p


def shuffle_hz(vehicle: Vehicle) -> tuple[float, ...]:
    """Hz, the first torsional mode with gear i engaged, per gear (see above)."""
    d, v = vehicle.driveline, vehicle.vehicle
    J2 = v.mass_kg * v.wheel_radius_m ** 2 + v.J_wheels
    k = d.k_ds
    m = vehicle.mount
    if m.model == "elastic":
        # the block's roll on its mounts in series with the half-shafts (they carry the same
        # torque, docs/plant.md "Engine mount"): k_m = J_m (2 pi f_m)^2
        k_m = m.J_kgm2 * (2.0 * math.pi * m.f_Hz) ** 2
        k = k * k_m / (k + k_m)
    out = []
    for tau in d.tau:
        J1 = J_star(vehicle) * (tau * d.tau_f) ** 2 + d.J_s * d.tau_f ** 2
        out.append(math.sqrt(k * (1.0 / J1 + 1.0 / J2)) / (2.0 * math.pi))
    return tuple(out)


def spin_gain(vehicle: Vehicle) -> float:
    """(m/s^2)/Nm, the driven wheels' slip acceleration per Nm of the slipping clutch in 1st."""
    d, v = vehicle.driveline, vehicle.vehicle
    k = d.tau[0] * d.tau_f
    J_drv = d.J_p * k * k + d.J_s * d.tau_f ** 2 + 0.5 * v.J_wheels
    return k * v.wheel_radius_m / J_drv


def fall_rpm(vehicle: Vehicle, share: float = FALL_SHARE) -> float:
    """rpm, over the full-load peak the speed where the torque falls under share x the peak."""
    n, T = vehicle.engine.speed_rpm, vehicle.engine.full_load_Nm
    top = max(T)
    i = T.index(top)
    lim = share * top
    for j in range(i, len(T) - 1):
        if T[j + 1] < lim:
            return n[j] + (n[j + 1] - n[j]) * (T[j] - lim) / (T[j] - T[j + 1])
    return n[-1]


def _sig4(x: float) -> float:
    return float(f"{x:.4g}")


def scaled_values(vehicle: Vehicle, base: Calibration, base_vehicle: Vehicle) -> dict[str, Any]:
    """The SCALED_KEYS of a calibration for ``vehicle`` from ``base`` (tuned on ``base_vehicle``)."""
    rj = J_star(vehicle) / J_star(base_vehicle)
    rt = max(vehicle.engine.full_load_Nm) / max(base_vehicle.engine.full_load_Nm)
    f_car, f_base = shuffle_hz(vehicle), shuffle_hz(base_vehicle)

    def push(veh: Vehicle) -> float:     # Nm of ACL torque per m/s^2 in the gap (eq. 22)
        m = veh.vehicle.mass_kg + veh.vehicle.J_wheels / veh.vehicle.wheel_radius_m ** 2
        return m * veh.vehicle.wheel_radius_m / (veh.driveline.tau[4] * veh.driveline.tau_f)
    T_acl = max(base.upshift.T_acl_max * push(vehicle) / push(base_vehicle), base.upshift.T_acl_max * rt)
    rk = spin_gain(base_vehicle) / spin_gain(vehicle)
    n_t = min(base.launch.rpm_target_max,
              fall_rpm(vehicle) - (fall_rpm(base_vehicle) - base.launch.rpm_target_max))
    return {
        "launch.spin_kp": _sig4(base.launch.spin_kp * rk), "launch.spin_ki": _sig4(base.launch.spin_ki * rk),
        "launch.rpm_target_max": _sig4(max(n_t, base.launch.rpm_target_min)),
        "sync.kp": _sig4(base.sync.kp * rj), "sync.ki": _sig4(base.sync.ki * rj),
        "sync.i_limit": _sig4(base.sync.i_limit * rt), "sync.out_limit": _sig4(base.sync.out_limit * rt),
        "upshift.T_acl_max": _sig4(min(T_acl, vehicle.acl.T_max_Nm)),
        # the shuffle mode the trajectories shape against (tcu core, docs/comfort.md): the
        # base's tuned frequencies moved by the ratio of the two cars' computed modes
        "comfort.shuffle_hz": [_sig4(f * fc / fb) for f, fb, fc in zip(base.comfort.shuffle_hz, f_base, f_car)],
    }


def base_vehicle() -> Vehicle:
    """The car the shipped calibration was tuned on (the reference sedan)."""
    from plant.params import load_vehicle
    return load_vehicle()


# ------------------------------------------------------------------------- derive
class DeriveError(ValueError):
    """The base calibration cannot be rewritten, or the result is refused."""


def _toml(v: Any) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        r = repr(v)
        return r if ("." in r or "e" in r or "inf" in r or "nan" in r) else r + ".0"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)


def _set_key(text: str, section: str, key: str, value: Any) -> str:
    """``text`` (a calibration TOML) with ``[section] key = value`` replaced in place,
    its comment kept."""
    lines = text.splitlines(keepends=True)
    cur = ""
    rx = re.compile(rf"^(\s*{re.escape(key)}\s*=\s*)([^#\n]*?)(\s*(#.*)?)(\r?\n)?$")
    for i, line in enumerate(lines):
        head = re.match(r"^\s*\[([^\]]+)\]", line)
        if head:
            cur = head.group(1).strip()
            continue
        if cur == section:
            m = rx.match(line)
            if m:
                new = _toml(value)
                if m.group(3):                       # keep the comment's column
                    new = new.ljust(len(m.group(2)))
                lines[i] = m.group(1) + new + (m.group(3) or "") + (m.group(5) or "")
                return "".join(lines)
    raise DeriveError(f"calibration key '{section}.{key}' not found on a line of its own in the base file")


def derive(vehicle: Vehicle, base_text: str, base_src: str, header: str = "",
           tuned_on: Vehicle | None = None) -> tuple[str, Calibration]:
    """A calibration text whose "eq" coupled keys come from ``vehicle``, the SCALED_KEYS
    scaled from the base to it (``tuned_on``: the car the base was tuned on, default the
    reference sedan), everything else from ``base_text`` (comments kept); validated, and
    checked against the vehicle. Raises DeriveError naming the key when that cannot be done."""
    text = base_text
    try:
        base = validate(tomllib.loads(base_text), source=base_src)
    except (tomllib.TOMLDecodeError, CalibrationError) as e:
        raise DeriveError(f"base calibration {base_src}: {e}") from None
    for c in COUPLED:
        value = c.value(vehicle)
        if c.relation != "eq" or _agrees(c, _cal_value(base, c.cal_key), value, strict=True):
            continue                         # keys that agree keep their text
        sec, _, key = c.cal_key.partition(".")
        if isinstance(value, (list, tuple)):
            value = [float(x) for x in value]
        elif not isinstance(value, str):
            value = float(value)
        text = _set_key(text, sec, key, value)
    for ck, value in scaled_values(vehicle, base, tuned_on or base_vehicle()).items():
        if value != _cal_value(base, ck) and not (isinstance(value, list) and
                                                  tuple(value) == tuple(_cal_value(base, ck))):
            sec, _, key = ck.partition(".")
            text = _set_key(text, sec, key, value)
    try:
        cal = validate(tomllib.loads(text), source=base_src)
    except tomllib.TOMLDecodeError as e:
        raise DeriveError(f"the rewritten {base_src} is no longer valid TOML ({e}): write its "
                          f"coupled keys on one line each") from None
    except CalibrationError as e:
        raise DeriveError(f"the derived calibration is refused: {e} (edit that key in the base "
                          f"calibration {base_src})") from None
    left = check(vehicle, cal)
    if left:
        raise DeriveError("the derived calibration still does not fit the vehicle: "
                          + "; ".join(m.text() for m in left) + f" (edit these keys in {base_src})")
    return (header + text) if header else text, cal
