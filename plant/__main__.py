"""``python -m plant``: the driveline plant as a restbus process on a CAN bus.

    python -m plant --scenario full_acceleration --interface socketcan --channel vcan0
    CAN_INTERFACE=remote CAN_CHANNEL=ws://127.0.0.1:54701/ python -m plant

Exit codes: 0 done, 1 a bad scenario / vehicle / DBC file (one line naming the file,
the key and the reason), 2 a wrong argument (one line on stderr, ``canbus.cli``) or the
TCU did not answer (lockstep: at the start, or mid-run, after which the plant ran the
scenario to its end without it), 3 the bus could not be opened or failed, 130
interrupted (Ctrl-C), 143 terminated. The truth files in --out are written in every
case once the run has started.
"""
from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from canbus import cli
from dbc.protocol import RunMode

EXIT_OK, EXIT_CONFIG, EXIT_PEER, EXIT_BUS, EXIT_INT, EXIT_TERM = 0, 1, 2, 3, 130, 143


def _say(text: str) -> None:
    print(f"plant: {text}", flush=True)


def build_parser() -> cli.ArgumentParser:
    p = cli.ArgumentParser(prog="plant", description="ACL-AMT driveline plant (restbus) on CAN")
    p.add_argument("--scenario", default=None, help="shipped scenario name or a TOML path "
                   "(default full_acceleration)")
    p.add_argument("--vehicle", default=None, help="vehicle TOML (default the reference sedan)")
    p.add_argument("--dbc", default=None, help="DBC file (default dbc/aclamt.dbc; it must match the "
                   "bus contract, dbc/contract.py)")
    p.add_argument("--realtime", action="store_true", help="pace on the wall clock instead of lockstep")
    p.add_argument("--out", type=cli.out_dir, default=None, help="directory for plant.csv and events.json")
    p.add_argument("--echo-timeout", type=cli.positive_float, default=None,
                   help="lockstep: seconds to wait for the TCU's answer to a cycle, then run on "
                   "without it (default 2)")
    p.add_argument("--startup-timeout", type=cli.positive_float, default=None,
                   help="lockstep: seconds to wait for the TCU at the start (default 60)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a tolerance or condition (repeatable; over the scenario's [set] table); "
                   "the keys are listed below")
    p.add_argument("--bus-timing", default=None, metavar="KEY=VALUE[,...]",
                   help="lockstep: the bus's timing (plant.bustiming): bus.phase_ms, bus.delay_ms, "
                   "bus.jitter_ms, bus.cmd_delay_ms, bus.seed; e.g. phase_ms=4,jitter_ms=0.5")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    cli.add_bus_arguments(p)
    from plant.tolerances import help_text
    p.epilog = help_text()
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    return p


def _on_term(signum, frame):
    raise SystemExit(EXIT_TERM)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _on_term)
    node = _build_node(args)
    if isinstance(node, int):
        return node                   # refused: the line is said
    from canbus.bus import BusOpenError, open_bus_from_args
    try:
        bus = open_bus_from_args(args)
    except BusOpenError as e:
        _say(str(e))
        return EXIT_BUS
    mode = "real time" if args.realtime else "lockstep"
    _say(f"scenario {node.scenario.name} ({node.scenario.duration_s:g} s), {mode}, "
         f"on {getattr(bus, 'channel_info', bus)}")
    if args.out:
        try:
            node.stream_truth(Path(args.out))       # plant.csv as the run goes: flat memory
        except OSError as e:
            _say(f"cannot write the truth files to {args.out}: {e}")
            return EXIT_CONFIG
    code = EXIT_OK
    try:
        code = _run_loop(args, node, bus)
    finally:
        code = _finish(args, node, bus, code)
    return code


def _build_node(args):
    """The scenario, the vehicle, the DBC and the plant node; an exit code (the refusal
    said in one line) if one of them cannot be used."""
    from plant import scenario as scn
    from plant.tolerances import ToleranceError
    try:
        sc = scn.with_settings(scn.load(args.scenario), args.set)
    except (scn.ScenarioError, ToleranceError) as e:
        _say(f"refused: {e}")
        return EXIT_CONFIG
    from plant import params
    try:
        vehicle = params.load_vehicle(args.vehicle)
    except params.VehicleFileError as e:
        _say(f"refused vehicle {args.vehicle or params.DEFAULT_VEHICLE_PATH}: {e}")     # hil run's words (hil.runner)
        return EXIT_CONFIG
    from dbc.codec import Codec, CodecError
    try:
        codec = Codec(args.dbc)
    except CodecError as e:
        _say(f"refused DBC: {e}")   # e names the file
        return EXIT_CONFIG
    from plant import bustiming, restbus
    try:
        timing = bustiming.parse(args.bus_timing)
    except bustiming.BusTimingError as e:
        _say(f"refused --bus-timing: {e}")
        return EXIT_CONFIG
    if args.realtime and timing.active:
        _say("refused --bus-timing: in real time the bus has its own timing (lockstep only)")
        return EXIT_CONFIG
    try:
        return restbus.PlantNode(sc, vehicle=vehicle, codec=codec,
                                 runmode=RunMode.REALTIME if args.realtime else RunMode.LOCKSTEP,
                                 bus_timing=timing)
    except ValueError as e:
        _say(f"refused: {e}")
        return EXIT_CONFIG
    except Exception as e:
        _say(f"cannot build the plant: {type(e).__name__}: {e}")
        return EXIT_CONFIG


def _progress(args):
    """A progress line every 2 s of wall time (none with --quiet)."""
    from plant import restbus
    last = [time.monotonic()]

    def progress(k, nd):
        if args.quiet:
            return
        now = time.monotonic()
        if now - last[0] >= 2.0:
            last[0] = now
            m = nd.model
            _say(f"t={nd.t:6.2f} s  v={m.v_veh * 3.6:6.1f} km/h  n_e={m.omega_e * restbus.RPM_PER_RAD_S:5.0f} rpm")
    return progress


def _run_loop(args, node, bus) -> int:
    """The run, lockstep (the time master) or real time; its exit code."""
    from plant import restbus
    loop = None
    if args.realtime:
        loop = restbus.RealtimePlant(node, bus, progress=_progress(args))
        loop.rt.start("plant", lambda line: print(line, flush=True))   # before the clock starts
    t0 = time.monotonic()
    try:
        if not args.realtime:
            kw = {}
            if args.echo_timeout is not None:
                kw["echo_timeout_s"] = args.echo_timeout
            if args.startup_timeout is not None:
                kw["startup_timeout_s"] = args.startup_timeout
            loop = restbus.LockstepMaster(node, bus, progress=_progress(args), **kw)
        loop.run()
        wall = time.monotonic() - t0
        extra = f", {loop.overruns} overruns, max late {loop.max_late_s * 1e3:.1f} ms" \
            if args.realtime else ""
        _say(f"done: {node.t:.2f} s simulated in {wall:.2f} s wall{extra}")
    except restbus.LockstepTimeout as e:
        _say(f"stopped at t={node.t:.2f} s: {e}")
        return EXIT_PEER
    except KeyboardInterrupt:
        _say(f"interrupted at t={node.t:.2f} s")
        return EXIT_INT
    except SystemExit as e:
        _say(f"terminated at t={node.t:.2f} s")
        return e.code if isinstance(e.code, int) else EXIT_TERM
    except (OSError, can_error()) as e:
        _say(f"bus failed at t={node.t:.2f} s: {e}")
        return EXIT_BUS
    finally:
        if loop is not None and args.realtime:
            _say(loop.rt.line())         # the real-time figures, whatever ended the loop
    return EXIT_OK


def _finish(args, node, bus, code: int) -> int:
    """The truth files written whole (a SIGTERM or Ctrl-C now waits for them), a STOP
    for a TCU started by hand after an interrupt, the bus closed; the exit code."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if args.out:
        try:
            node.write_truth(Path(args.out))
        except Exception as e:
            _say(f"cannot write the truth files to {args.out}: {e}")
            code = code or EXIT_CONFIG
    try:
        if code in (EXIT_INT, EXIT_TERM):
            bus.send(node.stop_frame())   # a TCU started by hand ends cleanly too
    except Exception:
        pass
    try:
        bus.shutdown()
    except Exception:
        pass
    return code


def can_error():
    import can
    return can.CanError


if __name__ == "__main__":
    sys.exit(main())
