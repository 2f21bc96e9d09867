"""Plant benchmark: simulated seconds per wall-clock second at a 1 ms step.

    python -m tools.bench_plant [--repeat N] [--duration S] [--vehicle PATH] [--json]

Runs the scripted 60 s drive of plant.drive (launch by clutch slip, three ACL upshifts,
cruise, coast, braking to standstill; commands updated every 10 ms as a TCU would) N
times and reports the median real-time factor and microseconds per plant step, plus
the same for a steady cruise (commands constant). One process, one core. Not a test.
Exit codes: 0 done, 1 a bad vehicle file, 2 a wrong argument (one line, ``canbus.cli``).
"""
from __future__ import annotations

import json
import statistics
import sys
import time

from plant.drive import ScriptedDrive
from plant.model import Plant
from canbus import cli
from plant.params import VehicleFileError, load_vehicle


def bench_drive(vehicle, duration: float, dt: float = 0.001) -> float:
    p = Plant(vehicle, dt=dt, gear=1, v0=0.0)
    d = ScriptedDrive()
    t0 = time.perf_counter()
    d.run(p, duration)
    return time.perf_counter() - t0


def bench_cruise(vehicle, duration: float, dt: float = 0.001) -> float:
    p = Plant(vehicle, dt=dt, gear=4, v0=25.0)
    p.driver.pedal = 0.3
    n = int(round(0.01 / dt))
    t0 = time.perf_counter()
    for _ in range(int(round(duration / 0.01))):
        p.advance(n)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = cli.ArgumentParser(prog="python -m tools.bench_plant", description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=cli.positive_int, default=7, help="timed runs of each drive (default 7; the median counts)")
    ap.add_argument("--duration", type=cli.positive_float, default=60.0, help="simulated seconds per run (default 60)")
    ap.add_argument("--vehicle", default=None, help="vehicle TOML (default the reference sedan)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    try:
        vehicle = load_vehicle(args.vehicle)
    except VehicleFileError as e:
        print(f"bench_plant: refused vehicle {args.vehicle}: {e}", file=sys.stderr)
        return 1
    steps = args.duration / 0.001
    res = {}
    for name, fn in (("drive", bench_drive), ("cruise", bench_cruise)):
        walls = [fn(vehicle, args.duration) for _ in range(args.repeat)]
        med = statistics.median(walls)
        res[name] = {"x_realtime_median": args.duration / med,
                     "x_realtime_min": args.duration / max(walls),
                     "x_realtime_max": args.duration / min(walls),
                     "us_per_step_median": med / steps * 1e6}
    res["step_s"] = 0.001
    res["duration_s"] = args.duration
    res["repeat"] = args.repeat
    res["python"] = sys.version.split()[0]
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        for name in ("drive", "cruise"):
            r = res[name]
            print(f"{name:6s}: {r['x_realtime_median']:7.1f}x real time (median of {args.repeat}; "
                  f"min {r['x_realtime_min']:.1f}x, max {r['x_realtime_max']:.1f}x), "
                  f"{r['us_per_step_median']:.2f} us per 1 ms step")
        ok = res["drive"]["x_realtime_median"]
        print(f"goal >= 50x: {'met' if ok >= 50 else 'NOT met'}; >= 100x: {'met' if ok >= 100 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
