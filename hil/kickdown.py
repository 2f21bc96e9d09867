"""Is a kick-down worth it? The same scenario once more, in process, with kick-down off.

Rule: a scenario has a kick-down when it starts rolling (initial
speed over KICKDOWN_MIN_SPEED_MPS) and its pedal schedule crosses KICKDOWN_PEDAL upward
at some t_k. The reference is the same run (same vehicle, calibration, strategy, DBC)
with the TCU's kick-down disabled (``schedule.kickdown_pedal = 1`` and
``schedule.kickdown_rate`` at its maximum: no pedal movement can arm it). The report's
``kickdown_gain_kph`` is the vehicle speed (plant truth) at t_k + KICKDOWN_HORIZON_S
of the run minus that of the reference; the target is > 0.
"""
from __future__ import annotations

from typing import Any

KICKDOWN_PEDAL = 0.95               # the reference calibration's schedule.kickdown_pedal
KICKDOWN_HORIZON_S = 3.0
KICKDOWN_MIN_SPEED_MPS = 2.0
KICKDOWN_OFF = {"schedule.kickdown_pedal": 1.0, "schedule.kickdown_rate": 100.0}


def pedal_time(sc) -> float | None:
    """s, the first upward crossing of KICKDOWN_PEDAL by the scenario's pedal in a run
    that starts rolling; None if there is none (or it comes too late to be judged)."""
    if sc.v0_mps <= KICKDOWN_MIN_SPEED_MPS:
        return None
    dt = 0.01
    prev = sc.pedal(0.0)
    n = int(round((sc.duration_s - KICKDOWN_HORIZON_S) / dt))
    for k in range(1, n + 1):
        p = sc.pedal(k * dt)
        if p >= KICKDOWN_PEDAL > prev:
            return round(k * dt, 3)
        prev = p
    return None


def reference(sc, vehicle=None, calibration: str | None = None, strategy: str | None = None,
              dbc=None) -> dict[str, Any] | None:
    """{"t_pedal_s", "t_judge_s", "v_ref_kph"} of the run with kick-down off, or None."""
    t_k = pedal_time(sc)
    if t_k is None:
        return None
    from hil import inproc
    from tcu.calibration import load_calibration
    cal = load_calibration(calibration, overrides=KICKDOWN_OFF)
    t_judge = t_k + KICKDOWN_HORIZON_S
    seen: dict[str, float] = {}

    def progress(k, node):
        if "v" not in seen and node.t >= t_judge - 1e-9:
            seen["v"] = node.model.v_veh * 3.6

    inproc.run(sc, vehicle=vehicle, calibration=cal, strategy=strategy, out=None, record=False,
               dbc=dbc, progress=progress)
    if "v" not in seen:
        return None
    return {"t_pedal_s": t_k, "t_judge_s": round(t_judge, 3), "v_ref_kph": round(seen["v"], 2)}
