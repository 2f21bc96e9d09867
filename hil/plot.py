"""plot.png (one run, laid out like Fig. 8 of the paper) and compare.png (ACL-AMT vs
AMT vs MT in the full-acceleration test, like Fig. 8 against Fig. 9: engine speed,
engine torque, gear, acceleration and vehicle speed).

Panels, against time, shift phases shaded (and in full colour on a strip on top, with
the faults injected (hatched, dashed lines), the TCU's detections (triangles, dotted
lines) and a killed process (X, dash-dot line), from the run's report.json); legends
beside the panels, never over the traces:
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

# one distinct hue per phase of a shift (neighbours in a shift never share one), strong
# enough to read on the phase strip; the panels below get the same colours lighter
PHASE_COLOURS = {
    "HANDOVER": "#f59e0b", "DISENGAGE": "#ef4444", "SYNC": "#3b82f6", "ENGAGE": "#a21caf",
    "RELEASE": "#22c55e", "TORQUE_CUT": "#f97316", "CLUTCH_OPEN": "#be185d",
    "SYNCHRONISER": "#0ea5e9", "CLUTCH_CLOSE": "#7c3aed", "TORQUE_RESUME": "#16a34a",
    "NEUTRAL": "#9ca3af", "ABORT": "#7f1d1d", "LAUNCH": "#a8a29e", "CREEP": "#d6d3d1",
    "MOTORING_ASSIST": "#06b6d4", "LIMP": "#4b5563",
}
PANEL_ALPHA = 0.22                 # shading behind the traces
FAULT_COLOUR = "#b91c1c"
KILL_COLOUR = "black"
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


def _legend_right(ax) -> None:
    """The legend beside the panel, never over its traces."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0,
                  frameon=False)


def _markers(out_dir: Path) -> tuple[list[dict], list[dict], dict | None]:
    """(injected faults, TCU detections, kill) from the run's report.json, if any."""
    import json
    try:
        r = json.loads((out_dir / "report.json").read_text())
    except (OSError, ValueError):
        return [], [], None
    faults = r.get("faults") or []
    # what the plant injected (its start events), else what the scenario planned
    injected = [f for f in faults if f.get("source") == "plant" and f.get("event") == "start"] or \
        [f for f in faults if f.get("source") == "scenario" and f.get("kind") != "kill"]
    detected = [f for f in r.get("faults") or [] if f.get("source") == "tcu" and f.get("t_s") is not None]
    return injected, detected, r.get("killed")


def _fault_label(f: dict) -> str:
    what = f.get("message") or f.get("name") or ""
    if isinstance(what, (list, tuple)):
        what = ",".join(what)
    return f"{f.get('kind')} {what}".strip()


def _phase_strip(ax, spans, injected, detected, killed, t_end: float) -> None:
    """Top strip: the TCU's phases in full colour (lower half), injected faults, the
    TCU's detections and a kill (upper half)."""
    for t0, t1, name in spans:
        ax.broken_barh([(t0, t1 - t0)], (0.0, 0.3), facecolors=PHASE_COLOURS[name], lw=0)
    for i, f in enumerate(injected):
        t0 = float(f.get("t_start_s") or 0.0)
        dur = f.get("duration_s")
        t1 = t0 + float(dur) if dur else t_end
        ax.broken_barh([(t0, max(t1 - t0, 0.02))], (0.58, 0.18), facecolors="none", edgecolors=FAULT_COLOUR,
                       hatch="////", lw=0.8)
        ax.annotate(_fault_label(f), (t0, 0.78), fontsize=7, color=FAULT_COLOUR, va="bottom", ha="left",
                    xytext=(0, 6 * (i % 2)), textcoords="offset points")
    for i, f in enumerate(detected):
        ax.plot([f["t_s"]], [0.42], marker="v", color=FAULT_COLOUR, ms=6, clip_on=False)
        if len(detected) <= 8:
            ax.annotate(str(f.get("code", "")), (f["t_s"], 0.42), fontsize=6, color=FAULT_COLOUR,
                        ha="left", va="center", xytext=(5, 0), textcoords="offset points")
    if killed is not None:
        ax.plot([killed["t_s"]], [0.67], marker="X", color=KILL_COLOUR, ms=9, clip_on=False)
        ax.annotate(f"SIGKILL {killed.get('node')}", (killed["t_s"], 0.78), fontsize=7, fontweight="bold",
                    color=KILL_COLOUR, va="bottom", ha="right", xytext=(-4, 0), textcoords="offset points")
    ax.set_ylim(0, 1.2)
    ax.set_yticks([])
    ax.set_ylabel("phase", rotation=0, ha="right", va="center", fontsize=8)
    for side in ("top", "right", "left"):
        ax.spines[side].set_visible(False)


def plot_run(out_dir: str | Path, trace: DecodedTrace | None = None, title: str | None = None,
             path: str | Path | None = None) -> Path:
    """DIR/plot.png (or ``path``) of the run in ``out_dir``."""
    fig = figure_run(out_dir, trace, title)
    path = Path(path) if path else Path(out_dir) / "plot.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_run(out_dir: str | Path, trace: DecodedTrace | None = None, title: str | None = None):
    """The matplotlib figure of plot.png (the caller saves and closes it)."""
    out_dir = Path(out_dir)
    if trace is None:
        trace = decode_trace(out_dir / "trace.log") if (out_dir / "trace.log").is_file() else DecodedTrace()
    truth = load_truth(out_dir / "plant.csv")
    s = _signals(truth, trace)
    injected, detected, killed = _markers(out_dir)
    fig, axes = plt.subplots(5, 1, figsize=(12, 11.5), sharex=True, layout="constrained",
                             gridspec_kw={"height_ratios": [0.6, 1, 1, 1, 1]})
    strip, axes = axes[0], axes[1:]
    spans = _phase_spans(*s["phase"]) if "phase" in s else []
    t_end = max([t1 for _, t1, _ in spans] + [float(v[0][-1]) for v in s.values() if len(v[0])] + [0.0])
    seen: list[str] = []
    for ax in axes:
        for t0, t1, name in spans:
            ax.axvspan(t0, t1, color=PHASE_COLOURS[name], alpha=PANEL_ALPHA, lw=0)
            if name not in seen:
                seen.append(name)
        for f in injected:
            ax.axvline(float(f.get("t_start_s") or 0.0), color=FAULT_COLOUR, lw=0.8, ls="--")
        for f in detected:
            ax.axvline(f["t_s"], color=FAULT_COLOUR, lw=0.6, ls=":")
        if killed is not None:
            ax.axvline(killed["t_s"], color=KILL_COLOUR, lw=1.2, ls="-.")
    _phase_strip(strip, spans, injected, detected, killed, t_end)
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    handles = [Patch(color=PHASE_COLOURS[n], label=n) for n in seen]
    if injected:
        handles.append(Patch(facecolor="none", edgecolor=FAULT_COLOUR, hatch="////", label="fault injected"))
    if detected:
        handles.append(Line2D([], [], color=FAULT_COLOUR, marker="v", ls=":", label="fault detected (TCU)"))
    if killed is not None:
        handles.append(Line2D([], [], color=KILL_COLOUR, marker="X", ls="-.", label="process killed"))
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 8), fontsize=8,
                   title="TCU shift phase (TCU_Status.ShiftPhase) and faults", title_fontsize=8)
    ax = axes[0]
    if "n_e" in s:
        ax.plot(*s["n_e"], color="tab:red", lw=1.2, label="engine speed n_e")
    if "n_p" in s:
        ax.plot(*s["n_p"], color="tab:blue", lw=1.0, ls="--", label="primary shaft n_p")
    ax.set_ylabel("speed [rpm]")
    _legend_right(ax)
    ax = axes[1]
    if "T_e" in s:
        ax.plot(*s["T_e"], color="tab:red", lw=1.2, label="engine torque T_e")
    if "T_ACL" in s:
        ax.plot(*s["T_ACL"], color="tab:green", lw=1.2, label="ACL torque T_ACL")
    ax.set_ylabel("torque [Nm]")
    _legend_right(ax)
    ax = axes[2]
    if "gear" in s:
        ax.step(*s["gear"], where="post", color="k", lw=1.4, label="actual gear\n(0 = none engaged)")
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
                            (tp[i], 5.25), fontsize=7, ha="left", va="top", color="0.25")
            prev_in = now_in
    ax.set_ylabel("gear [-]")
    ax.set_yticks(range(0, 6))
    ax.set_ylim(-0.3, 5.4)
    _legend_right(ax)
    ax = axes[3]
    if "a" in s:
        ax.plot(*s["a"], color="tab:blue", lw=1.0, label="acceleration [m/s^2]")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_ylabel("acceleration [m/s^2]", color="tab:blue")
    ax.set_xlabel("time [s]")
    handles, labels = ax.get_legend_handles_labels()
    if "v" in s:
        ax2 = ax.twinx()
        ax2.plot(*s["v"], color="tab:gray", lw=1.2, label="vehicle speed [km/h]")
        ax2.set_ylabel("speed [km/h]", color="tab:gray")
        h2, l2 = ax2.get_legend_handles_labels()
        handles, labels = handles + h2, labels + l2
    if handles:
        ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.06, 1.0), fontsize=8,
                  borderaxespad=0.0, frameon=False)
    fig.suptitle(title or "HIL run (cf. Fig. 8 of the paper)")
    return fig


def plot_compare(runs: dict[str, str | Path], path: str | Path, title: str | None = None) -> Path:
    """runs: strategy (acl, amt, mt) -> run directory."""
    fig = figure_compare(runs, title)
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_compare(runs: dict[str, str | Path], title: str | None = None):
    """The matplotlib figure of compare.png (the caller saves and closes it)."""
    fig, axes = plt.subplots(5, 1, figsize=(12, 12), sharex=True, layout="constrained")
    for strat, d in runs.items():
        d = Path(d)
        trace = decode_trace(d / "trace.log") if (d / "trace.log").is_file() else DecodedTrace()
        s = _signals(load_truth(d / "plant.csv"), trace)
        label, colour = STRATEGY_STYLE.get(strat, (strat, None))
        if "n_e" in s:
            axes[0].plot(*s["n_e"], color=colour, lw=1.0, label=label)
        if "T_e" in s:
            axes[1].plot(*s["T_e"], color=colour, lw=1.0, label=label)
        if "gear" in s:
            axes[2].step(*s["gear"], where="post", color=colour, lw=1.2, label=label)
        if "a" in s:
            axes[3].plot(*s["a"], color=colour, lw=1.0, label=label)
        if "v" in s:
            axes[4].plot(*s["v"], color=colour, lw=1.2, label=label)
    axes[0].set_ylabel("engine speed [rpm]")
    axes[1].set_ylabel("engine torque [Nm]")
    axes[2].set_ylabel("actual gear [-]\n(0 = none engaged)")
    axes[2].set_yticks(range(0, 6))
    axes[3].set_ylabel("acceleration [m/s^2]")
    axes[3].axhline(0.0, color="0.5", lw=0.6)
    axes[4].set_ylabel("vehicle speed [km/h]")
    axes[4].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        _legend_right(ax)
    fig.suptitle(title or "Full acceleration: ACL-AMT vs AMT vs MT (cf. Fig. 8 and 9)")
    return fig
