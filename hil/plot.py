"""plot.png (one run, laid out like Fig. 8 of the paper) and compare.png (ACL-AMT vs
AMT vs MT in the full-acceleration test, like Fig. 8 against Fig. 9).

Panels, against time, shift phases shaded:
  1. engine speed n_e and primary shaft speed n_p [rpm]
  2. engine torque T_e and ACL torque T_ACL [Nm]
  3. actual gear (plant: engaged dog clutch, 0 = none) and target gear (TCU) [-]
  4. vehicle acceleration [m/s^2] and vehicle speed [km/h]
Signals from plant.csv where there is one, else from the bus trace.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hil.report import PHASE_NAMES, load_truth  # noqa: E402
from hil.trace import DecodedTrace, decode_trace  # noqa: E402

PHASE_COLOURS = {
    "HANDOVER": "#fde68a", "DISENGAGE": "#fca5a5", "SYNC": "#93c5fd", "ENGAGE": "#c4b5fd",
    "RELEASE": "#86efac", "TORQUE_CUT": "#fdba74", "CLUTCH_OPEN": "#fca5a5",
    "SYNCHRONISER": "#93c5fd", "CLUTCH_CLOSE": "#c4b5fd", "TORQUE_RESUME": "#86efac",
    "NEUTRAL": "#e5e7eb", "ABORT": "#f87171", "LAUNCH": "#e7e5e4", "CREEP": "#f5f5f4", "MOTORING_ASSIST": "#e0f2fe",
}
STRATEGY_STYLE = {"acl": ("ACL-AMT", "tab:blue"), "amt": ("AMT", "tab:orange"), "mt": ("MT", "tab:red")}


def _signals(truth: dict | None, trace: DecodedTrace) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """name -> (t, values) for the plotted quantities."""
    s: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if truth is not None:
        t = truth["t_s"]
        for key, col in (("n_e", "n_e_rpm"), ("n_p", "n_p_rpm"), ("T_e", "T_e_Nm"),
                         ("T_ACL", "T_ACL_Nm"), ("gear", "gear_engaged"), ("a", "a_mps2"),
                         ("v", "v_kph")):
            s[key] = (t, truth[col].astype(float))
    else:
        e1, gs, ga, vd = (trace.get(n) for n in ("ECU_Engine1", "GBX_Speeds", "GBX_Actuators", "VEH_Dynamics"))
        if e1 is not None:
            s["n_e"] = (e1.t, e1["EngineSpeed"])
            s["T_e"] = (e1.t, e1["EngineTqActual"])
        if gs is not None:
            s["n_p"] = (gs.t, gs["PrimaryShaftSpeed"])
        if ga is not None:
            s["T_ACL"] = (ga.t, ga["ACL_TqActual"])
        if vd is not None:
            s["a"] = (vd.t, vd["LongAccel"])
            s["v"] = (vd.t, vd["VehicleSpeed"])
    st = trace.get("TCU_Status")
    if st is not None:
        s["target"] = (st.t, st["TargetGear"])
        if "gear" not in s:
            s["gear"] = (st.t, st["CurrentGear"])
        s["phase"] = (st.t, st["ShiftPhase"])
    return s


def _phase_spans(t: np.ndarray, phase: np.ndarray) -> list[tuple[float, float, str]]:
    spans = []
    if len(t) == 0:
        return spans
    p = phase.astype(int)
    start = 0
    for i in range(1, len(p) + 1):
        if i == len(p) or p[i] != p[start]:
            name = PHASE_NAMES.get(int(p[start]), "?")
            if name in PHASE_COLOURS:
                t1 = t[i] if i < len(t) else t[-1] + 0.01
                spans.append((float(t[start]), float(t1), name))
            start = i
    return spans


def plot_run(out_dir: str | Path, trace: DecodedTrace | None = None, title: str | None = None,
             path: str | Path | None = None) -> Path:
    out_dir = Path(out_dir)
    if trace is None:
        trace = decode_trace(out_dir / "trace.log") if (out_dir / "trace.log").is_file() else DecodedTrace()
    truth = load_truth(out_dir / "plant.csv")
    s = _signals(truth, trace)
    fig, axes = plt.subplots(4, 1, figsize=(11, 10.5), sharex=True, layout="constrained")
    spans = _phase_spans(*s["phase"]) if "phase" in s else []
    seen: list[str] = []
    for ax in axes:
        for t0, t1, name in spans:
            ax.axvspan(t0, t1, color=PHASE_COLOURS[name], alpha=0.6, lw=0)
            if name not in seen:
                seen.append(name)
    if seen:
        from matplotlib.patches import Patch
        fig.legend(handles=[Patch(color=PHASE_COLOURS[n], alpha=0.6, label=n) for n in seen],
                   loc="outside lower center", ncol=min(len(seen), 7), fontsize=8,
                   title="TCU shift phase (TCU_Status.ShiftPhase)", title_fontsize=8)
    ax = axes[0]
    if "n_e" in s:
        ax.plot(*s["n_e"], color="tab:red", lw=1.2, label="engine speed n_e")
    if "n_p" in s:
        ax.plot(*s["n_p"], color="tab:blue", lw=1.0, ls="--", label="primary shaft n_p")
    ax.set_ylabel("speed [rpm]")
    ax.legend(loc="lower right", fontsize=8)
    ax = axes[1]
    if "T_e" in s:
        ax.plot(*s["T_e"], color="tab:red", lw=1.2, label="engine torque T_e")
    if "T_ACL" in s:
        ax.plot(*s["T_ACL"], color="tab:green", lw=1.2, label="ACL torque T_ACL")
    ax.set_ylabel("torque [Nm]")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[2]
    if "gear" in s:
        ax.step(*s["gear"], where="post", color="k", lw=1.4, label="actual gear (0 = none engaged)")
    if "target" in s:
        ax.step(*s["target"], where="post", color="tab:purple", lw=1.0, ls="--", label="target gear")
    if "phase" in s and "target" in s:
        from hil.report import SHIFT_PHASES
        tp, ph = s["phase"]
        tt, tg = s["target"]
        prev_in = False
        for i in range(len(tp)):
            now_in = int(ph[i]) in SHIFT_PHASES
            if now_in and not prev_in and i > 0:
                g0 = int(s["gear"][1][min(np.searchsorted(s["gear"][0], tp[i]), len(s["gear"][1]) - 1)]) \
                    if "gear" in s else None
                ax.annotate(f"{g0}->{int(tg[i])}" if g0 is not None else f"->{int(tg[i])}",
                            (tp[i], 4.9), fontsize=7, ha="left", va="top", color="0.25")
            prev_in = now_in
    ax.set_ylabel("gear [-]")
    ax.set_yticks(range(0, 6))
    ax.set_ylim(-0.3, 5.3)
    ax.legend(loc="lower right", fontsize=8)
    ax = axes[3]
    if "a" in s:
        ax.plot(*s["a"], color="tab:blue", lw=1.0, label="acceleration")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_ylabel("acceleration [m/s^2]", color="tab:blue")
    ax.set_xlabel("time [s]")
    if "v" in s:
        ax2 = ax.twinx()
        ax2.plot(*s["v"], color="tab:gray", lw=1.2, label="vehicle speed")
        ax2.set_ylabel("speed [km/h]", color="tab:gray")
    fig.suptitle(title or "HIL run (cf. Fig. 8 of the paper)")
    path = Path(path) if path else out_dir / "plot.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_compare(runs: dict[str, str | Path], path: str | Path, title: str | None = None) -> Path:
    """runs: strategy (acl, amt, mt) -> run directory."""
    fig, axes = plt.subplots(4, 1, figsize=(11, 10), sharex=True, constrained_layout=True)
    for strat, d in runs.items():
        d = Path(d)
        trace = decode_trace(d / "trace.log") if (d / "trace.log").is_file() else DecodedTrace()
        s = _signals(load_truth(d / "plant.csv"), trace)
        label, colour = STRATEGY_STYLE.get(strat, (strat, None))
        if "n_e" in s:
            axes[0].plot(*s["n_e"], color=colour, lw=1.0, label=label)
        if "T_e" in s:
            axes[1].plot(*s["T_e"], color=colour, lw=1.0, label=f"{label} T_e")
        if "gear" in s:
            axes[2].step(*s["gear"], where="post", color=colour, lw=1.2, label=label)
        if "a" in s:
            axes[3].plot(*s["a"], color=colour, lw=1.0, label=label)
    axes[0].set_ylabel("engine speed [rpm]")
    axes[1].set_ylabel("engine torque [Nm]")
    axes[2].set_ylabel("actual gear [-]")
    axes[2].set_yticks(range(0, 6))
    axes[3].set_ylabel("acceleration [m/s^2]")
    axes[3].axhline(0.0, color="0.5", lw=0.6)
    axes[3].set_xlabel("time [s]")
    for ax in axes:
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(title or "Full acceleration: ACL-AMT vs AMT vs MT (cf. Fig. 8 and 9)")
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
