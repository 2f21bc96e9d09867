"""``python -m tcu``: the transmission control unit as a process on a CAN bus.

    python -m tcu --interface socketcan --channel vcan0
    CAN_INTERFACE=remote CAN_CHANNEL=ws://127.0.0.1:54701/ python -m tcu --strategy amt

It follows the plant's HIL_Sync (lockstep, default) or runs its own 10 ms clock
(--realtime), and ends when the plant sends HIL_Sync RunState=STOP (with ``--after-run S``
it stays on the bus up to S s more for a UDS tester, until SIGTERM). It answers a UDS
tester on 0x7E1/0x7DF (tcu.uds, docs/diag.md) and keeps its fault memory and what it
learned (the ACL gain over oil temperature, tcu.adaptation) in the NVM file of ``--nvm PATH`` (a corrupt or foreign file: the defaults, DTC P0603-46 and one line on
stderr; the run goes on). ``--xcp`` adds the XCP on CAN measurement and calibration
slave (docs/xcp.md).

Exit codes: 0 the plant ended the run, 1 a bad calibration / DBC file (one line naming
the file, the key and the reason), 2 a wrong argument (one line on stderr, ``canbus.cli``)
or the plant went silent, 3 the bus could not be opened or failed, 130 interrupted
(Ctrl-C), 143 terminated.
"""
from __future__ import annotations

import signal
import sys
import time

from canbus import cli
from dbc.protocol import STRATEGY_NAMES

EXIT_OK, EXIT_CONFIG, EXIT_PEER, EXIT_BUS, EXIT_INT, EXIT_TERM = 0, 1, 2, 3, 130, 143
READY_LINE = "tcu: ready"


def _say(text: str) -> None:
    print(f"tcu: {text}", flush=True)


def build_parser() -> cli.ArgumentParser:
    p = cli.ArgumentParser(prog="tcu", description="ACL-AMT transmission control unit on CAN")
    p.add_argument("--calibration", default=None, help="calibration TOML (default tcu/data/calibration.toml)")
    p.add_argument("--dbc", default=None, help="DBC file (default dbc/aclamt.dbc; it must match the "
                   "bus contract, dbc/contract.py)")
    p.add_argument("--strategy", choices=STRATEGY_NAMES, default=None,
                   help="override the calibration's shift strategy")
    p.add_argument("--realtime", action="store_true", help="own 10 ms wall-clock cycle instead of lockstep")
    p.add_argument("--peer-timeout", type=cli.positive_float, default=None,
                   help="seconds without the plant before giving up with exit 2 (lockstep: "
                   "after 1 s more on the own clock; default 2)")
    p.add_argument("--timing-out", default=None, metavar="FILE",
                   help="real time: write each cycle's wake-up time (monotonic s) to FILE, one a line")
    p.add_argument("--first-timeout", type=cli.positive_float, default=None,
                   help="seconds to wait for the plant at the start (default 120)")
    p.add_argument("--nvm", default=None, metavar="PATH",
                   help="NVM file (fault memory, tester-written identification, the learned ACL gain; "
                   "docs/diag.md, docs/tcu.md); "
                   "default none: kept in RAM for this run only")
    p.add_argument("--after-run", type=cli.positive_float, default=None, metavar="S",
                   help="after the plant's STOP stay on the bus up to S seconds for a UDS tester "
                   "(a real ECU's after-run: only the diagnostic server runs; SIGTERM ends it "
                   "with exit 0; default: exit at once)")
    p.add_argument("--xcp", action="store_true",
                   help="XCP on CAN slave for measurement and calibration (ids in dbc/xcp.py, docs/xcp.md)")
    p.add_argument("--xcp-save", default=None, metavar="FILE",
                   help="with --xcp: at the end write the working page as a calibration TOML")
    cli.add_bus_arguments(p)
    return p


def _on_term(signum, frame):
    raise SystemExit(EXIT_TERM)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _on_term)
    from canbus.bus import BusOpenError, open_bus_from_args
    from tcu import calibration as tcal
    try:
        cal = tcal.load_calibration(args.calibration)
    except tcal.CalibrationError as e:
        _say(f"refused calibration {args.calibration or tcal.DEFAULT_PATH}: {e}")     # hil run's words (hil.runner)
        return EXIT_CONFIG
    from dbc.codec import Codec, CodecError
    try:
        codec = Codec(args.dbc)
    except CodecError as e:
        _say(f"refused DBC: {e}")   # e names the file
        return EXIT_CONFIG
    from tcu import node as tnode
    from tcu.uds.ecu import DiagEcu
    try:
        diag = DiagEcu(args.nvm, cal)      # a bad NVM file: the defaults and one line on stderr
        node = tnode.TcuNode(cal, strategy=args.strategy, codec=codec, diag=diag)
    except Exception as e:
        _say(f"cannot build the TCU: {type(e).__name__}: {e}")
        return EXIT_CONFIG
    try:
        bus = open_bus_from_args(args)
    except BusOpenError as e:
        _say(str(e))
        return EXIT_BUS
    kw = {}
    if args.peer_timeout is not None:
        kw["peer_timeout_s"] = args.peer_timeout
    if args.first_timeout is not None:
        kw["first_timeout_s"] = args.first_timeout
    timing = None
    if args.timing_out and args.realtime:
        try:
            timing = open(args.timing_out, "w")
        except OSError as e:
            _say(f"cannot write {args.timing_out}: {e}")
            return EXIT_CONFIG
        kw["wakeup_log"] = timing
    xcp = None
    if args.xcp:
        from tcu.xcp.attach import attach
        bus = xcp = attach(node, bus)
        from dbc import xcp as xcp_ids
        _say(f"XCP slave on CAN ids {xcp_ids.CRO_ID:#05x} (commands) / {xcp_ids.DTO_ID:#05x} (responses, DAQ)")
    loop = tnode.RealtimeTcu(node, bus, **kw) if args.realtime else tnode.LockstepFollower(node, bus, **kw)
    mode = "real time" if args.realtime else "lockstep"
    print(f"{READY_LINE} ({mode}, strategy {args.strategy or 'from calibration'}) on "
          f"{getattr(bus, 'channel_info', bus)}", flush=True)
    code = EXIT_OK
    if args.realtime:
        loop.rt.start("tcu", lambda line: print(line, flush=True))   # before the clock starts
    t0 = time.monotonic()
    try:
        loop.run()
        extra = (f", {loop.overruns} overruns, max late {loop.max_late_s * 1e3:.1f} ms"
                 if args.realtime else "")
        _say(f"plant sent STOP: {node.steps} steps in {time.monotonic() - t0:.2f} s wall{extra}")
        if args.after_run:
            _after_run(node, loop, bus, args.after_run)
    except tnode.PeerLost as e:
        _say(f"stopped: {e}")
        code = EXIT_PEER
    except KeyboardInterrupt:
        _say(f"interrupted after {node.steps} steps")
        code = EXIT_INT
    except SystemExit as e:
        _say(f"terminated after {node.steps} steps")
        code = e.code if isinstance(e.code, int) else EXIT_TERM
    except OSError as e:
        _say(f"bus failed: {e}")
        code = EXIT_BUS
    except Exception as e:
        import can
        if isinstance(e, can.CanError):
            _say(f"bus failed: {e}")
            code = EXIT_BUS
        else:
            raise
    finally:
        if args.realtime and getattr(loop, "rt", None) is not None:
            _say(loop.rt.line())         # the real-time figures, whatever ended the loop
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        diag.close()                       # the operation cycle ends: fault memory to the NVM
        if node.diag.memory.nvm is not None and diag.nvm.write_error:
            _say(f"NVM {diag.nvm.write_error}")
        if timing is not None:
            timing.close()
        if xcp is not None:
            _xcp_end(xcp, args.xcp_save)
        fails = {n: {str(r): c for r, c in d.items()} for n, d in node.codec.failures.items()}
        if fails:
            _say(f"frames refused: {fails}")
        try:
            bus.shutdown()
        except Exception:
            pass
    return code


def _after_run(node, loop, bus, max_s: float) -> None:
    """tcu --after-run: the diagnostic server alone until SIGTERM or max_s (tcu.node.after_run)."""
    from tcu import node as tnode
    _say(f"after-run: the diagnostic server stays on the bus for up to {max_s:g} s (SIGTERM ends it)")
    t_sim = (loop.last_k or 0) * tnode.CYCLE_S
    n, how = 0, f"after {max_s:g} s"
    try:
        n = tnode.after_run(node, bus, max_s, t_sim)
    except SystemExit:
        how = "by SIGTERM"                     # the bench is done with it: a normal end
    _say(f"after-run ended {how}")


def _xcp_end(xcp, save: str | None) -> None:
    s = xcp.slave
    _say(f"XCP: {s.commands} commands, {s.errors} refused, {s.image.writes} calibration writes, "
         f"{s.daq_packets} DAQ packets" + (f", {s.internal_errors} internal errors (last: "
                                           f"{s.last_internal_error})" if s.internal_errors else ""))
    if save:
        try:
            with open(save, "w") as f:
                f.write(s.image.to_toml())
            _say(f"XCP: working page saved as {save}")
        except OSError as e:
            _say(f"XCP: cannot write {save}: {e.strerror or e}")


if __name__ == "__main__":
    sys.exit(main())
