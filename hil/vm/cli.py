"""The command line of the micro-VM: ``hil vm-run`` (also ``python -m hil.vm``)."""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Sequence

from .host import VmError
from .run import hil_run_command, prepare, smoke_command, vm_run_result

PROG = "hil vm-run"


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    from canbus.cli import ArgumentParser, positive_float, positive_int as count
    ap = ArgumentParser(
        prog=prog,
        description="Run a command inside a QEMU micro-VM with a real SocketCAN vcan0, "
                    "captured by candump -L into OUT/candump.log.")
    ap.add_argument("--out", default="hil-out/vm", help="host folder for the results (default: hil-out/vm)")
    ap.add_argument("--timeout", type=positive_float, default=900.0,
                    help="hard timeout for the whole VM in seconds (default 900)")
    ap.add_argument("--scenario", help="run `python -m hil run --transport socketcan --scenario S`")
    ap.add_argument("--frames", type=count, default=200,
                    help="frames for the default smoke workload (default 200)")
    ap.add_argument("--cwd", help="working directory inside the VM (default: the repository)")
    ap.add_argument("--env", action="append", default=[], metavar="K=V",
                    help="extra environment for the command (repeatable)")
    ap.add_argument("--mem", type=count, default=2048, help="VM memory in MiB (default 2048)")
    ap.add_argument("--smp", type=count, default=2, help="VM CPUs (default 2)")
    ap.add_argument("--quiet", action="store_true", help="do not copy the VM console to stderr")
    ap.add_argument("--prepare", action="store_true",
                    help="only check tools, fetch the kernel and build the initramfs")
    ap.add_argument("command", nargs=argparse.REMAINDER,
                    help="command to run in the VM (after --); default: the smoke workload")
    return ap


def main(argv: Sequence[str] | None = None, prog: str = PROG) -> int:
    """CLI: ``hil.vm.main(["--out", "OUT", "--", "cmd", ...])``; the ``hil vm-run`` verb.

    ``prog`` is the name the help and the errors give (``python -m hil.vm`` passes its own).
    """
    ap = build_parser(prog)
    args = ap.parse_args(list(argv) if argv is not None else None)

    try:
        if args.prepare:
            vmlinuz, initrd, release = prepare()
            print(f"kernel {release}: {vmlinuz}\ninitramfs: {initrd}")
            return 0
        cmd = list(args.command)
        if cmd and cmd[0] == "--":
            cmd = cmd[1:]
        out = Path(args.out).resolve()
        if cmd and args.scenario:
            ap.error("give either --scenario or a command, not both")
        if args.scenario:
            cmd = hil_run_command(args.scenario, out)
        elif not cmd:
            cmd = smoke_command(out, args.frames)
        env = {}
        for kv in args.env:
            k, sep, v = kv.partition("=")
            if not sep:
                ap.error(f"--env wants K=V, got {kv!r}")
            env[k] = v
        res = vm_run_result(cmd, out, args.timeout, cwd=args.cwd, env=env, mem_mb=args.mem,
                            smp=args.smp, echo=not args.quiet)
    except VmError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(dataclasses.asdict(res), indent=2))
    return res.returncode
