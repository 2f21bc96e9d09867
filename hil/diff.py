"""``hil diff A B``: two run directories side by side, shift by shift.

Each run's report.json is read (or, where a run has none, built from its trace.log,
plant.csv and events.json without writing into the run). Shifts are paired by what
they are: the k-th ``1->2 upshift`` of A with the k-th ``1->2 upshift`` of B, in the
order they happened (the power-up gear adoption is left out); a shift only one run
has is listed with "-" on the other side. For each pair: start time, engine speed at
the start (the shift speed), duration, the time in each phase, gearless time, gearless
acceleration min / mean, peak jerk, ACL and main-clutch energies, engage slip; the
difference B - A where both have a value.

Writes OUT/diff.md, OUT/diff.json and OUT/diff.png (engine speed, acceleration and
vehicle speed of both runs over time, and the duration of each paired shift); prints
the table. A and B are only read.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

# (key in a report's shift, label, unit, decimals)
QUANTITIES: tuple[tuple[str, str, str, int], ...] = (
    ("t_start_s", "start", "s", 2),
    ("n_e_start_rpm", "engine speed at start", "rpm", 0),
    ("duration_s", "duration", "s", 2),
    ("gearless_s", "gearless", "s", 2),
    ("min_accel_gearless_mps2", "gearless accel min", "m/s^2", 2),
    ("mean_accel_gearless_mps2", "gearless accel mean", "m/s^2", 2),
    ("peak_jerk_mps3", "peak jerk", "m/s^3", 1),
    ("acl_energy_J", "ACL energy", "J", 0),
    ("clutch_energy_J", "clutch energy", "J", 0),
    ("engage_slip_rpm", "engage slip", "rpm", 1),
)


class DiffError(ValueError):
    """A run directory cannot be read."""


def load_run(d: str | Path) -> dict[str, Any]:
    """The report of run directory ``d``: its report.json, else built from its files."""
    d = Path(d)
    if not d.is_dir():
        raise DiffError(f"{d}: no such run directory")
    rj = d / "report.json"
    if rj.is_file():
        try:
            return json.loads(rj.read_text())
        except (OSError, ValueError) as e:
            raise DiffError(f"{rj}: not a readable report ({e})") from None
    if (d / "trace.log").is_file():
        from hil import report
        return report.build_report(d)
    raise DiffError(f"{d}: neither report.json nor trace.log (not a run directory)")


def _label(s: dict[str, Any]) -> str:
    return f"{s['from_gear']}->{s['to_gear']} {s['kind']}"


def pair_shifts(a: list[dict], b: list[dict]) -> list[tuple[dict | None, dict | None]]:
    """Shifts of A and B paired by label (k-th with k-th), in time order."""
    a = [s for s in a if s.get("kind") != "startup"]
    b = [s for s in b if s.get("kind") != "startup"]
    seen: dict[str, int] = {}
    keyed_b: dict[tuple[str, int], dict] = {}
    for s in b:
        k = (_label(s), seen.get(_label(s), 0))
        seen[_label(s)] = k[1] + 1
        keyed_b[k] = s
    pairs, used = [], set()
    seen = {}
    for s in a:
        k = (_label(s), seen.get(_label(s), 0))
        seen[_label(s)] = k[1] + 1
        other = keyed_b.get(k)
        if other is not None:
            used.add(k)
        pairs.append((s, other))
    for k, s in keyed_b.items():
        if k not in used:
            pairs.append((None, s))
    pairs.sort(key=lambda p: (p[0] or p[1])["t_start_s"])
    return pairs


def _phase_names(a: dict | None, b: dict | None) -> list[str]:
    names: list[str] = []
    for s in (a, b):
        for n in (s or {}).get("phase_durations_s", {}):
            if n not in names:
                names.append(n)
    return names


def diff(run_a: dict, run_b: dict) -> dict[str, Any]:
    """The side-by-side comparison as data (what diff.json holds)."""
    out = {"a": _run_info(run_a), "b": _run_info(run_b), "shifts": []}
    for sa, sb in pair_shifts(run_a.get("shifts", []), run_b.get("shifts", [])):
        rows = []
        for key, label, unit, nd in QUANTITIES:
            rows.append(_row(key, label, unit, nd, (sa or {}).get(key), (sb or {}).get(key)))
        for ph in _phase_names(sa, sb):
            va = (sa or {}).get("phase_durations_s", {}).get(ph) if sa else None
            vb = (sb or {}).get("phase_durations_s", {}).get(ph) if sb else None
            rows.append(_row(f"phase:{ph}", f"  {ph}", "s", 2, va, vb))
        out["shifts"].append({"shift": _label(sa or sb), "in_a": sa is not None, "in_b": sb is not None,
                              "complete": all(s.get("complete", True) for s in (sa, sb) if s),
                              "rows": rows})
    return out


def _run_info(r: dict) -> dict[str, Any]:
    info = {k: r.get(k) for k in ("scenario", "strategy", "transport", "mode", "sim_time_s",
                                  "final_speed_kph", "max_speed_kph")}
    inputs = r.get("inputs")             # provenance, when the run recorded it
    if isinstance(inputs, dict):
        info["inputs"] = inputs
    return info


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def _row(key, label, unit, nd, va, vb) -> dict[str, Any]:
    a, b = _num(va), _num(vb)
    return {"key": key, "label": label, "unit": unit, "decimals": nd, "a": va, "b": vb,
            "b_minus_a": round(b - a, max(nd, 0) + 2) if a is not None and b is not None else None}


def _f(v: Any, nd: int, sign: bool = False) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return f"{v:+.{nd}f}" if sign else f"{v:.{nd}f}"
    return str(v)


def _title(info: dict) -> str:
    return (f"{info.get('scenario')} ({info.get('strategy')}, {info.get('transport')}, "
            f"{info.get('mode')})")


def table_lines(d: dict, a_name: str, b_name: str) -> list[str]:
    """The console table."""
    L = [f"A: {a_name}: {_title(d['a'])}, end {_f(d['a'].get('final_speed_kph'), 1)} km/h",
         f"B: {b_name}: {_title(d['b'])}, end {_f(d['b'].get('final_speed_kph'), 1)} km/h"]
    if not d["shifts"]:
        L.append("no shift in either run")
    for i, s in enumerate(d["shifts"], 1):
        only = "" if s["in_a"] and s["in_b"] else (" (only in A)" if s["in_a"] else " (only in B)")
        cut = "" if s["complete"] else " (cut by the end of a run)"
        L.append(f"shift {i}: {s['shift']}{only}{cut}")
        L.append(f"  {'':30} {'A':>9} {'B':>9} {'B-A':>9}")
        for r in s["rows"]:
            name = f"{r['label']} [{r['unit']}]"
            L.append(f"  {name:30} {_f(r['a'], r['decimals']):>9} {_f(r['b'], r['decimals']):>9} "
                     f"{_f(r['b_minus_a'], r['decimals'], sign=True):>9}")
    return L


def to_markdown(d: dict, a_name: str, b_name: str) -> str:
    L = ["# Run diff", "", "| | run | scenario | strategy | transport | mode | end speed km/h |",
         "|---|---|---|---|---|---|---|"]
    for tag, name in (("a", a_name), ("b", b_name)):
        i = d[tag]
        L.append(f"| {tag.upper()} | `{name}` | {i.get('scenario')} | {i.get('strategy')} | "
                 f"{i.get('transport')} | {i.get('mode')} | {_f(i.get('final_speed_kph'), 1)} |")
    L.append("")
    if not d["shifts"]:
        L.append("No shift in either run.")
    for n, s in enumerate(d["shifts"], 1):
        only = "" if s["in_a"] and s["in_b"] else (" (only in A)" if s["in_a"] else " (only in B)")
        cut = "" if s["complete"] else " (cut by the end of a run)"
        L += [f"## Shift {n}: {s['shift']}{only}{cut}", "", "| quantity | unit | A | B | B - A |",
              "|---|---|---|---|---|"]
        for r in s["rows"]:
            label = r["label"].strip()
            label = f"phase {label}" if r["key"].startswith("phase:") else label
            L.append(f"| {label} | {r['unit']} | {_f(r['a'], r['decimals'])} | {_f(r['b'], r['decimals'])} | "
                     f"{_f(r['b_minus_a'], r['decimals'], sign=True)} |")
        L.append("")
    return "\n".join(L)


def plot(dir_a: Path, dir_b: Path, d: dict, path: Path, a_name: str, b_name: str) -> Path:
    """diff.png: engine speed, acceleration, vehicle speed of both runs; shift durations."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from hil.plot import _signals
    from hil.report import load_truth
    from hil.trace import DecodedTrace, decode_trace

    fig, axes = plt.subplots(4, 1, figsize=(11, 11), layout="constrained",
                             gridspec_kw={"height_ratios": [1, 1, 1, 0.9]})
    style = {"A": ("tab:blue", "-"), "B": ("tab:red", "--")}
    for tag, dd, name in (("A", dir_a, a_name), ("B", dir_b, b_name)):
        trace = decode_trace(dd / "trace.log") if (dd / "trace.log").is_file() else DecodedTrace()
        s = _signals(load_truth(dd / "plant.csv"), trace)
        colour, ls = style[tag]
        lab = f"{tag}: {name}"
        for ax, key in zip(axes[:3], ("n_e", "a", "v")):
            if key in s:
                ax.plot(*s[key], color=colour, ls=ls, lw=1.1, label=lab)
    axes[0].set_ylabel("engine speed n_e [rpm]")
    axes[1].set_ylabel("acceleration [m/s^2]")
    axes[1].axhline(0.0, color="0.5", lw=0.6)
    axes[2].set_ylabel("vehicle speed [km/h]")
    axes[2].set_xlabel("time [s]")
    for ax in axes[:3]:
        ax.grid(alpha=0.3)
    axes[0].sharex(axes[1])
    axes[2].sharex(axes[1])
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0)
    # shift durations, paired
    ax = axes[3]
    labels = [f"{i}: {s['shift'].split()[0]}" for i, s in enumerate(d["shifts"], 1)]
    dur = {tag: [next((r[tag] for r in s["rows"] if r["key"] == "duration_s"), None) or 0.0
                 for s in d["shifts"]] for tag in ("a", "b")}
    x = np.arange(len(labels))
    for k, tag in enumerate(("a", "b")):
        colour = style[tag.upper()][0]
        bars = ax.bar(x + (k - 0.5) * 0.38, dur[tag], 0.38, color=colour, alpha=0.75,
                      label=f"{tag.upper()}: {a_name if tag == 'a' else b_name}")
        for rect, s in zip(bars, d["shifts"]):
            n = next((r[tag] for r in s["rows"] if r["key"] == "n_e_start_rpm"), None)
            if n is not None:
                ax.annotate(f"{n:.0f} rpm", (rect.get_x() + rect.get_width() / 2, rect.get_height()),
                            ha="center", va="bottom", fontsize=7, xytext=(0, 2), textcoords="offset points")
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel("shift duration [s]")
    ax.set_xlabel("shift (paired by kind and order; label: engine speed at the start)")
    top = max([*dur["a"], *dur["b"], 0.1])
    ax.set_ylim(0, top * 1.25)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0)
    fig.suptitle(f"A: {_title(d['a'])}   vs   B: {_title(d['b'])}", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_diff(dir_a: str | Path, dir_b: str | Path, out: str | Path, quiet: bool = False,
             with_plot: bool = True) -> dict[str, Any]:
    """Read A and B, write OUT/diff.md, diff.json (and diff.png), print the table."""
    dir_a, dir_b, out = Path(dir_a), Path(dir_b), Path(out)
    ra, rb = load_run(dir_a), load_run(dir_b)
    d = diff(ra, rb)
    out.mkdir(parents=True, exist_ok=True)
    (out / "diff.json").write_text(json.dumps(d, indent=1) + "\n")
    (out / "diff.md").write_text(to_markdown(d, str(dir_a), str(dir_b)))
    if with_plot:
        plot(dir_a, dir_b, d, out / "diff.png", str(dir_a), str(dir_b))
    if not quiet:
        for line in table_lines(d, str(dir_a), str(dir_b)):
            print(line)
        print(f"files: {out}/diff.md, diff.json" + (", diff.png" if with_plot else ""))
    return d
