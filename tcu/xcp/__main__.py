"""``python -m tcu.xcp``: files of the TCU's XCP slave (docs/xcp.md).

    python -m tcu.xcp a2l [--calibration FILE] [--out tcu.a2l]   # the A2L (stdout without --out)
    python -m tcu.xcp layout [--calibration FILE]                # the memory map, one line a variable

Exit codes: 0 done, 1 a calibration that cannot be loaded or a file that cannot be
written (one line), 2 a wrong argument.
"""
from __future__ import annotations

import sys

from canbus import cli


def build_parser() -> cli.ArgumentParser:
    p = cli.ArgumentParser(prog="python -m tcu.xcp", description="XCP slave of the TCU: A2L and memory map")
    sub = p.add_subparsers(dest="verb", required=True)
    a = sub.add_parser("a2l", help="write the A2L file")
    a.add_argument("--calibration", default=None, help="calibration TOML (default tcu/data/calibration.toml)")
    a.add_argument("--out", default=None, help="A2L file to write (default stdout)")
    m = sub.add_parser("layout", help="print the memory map")
    m.add_argument("--calibration", default=None, help="calibration TOML (default tcu/data/calibration.toml)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from tcu import calibration as tcal
    try:
        cal = tcal.load_calibration(args.calibration)
    except tcal.CalibrationError as e:
        print(f"tcu.xcp: refused calibration {args.calibration or tcal.DEFAULT_PATH}: {e}", file=sys.stderr)
        return 1
    if args.verb == "layout":
        from . import measure
        from .image import CalImage
        for p in CalImage(cal).params:
            print(f"0x{p.address:08X} {p.size:4d}  {p.dtype}{'x' + str(p.count) if p.count > 1 else '':<4} "
                  f"CHARACTERISTIC {p.key}")
        for v in measure.VARIABLES:
            print(f"0x{v.address:08X} {v.size:4d}  {v.dtype:<7} MEASUREMENT {v.name}")
        return 0
    from .a2l import generate
    text = generate(cal)
    if args.out is None:
        sys.stdout.write(text)
        return 0
    try:
        with open(args.out, "w", encoding="latin-1") as f:
            f.write(text)
    except OSError as e:
        print(f"tcu.xcp: cannot write {args.out}: {e.strerror or e}", file=sys.stderr)
        return 1
    print(f"tcu.xcp: wrote {args.out} ({text.count('/begin CHARACTERISTIC')} characteristics, "
          f"{text.count('/begin MEASUREMENT')} measurements)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
