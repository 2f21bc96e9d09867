"""``python -m hil`` (console script ``hil``): one verb per job.

    hil run [--scenario NAME|PATH] [--vehicle PATH] [--calibration PATH] [--dbc PATH]
            [--transport auto|socketcan|hub|virtual] [--realtime] [--out DIR]
    hil compare [--out DIR] [--transport ...] [--vehicle PATH] [--calibration PATH]
    hil report DIR              rebuild report.json, report.md and plot.png from a run's files
    hil scenarios               list the shipped scenarios
    hil hub [--port N]          a loopback hub in the foreground (127.0.0.1), for hand use
    hil vm-run ...              hil.vm.main(argv) (hil/vm/cli.py): a command in the SocketCAN micro-VM

Exit codes (hil run; docs/hil.md): 0 done, 1 a file refused (one line: the file, the
key, the reason), 2 a wrong argument (one line on stderr, ``canbus.cli``) or a child died
or hung, 3 transport, 4 ``--check`` and a target failed, 130 Ctrl-C.
"""
from __future__ import annotations

import sys

from canbus import cli
from dbc.protocol import STRATEGY_NAMES


def _add_run(sub) -> None:
    p = sub.add_parser("run", help="plant and TCU as processes on a bus, with a shift report")
    p.add_argument("--scenario", default=None, help="shipped name or TOML path (default full_acceleration)")
    p.add_argument("--vehicle", default=None, help="vehicle TOML (default the reference sedan)")
    p.add_argument("--calibration", default=None, help="TCU calibration TOML")
    p.add_argument("--dbc", default=None, help="a DBC instead of dbc/aclamt.dbc, for both children "
                   "(it must match the bus contract, dbc/contract.py)")
    p.add_argument("--strategy", choices=STRATEGY_NAMES, default=None,
                   help="override the scenario's TCU strategy")
    p.add_argument("--transport", choices=("auto", "socketcan", "hub", "virtual"), default="auto",
                   help="auto: vcan0 if it exists, else the loopback hub; virtual: one process")
    p.add_argument("--port", type=cli.port_or_free, default=0,
                   help="hub port on 127.0.0.1 (default 0: a free one)")
    p.add_argument("--realtime", action="store_true", help="wall-clock paced instead of lockstep")
    p.add_argument("--out", type=cli.out_dir, default=None, help="output directory (default hil-out/SCENARIO)")
    p.add_argument("--check", action="store_true", help="exit 4 if a target of the report fails")
    p.add_argument("--quiet", action="store_true", help="no progress and no summary")
    p.add_argument("--nvm", default=None, metavar="PATH",
                   help="the TCU's NVM file (fault memory; tcu --nvm), kept across runs")
    p.set_defaults(func=_do_run)


def _do_run(args) -> int:
    from hil import runner
    res = runner.run(runner.RunOptions(
        scenario=args.scenario, vehicle=args.vehicle, calibration=args.calibration,
        strategy=args.strategy, transport=args.transport, realtime=args.realtime,
        out=args.out, port=args.port, quiet=args.quiet, dbc=args.dbc, nvm=args.nvm))
    if res.code == 0 and args.check and res.report is not None:
        if not all(c["pass"] for c in res.report.get("targets", [])):
            return runner.EXIT_TARGETS
    return res.code


def _add_compare(sub) -> None:
    p = sub.add_parser("compare", help="full acceleration with ACL-AMT, AMT and MT: compare.png, compare.json")
    p.add_argument("--out", type=cli.out_dir, default=None, help="output directory (default hil-out/compare)")
    p.add_argument("--transport", choices=("auto", "socketcan", "hub", "virtual"), default="auto")
    p.add_argument("--vehicle", default=None)
    p.add_argument("--calibration", default=None)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_do_compare)


def _do_compare(args) -> int:
    from hil import runner
    # the files once, before three runs each refuse them
    try:
        runner.validate_inputs(runner.RunOptions(scenario=runner.COMPARE_SCENARIOS[0][1],
                                                 vehicle=args.vehicle, calibration=args.calibration))
    except runner.RunError as e:
        runner.say(str(e))
        return e.code
    return runner.compare(args.out, transport=args.transport, quiet=args.quiet,
                          vehicle=args.vehicle, calibration=args.calibration)


def _add_report(sub) -> None:
    p = sub.add_parser("report", help="rebuild the report and the plot of a run directory")
    p.add_argument("dir")
    p.set_defaults(func=_do_report)


def _do_report(args) -> int:
    import json
    from pathlib import Path
    from hil import plot, report
    d = Path(args.dir)
    if not (d / "trace.log").is_file():
        print(f"hil: no trace.log in {d}", file=sys.stderr)
        return 1
    meta = {}
    old = d / "report.json"
    if old.is_file():
        try:
            o = json.loads(old.read_text())
            meta = {k: o.get(k) for k in ("scenario", "transport", "mode", "wall_time_s", "strategy",
                                          "loop_wall_time_s", "exit_codes", "result", "realtime")}
            meta["targets"] = o.get("targets_checked", False)
        except ValueError:
            pass
    r = report.write_report(d, meta)
    plot.plot_run(d)
    for line in report.summary_lines(r):
        print(line)
    return 0


def _add_scenarios(sub) -> None:
    p = sub.add_parser("scenarios", help="list the shipped scenarios")
    p.set_defaults(func=_do_scenarios)


def _do_scenarios(args) -> int:
    from plant import scenario
    for name in scenario.list_scenarios():
        s = scenario.load(name)
        print(f"{name:24} {s.duration_s:5.1f} s  {s.strategy or '-':4} {s.description}")
    return 0


def _add_hub(sub) -> None:
    p = sub.add_parser("hub", help="run the python-can-remote loopback hub on 127.0.0.1 until Ctrl-C")
    p.add_argument("--port", type=cli.port, default=None, help="default 54701")
    p.set_defaults(func=_do_hub)


def _do_hub(args) -> int:
    from canbus import bus, hub
    return hub.serve(args.port or bus.HUB_DEFAULT_PORT,
                     say=lambda *a, **k: print("hil:", *a, **k))


def build_parser() -> cli.ArgumentParser:
    p = cli.ArgumentParser(prog="hil", description="ACL-AMT HIL bench: plant and TCU on a CAN bus")
    sub = p.add_subparsers(dest="verb", metavar="VERB")
    _add_run(sub)
    _add_compare(sub)
    _add_report(sub)
    _add_scenarios(sub)
    _add_hub(sub)
    sub.add_parser("vm-run", help="run a command in the SocketCAN micro-VM (hil.vm)", add_help=False)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "vm-run":
        from hil import vm
        return vm.main(argv[1:]) or 0
    p = build_parser()
    args = p.parse_args(argv)         # a wrong argument: one line, exit 2 (canbus.cli)
    p.require_verb(args)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
