"""``hil tune FILE.toml``: calibration parameters within bounds, chosen by an optimiser
(scipy.optimize), each candidate judged over a campaign grid.

    name = "sync_pid"
    calibration = "default"               # the base calibration: "default" or a path
    [campaign]                            # a campaign file's keys, without calibrations
    scenarios = ["one_upshift", "kickdown"]
    [parameters]                          # calibration keys and their bounds [low, high]
    "sync.kp" = [1.0, 10.0]
    "sync.ki" = [5.0, 40.0]
    [cost]                                # weights of per-shift report metrics
    peak_jerk_mps3 = 0.01
    duration_s = 1.0
    min_accel_gearless_mps2 = -1.0        # negative: more is better
    [optimizer]
    method = "differential_evolution"     # or "nelder-mead", "powell"
    max_evaluations = 40
    seed = 1
    penalty = 100.0
    free = ["peak jerk"]                  # targets whose name holds one of these are no constraint

Cost of a candidate: the weighted sum of the metrics over every shift of a point (the
TCU's start-up gear adoption left out), averaged over the grid's points. The targets
(hil.report.check_targets and the scenarios' own checks) are the constraints: a
candidate whose points fail targets pays ``penalty`` x the share of failed targets, a
run that does not end cleanly ``penalty`` x 10; the best candidate is the feasible
(every target passes) one of least cost, else the one of least penalised cost. Every
point's result is kept in OUT/points (keyed by its inputs, the candidate's calibration
text among them), so a candidate seen twice costs nothing the second time and a tune
run again with the same OUT picks up where it was.

Writes OUT/best_calibration.toml (a whole calibration file: ``hil run --calibration``
takes it), OUT/tune.json (every evaluation) and OUT/convergence.png.
"""
from __future__ import annotations

import json
import math
import time
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from hil import campaign as cp
from hil.campaign_results import write_atomic

DEFAULT_OUT = Path("hil-out") / "tune"
METHODS = ("differential_evolution", "nelder-mead", "powell")
_TOP = {"name", "description", "calibration", "campaign", "parameters", "cost", "optimizer"}
_OPT = {"method", "max_evaluations", "seed", "penalty", "free"}
BAD_RUN_FACTOR = 10.0


@dataclass
class TuneSpec:
    name: str
    source: Path
    base: cp.FileInput
    campaign: cp.Campaign
    params: list[tuple[str, float, float]]
    weights: dict[str, float]
    method: str = "differential_evolution"
    max_evaluations: int = 40
    seed: int = 0
    penalty: float = 100.0
    free: tuple[str, ...] = ()   # target-name parts that are not constraints (in the cost instead)


@dataclass
class Evaluation:
    i: int
    values: dict[str, float]
    cost: float                 # penalised
    raw_cost: float | None      # the metrics' cost alone
    feasible: bool
    failed_share: float
    bad_runs: int
    points: int
    calibration_text: str = field(repr=False, default="")

    def to_json(self) -> dict[str, Any]:
        return {"i": self.i, "values": self.values, "cost": self.cost, "raw_cost": self.raw_cost,
                "feasible": self.feasible, "failed_target_share": self.failed_share,
                "bad_runs": self.bad_runs, "points": self.points}


def load(path: str | Path) -> TuneSpec:
    path = Path(path)
    src = str(path)
    text = cp._read_text(path, "tune file")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise cp.CampaignError(f"tune {src}: not valid TOML ({e})") from None
    for k in raw:
        if k not in _TOP:
            raise cp.CampaignError(f"tune {src}: key '{k}': unknown (known: {', '.join(sorted(_TOP))})")
    base_dir = path.resolve().parent
    base = cp._calibration_input(str(raw.get("calibration", cp.DEFAULT_CALIBRATION)), base_dir, src)
    camp_raw = raw.get("campaign")
    if not isinstance(camp_raw, dict):
        raise cp.CampaignError(f"tune {src}: [campaign] is missing (the grid each candidate runs)")
    if "calibrations" in camp_raw:
        raise cp.CampaignError(f"tune {src}: [campaign] key 'calibrations': the tune chooses the "
                               f"calibration (key 'calibration' names the base)")
    params_raw = raw.get("parameters")
    if not isinstance(params_raw, dict) or not params_raw:
        raise cp.CampaignError(f"tune {src}: [parameters] is missing or empty: calibration keys = [low, high]")
    params = []
    from tcu import calibration
    for k, b in params_raw.items():
        if not (isinstance(b, list) and len(b) == 2 and all(isinstance(x, (int, float)) and
                                                             not isinstance(x, bool) for x in b) and b[0] < b[1]):
            raise cp.CampaignError(f"tune {src}: [parameters] key '{k}': bounds are [low, high] with low < high")
        for x in b:
            try:
                calibration.load_calibration(overrides={k: float(x)})
            except calibration.CalibrationError as e:
                raise cp.CampaignError(f"tune {src}: [parameters] key '{k}': {e.reason}") from None
        for g in ((camp_raw.get("grid") or {}), ((camp_raw.get("sample") or {}).get("ranges") or {})):
            if cp.CAL_PREFIX + k in g:
                raise cp.CampaignError(f"tune {src}: [parameters] key '{k}' is an axis of [campaign] too")
        params.append((k, float(b[0]), float(b[1])))
    cost = raw.get("cost")
    if not isinstance(cost, dict) or not cost:
        raise cp.CampaignError(f"tune {src}: [cost] is missing or empty: per-shift metric = weight")
    for k, w in cost.items():
        if k not in SHIFT_METRICS:
            raise cp.CampaignError(f"tune {src}: [cost] key '{k}': not a per-shift metric "
                                   f"(known: {', '.join(SHIFT_METRICS)})")
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w):
            raise cp.CampaignError(f"tune {src}: [cost] key '{k}': a weight is a number")
    opt = raw.get("optimizer") or {}
    for k in opt:
        if k not in _OPT:
            raise cp.CampaignError(f"tune {src}: [optimizer] key '{k}': unknown (known: {', '.join(sorted(_OPT))})")
    method = opt.get("method", "differential_evolution")
    if method not in METHODS:
        raise cp.CampaignError(f"tune {src}: [optimizer] key 'method': {method!r} is not one of {', '.join(METHODS)}")
    n = opt.get("max_evaluations", 40)
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 100000:
        raise cp.CampaignError(f"tune {src}: [optimizer] key 'max_evaluations': an integer in [1, 100000]")
    seed = opt.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise cp.CampaignError(f"tune {src}: [optimizer] key 'seed': an integer >= 0")
    pen = opt.get("penalty", 100.0)
    if isinstance(pen, bool) or not isinstance(pen, (int, float)) or not pen >= 0:
        raise cp.CampaignError(f"tune {src}: [optimizer] key 'penalty': a number >= 0")
    free = opt.get("free", [])
    if not isinstance(free, list) or not all(isinstance(x, str) and x for x in free):
        raise cp.CampaignError(f"tune {src}: [optimizer] key 'free': a list of target-name parts")
    name = raw.get("name", path.stem)
    camp = cp.from_dict({"name": str(name), **camp_raw}, path, src=f"{src} [campaign]")
    return TuneSpec(name=str(name), source=path, base=base, campaign=camp, params=params,
                    weights={k: float(w) for k, w in cost.items()}, method=method, max_evaluations=n,
                    seed=seed, penalty=float(pen), free=tuple(free))


SHIFT_METRICS = ("duration_s", "gearless_s", "min_accel_gearless_mps2", "mean_accel_gearless_mps2",
                 "peak_jerk_mps3", "min_accel_mps2", "acl_energy_J", "clutch_energy_J",
                 "engage_slip_rpm", "shuffle_pp_mps2", "settle_s")


def point_cost(rec: dict[str, Any], weights: dict[str, float]) -> float | None:
    """The weighted metrics of a point's shifts; None when a weighted metric is missing
    (no shift, or a shift without it)."""
    shifts = [s for s in (rec.get("report") or {}).get("shifts", []) if s.get("kind") != "startup"]
    if not shifts:
        return None
    total = 0.0
    for s in shifts:
        for k, w in weights.items():
            v = s.get(k)
            if v is None or isinstance(v, bool) or not isinstance(v, (int, float)):
                return None
            total += w * float(v)
    return total


def judge(records: list[dict[str, Any]], spec: TuneSpec) -> tuple[float, float | None, bool, float, int]:
    """(penalised cost, raw cost, feasible, failed-target share, runs not ended cleanly)."""
    judged = [c for r in records for c in r.get("targets", [])
              if not any(part in c["target"] for part in spec.free)]
    n_t = len(judged)
    n_f = sum(not c["pass"] for c in judged)
    bad = sum(r.get("code") != 0 for r in records)
    costs = [point_cost(r, spec.weights) for r in records]
    missing = sum(c is None for c in costs)
    good = [c for c in costs if c is not None]
    raw = sum(good) / len(good) if good else None
    share = n_f / n_t if n_t else 0.0
    feasible = n_f == 0 and bad == 0 and missing == 0 and bool(records)
    pen = (raw if raw is not None else 0.0) + spec.penalty * share + \
        spec.penalty * BAD_RUN_FACTOR * (bad + missing) / max(len(records), 1)
    return pen, raw, feasible, share, bad


def _candidate_campaign(spec: TuneSpec, text: str, label: str) -> cp.Campaign:
    fi = cp.FileInput(label=label, text=text, path=None)
    return replace(spec.campaign, points=[replace(p, calibration=fi) for p in spec.campaign.points])


class _Budget(Exception):
    pass


def tune(spec: TuneSpec, out: Path, executor, n_workers: int = 1, quiet: bool = False) -> tuple[int, list[Evaluation]]:
    """Run the optimiser; returns (exit code, the evaluations in order)."""
    import numpy as np
    from scipy import optimize
    evals: list[Evaluation] = []
    cache: dict[tuple, Evaluation] = {}
    lo = np.array([b[1] for b in spec.params])
    hi = np.array([b[2] for b in spec.params])
    state = {"code": cp.EXIT_OK, "message": ""}
    t0 = time.monotonic()

    def values_of(u) -> dict[str, float]:
        x = lo + (hi - lo) * np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        return {k: float(f"{v:.6g}") for (k, _, _), v in zip(spec.params, x)}

    def objective(u) -> float:
        vals = values_of(u)
        key = tuple(vals.values())
        if key in cache:
            return cache[key].cost
        if len(evals) >= spec.max_evaluations:
            raise _Budget
        i = len(evals)
        try:
            text = cp.calibration_text(spec.base.text, vals)
        except ValueError as e:          # a cross check of the calibration: not a candidate
            ev = Evaluation(i, vals, spec.penalty * BAD_RUN_FACTOR * 2, None, False, 1.0, 0, 0)
            if not quiet:
                cp.say(f"tune {i + 1}/{spec.max_evaluations}: {_v(vals)}: refused ({' '.join(str(e).split())})")
        else:
            camp = _candidate_campaign(spec, text, f"candidate{i}")
            o = cp.execute(camp, out, executor, resume=True, n_workers=n_workers)
            if o.code != cp.EXIT_OK:
                state.update(code=o.code, message=o.message)
                raise _Budget
            pen, raw, feas, share, bad = judge(o.records, spec)
            ev = Evaluation(i, vals, pen, raw, feas, share, bad, len(o.records), text)
            if not quiet:
                cp.say(f"tune {i + 1}/{spec.max_evaluations}: {_v(vals)}: cost {pen:.4g}"
                       f"{'' if feas else f' (infeasible: {100 * share:.0f} % targets fail, {bad} bad runs)'}"
                       f", {time.monotonic() - t0:.0f} s")
        evals.append(ev)
        cache[key] = ev
        write_atomic(out / "tune.json", json.dumps(_doc(spec, evals), indent=1) + "\n")
        return ev.cost

    d = len(spec.params)
    try:
        if spec.method == "differential_evolution":
            pop = max(2, min(15, spec.max_evaluations // (4 * d) or 1))
            optimize.differential_evolution(objective, [(0.0, 1.0)] * d, popsize=pop, maxiter=10**6,
                                            seed=spec.seed, polish=False, init="latinhypercube", tol=0.0)
        else:
            x0 = np.full(d, 0.5)
            base_vals = _base_values(spec)
            if base_vals is not None:
                x0 = np.clip((np.array(base_vals) - lo) / (hi - lo), 0.0, 1.0)
            meth = {"nelder-mead": "Nelder-Mead", "powell": "Powell"}[spec.method]
            optimize.minimize(objective, x0, method=meth, bounds=[(0.0, 1.0)] * d,
                              options={"maxfev": spec.max_evaluations, "xatol": 1e-3, "fatol": 1e-6})
    except _Budget:
        pass
    except KeyboardInterrupt:
        state.update(code=cp.EXIT_INT, message="interrupted (Ctrl-C); the evaluations so far are in tune.json")
    if state["message"]:
        cp.say(state["message"])
    return state["code"], evals


def _base_values(spec: TuneSpec) -> list[float] | None:
    from tcu import calibration
    raw = tomllib.loads(spec.base.text if spec.base.text is not None else calibration.DEFAULT_PATH.read_text())
    out = []
    for k, _, _ in spec.params:
        sec, _, sub = k.rpartition(".")
        v = raw.get(sec, {}).get(sub) if sec else raw.get(sub)
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            return None
        out.append(float(v))
    return out


def _v(vals: dict[str, float]) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in vals.items())


def best(evals: list[Evaluation]) -> Evaluation | None:
    cands = [e for e in evals if e.calibration_text]
    if not cands:
        return None
    return min(cands, key=lambda e: (not e.feasible, e.cost, e.i))


def _doc(spec: TuneSpec, evals: list[Evaluation]) -> dict[str, Any]:
    b = best(evals)
    return {"name": spec.name, "method": spec.method, "parameters": [list(p) for p in spec.params],
            "cost": spec.weights, "penalty": spec.penalty, "points_per_candidate": len(spec.campaign.points),
            "best": b.to_json() if b else None, "evaluations": [e.to_json() for e in evals]}


def plot_convergence(evals: list[Evaluation], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    i = [e.i + 1 for e in evals]
    ax.scatter(i, [e.cost for e in evals], c=["tab:green" if e.feasible else "tab:red" for e in evals],
               s=18, label="candidate (green: every target passes)")
    run, b = [], math.inf
    for e in evals:
        b = min(b, e.cost)
        run.append(b)
    ax.step(i, run, where="post", color="k", label="best so far")
    ax.set_xlabel("evaluation")
    ax.set_ylabel("cost (penalised)")
    ax.set_title("hil tune: convergence")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run_file(path: str | Path, workers: int | None = None, scheduler: str | None = None,
             out: str | Path | None = None, quiet: bool = False) -> int:
    try:
        spec = load(path)
    except cp.CampaignError as e:
        cp.say(f"refused: {e}")
        return cp.EXIT_CONFIG
    out_dir = Path(out) if out else DEFAULT_OUT / spec.name
    if out_dir.exists() and not out_dir.is_dir():
        cp.say(f"refused: --out {out_dir} exists and is not a directory")
        return cp.EXIT_CONFIG
    out_dir.mkdir(parents=True, exist_ok=True)
    if not quiet:
        cp.say(f"tune {spec.name}: {', '.join(k for k, _, _ in spec.params)} by {spec.method}, at most "
               f"{spec.max_evaluations} candidates x {len(spec.campaign.points)} points, out {out_dir}")
    try:
        with cp.make_executor(workers, scheduler) as (ex, n):
            code, evals = tune(spec, out_dir, ex, n_workers=n, quiet=quiet)
    except cp.SchedulerError as e:
        cp.say(str(e))
        return cp.EXIT_SCHEDULER
    (out_dir / "tune.toml").write_text(Path(path).read_text())
    write_atomic(out_dir / "tune.json", json.dumps(_doc(spec, evals), indent=1) + "\n")
    if evals:
        plot_convergence(evals, out_dir / "convergence.png")
    b = best(evals)
    if b is None:
        cp.say("no candidate ran: no calibration written")
        return code or cp.EXIT_CONFIG
    head = (f"# hil tune {spec.name}: evaluation {b.i + 1} of {len(evals)}, cost {b.cost:.6g}, "
            f"{'every target passes' if b.feasible else 'INFEASIBLE: targets fail'}\n"
            f"# {_v(b.values)}\n")
    write_atomic(out_dir / "best_calibration.toml", head + b.calibration_text)
    if not quiet:
        print(f"best: evaluation {b.i + 1}/{len(evals)}: {_v(b.values)}, cost {b.cost:.4g}"
              f"{'' if b.feasible else ' (no feasible candidate: targets fail)'}")
        print(f"files: {out_dir}/best_calibration.toml, tune.json, convergence.png "
              f"(python -m hil run --calibration {out_dir}/best_calibration.toml)")
    return code
