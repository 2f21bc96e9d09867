"""Recompute the paper's Fig. 2, 6, 7 and its numeric claims from a vehicle file.

    python -m tools.paper_figures [--vehicle PATH] --out DIR

writes DIR/fig2.png, fig6.png, fig7.png, claims.json and claims.md ("the paper says /
we compute", with the plant's simulated value beside the closed form).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from canbus import cli
from plant import analysis as an
from plant.experiments import simulate_acl_upshift
from plant.params import VehicleFileError, load_vehicle

RPM = an.RPM
RAD_S = an.RAD_S

# what the paper states (section 5.1) for the 1st -> 2nd upshift at 4000 rpm, T_ACL = 50 % T_e,max
PAPER = {
    "dE_open_kJ": ("approximately 0.4 kJ", 0.4, 0.05),
    "dE_closed_kJ": ("12.9 kJ", 12.9, 0.15),
    "inertia_ratio": ("about 30-40 times", 35.0, 5.0),
    "dt_closed_s": ("approx. 0.3 s", 0.3, 0.03),
    "dt_open_ms": ("a few milliseconds", 10.0, 7.0),
}


def fig2(vehicle, path: Path) -> None:
    import matplotlib.pyplot as plt
    import numpy as np
    v_kph = np.linspace(0.0, 180.0, 361)
    v = v_kph / 3.6
    n_lim = vehicle.engine.rev_limit_rpm
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for g in range(1, 6):
        n = an.omega_p_at(vehicle, v, g) * RPM                       # eq. 2
        n = np.where(n <= n_lim, n, np.nan)
        ax.plot(v_kph, n, label=f"$n_{{ACL_D}}$, gear {g}")
    ax.plot(v_kph, an.omega_ACL_d(vehicle, v) * RPM, "k--", lw=2, label="$n_{ACL_d}$ (eq. 3)")
    # the paper's example: 2nd -> 3rd at 3800 rpm
    n2 = 3800.0
    v23 = n2 * RAD_S / (an.tau(vehicle, 2) * vehicle.driveline.tau_f) * vehicle.vehicle.wheel_radius_m
    n3 = an.omega_p_at(vehicle, v23, 3) * RPM
    nd = an.omega_ACL_d(vehicle, v23) * RPM
    x = v23 * 3.6
    ax.annotate("", xy=(x, n3), xytext=(x, n2), arrowprops=dict(arrowstyle="<->", color="r"))
    ax.annotate("", xy=(x + 3, nd), xytext=(x + 3, n2), arrowprops=dict(arrowstyle="<->", color="b"))
    ax.text(x - 2, (n2 + n3) / 2, "$\\Delta n_{II\\to III}$", color="r", ha="right")
    ax.text(x + 5, (n2 + nd) / 2,
            f"$\\Delta n_{{ACL}}$ = {an.delta_n_ACL_rpm(vehicle, n2 * RAD_S, 2):.0f} rpm (eq. 4)", color="b")
    ax.set_xlabel("vehicle speed [km/h]")
    ax.set_ylabel("speed [rpm]")
    ax.set_xlim(0, 180)
    ax.set_ylim(0, n_lim * 1.05)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title("Fig. 2: ACL disk speeds at fixed gear")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig6(vehicle, path: Path, T_ACL: float) -> None:
    import matplotlib.pyplot as plt
    import numpy as np
    n = np.linspace(1000.0, 6000.0, 101)
    w = n * RAD_S
    fig, axs = plt.subplots(1, 3, figsize=(12, 4), sharey=True)
    for g in range(1, 5):
        lab = f"{g}$\\to${g + 1}"
        axs[0].plot(n, np.abs(an.P_in_mean(vehicle, w, g, T_ACL)) / 1e3, label=lab)   # eq. 19
        axs[1].plot(n, an.P_s_mean(vehicle, w, g, T_ACL) / 1e3, label=lab)           # eq. 20
        axs[2].plot(n, an.P_d_mean(vehicle, w, g, T_ACL) / 1e3, label=lab)           # eq. 21
    for ax, t in zip(axs, ("$|\\bar P_{in}|$ (eq. 19)", "$\\bar P_s$ (eq. 20)", "$\\bar P_d$ (eq. 21)")):
        ax.set_title(t)
        ax.set_xlabel("$n_{p_i}$ [rpm]")
        ax.grid(True, alpha=0.3)
    axs[0].set_ylabel("mean power [kW]")
    axs[0].legend()
    fig.suptitle(f"Fig. 6: mean powers during the synchronisation, ACL alone, T_ACL = {T_ACL:.1f} Nm")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig7(vehicle, path: Path, pedal: float = 0.7, dt: float = 1.0) -> None:
    import matplotlib.pyplot as plt
    import numpy as np
    R, tf = vehicle.vehicle.wheel_radius_m, vehicle.driveline.tau_f
    n_lo, n_hi = vehicle.engine.idle_rpm * 1.25, vehicle.engine.rev_limit_rpm
    # both shifts feasible: 2nd above n_lo, 1st below n_hi
    v_lo = n_lo * RAD_S / (an.tau(vehicle, 2) * tf) * R
    v_hi = n_hi * RAD_S / (an.tau(vehicle, 1) * tf) * R
    v = np.linspace(v_lo, v_hi, 80)
    res = [an.fig7_torques(vehicle, float(x), pedal, dt) for x in v]
    fig, axs = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, key, title in ((axs[0], "up", "1st $\\to$ 2nd upshift"), (axs[1], "down", "2nd $\\to$ 1st downshift")):
        ax.plot(v * 3.6, [r[key]["T_e"] for r in res], label="$T_e$ (driver, %d %% pedal)" % round(pedal * 100))
        ax.plot(v * 3.6, [r[key]["T_ACL"] for r in res], label="$T_{ACL} = T_e - \\Delta T$ (eq. 24)")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_title(title)
        ax.set_xlabel("vehicle speed [km/h]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axs[0].set_ylabel("torque [Nm]")
    fig.suptitle(f"Fig. 7: engine and ACL torques for a synchronisation in $\\Delta t$ = {dt:g} s")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def claims(vehicle) -> dict:
    c = an.paper_claims(vehicle)
    sim_c = simulate_acl_upshift(vehicle, clutch_closed=True)
    sim_o = simulate_acl_upshift(vehicle, clutch_closed=False)
    c["sim_dt_closed_s"] = sim_c["t_sync"]
    c["sim_dE_closed_kJ"] = abs(sim_c["dE"]) / 1e3
    c["sim_dt_open_ms"] = sim_o["t_sync"] * 1e3
    c["sim_dE_open_kJ"] = abs(sim_o["dE"]) / 1e3
    c["sim_P_in_mean_kW"] = sim_c["P_in"] / 1e3
    c["sim_P_s_mean_kW"] = sim_c["P_s"] / 1e3
    c["sim_P_d_mean_kW"] = sim_c["P_d"] / 1e3
    c["vehicle"] = vehicle.vehicle.name
    return c


def claims_md(c: dict) -> str:
    rows = [
        ("dE_k, clutch open (eq. 16)", "dE_open_kJ", "kJ", "sim_dE_open_kJ", 3),
        ("dE_k, clutch closed (eq. 16)", "dE_closed_kJ", "kJ", "sim_dE_closed_kJ", 2),
        ("J_p* closed / J_p open", "inertia_ratio", "-", None, 1),
        ("dt_up, clutch closed (eq. 18)", "dt_closed_s", "s", "sim_dt_closed_s", 3),
        ("dt_up, clutch open (eq. 18)", "dt_open_ms", "ms", "sim_dt_open_ms", 2),
    ]
    out = [f"# Paper claims against this vehicle ({c['vehicle']})", "",
           f"1st -> 2nd upshift, n_p,i = {c['n_pi_rpm']:.0f} rpm, T_ACL = {c['T_ACL_Nm']:.1f} Nm "
           "(50 % of the maximum engine torque), engine torque zero.", "",
           "| quantity | the paper says | we compute (closed form) | the plant simulates | agrees |",
           "|---|---|---|---|---|"]
    for label, key, unit, sim_key, nd in rows:
        said, val, tol = PAPER[key]
        ours = c[key]
        ok = abs(ours - val) <= tol
        sim = f"{c[sim_key]:.{nd}f} {unit}" if sim_key else "-"
        out.append(f"| {label} | {said} | {ours:.{nd}f} {unit} | {sim} | {'yes' if ok else 'NO'} |")
    out += ["", "Mean powers over that synchronisation (eq. 19-21), closed form / simulated:", "",
            "| power | closed form | simulated |", "|---|---|---|"]
    for name, key in (("P_in (eq. 19)", "P_in_mean_kW"), ("P_s (eq. 20)", "P_s_mean_kW"), ("P_d (eq. 21)", "P_d_mean_kW")):
        out.append(f"| {name} | {c[key]:.2f} kW | {c['sim_' + key]:.2f} kW |")
    out += ["", f"Wheel torque during the synchronisation (eq. 22): {c['T_w_Nm']:.0f} Nm.",
            f"Acceleration in the gap at {c['v_veh_kph']:.1f} km/h with T_ACL = 175 Nm: "
            f"{c['accel_gap_ACL175_mps2']:.2f} m/s^2 (paper: about 1 m/s^2); without ACL: "
            f"{c['accel_gap_noACL_mps2']:.2f} m/s^2 (paper: an MT goes negative).", ""]
    return "\n".join(out)


def main(argv=None) -> int:
    ap = cli.ArgumentParser(prog="python -m tools.paper_figures", description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", default=None, help="vehicle TOML file (default: the reference sedan)")
    ap.add_argument("--out", required=True, type=cli.out_dir, help="output directory")
    args = ap.parse_args(argv)
    try:
        vehicle = load_vehicle(args.vehicle)
    except VehicleFileError as exc:
        print(f"paper_figures: refused vehicle {args.vehicle}: {exc}", file=sys.stderr)
        return 2
    import matplotlib
    matplotlib.use("Agg")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    c = claims(vehicle)
    fig2(vehicle, out / "fig2.png")
    fig6(vehicle, out / "fig6.png", c["T_ACL_Nm"])
    fig7(vehicle, out / "fig7.png")
    (out / "claims.json").write_text(json.dumps(c, indent=2) + "\n")
    (out / "claims.md").write_text(claims_md(c))
    print(f"wrote {out}/fig2.png fig6.png fig7.png claims.json claims.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
