"""Command-line plumbing shared by every entry point (``hil``, ``plant``, ``tcu``, the
tools): argument errors are ONE line, and numeric options are checked when parsed.

    from canbus import cli
    p = cli.ArgumentParser(prog="plant", description="...")
    p.add_argument("--echo-timeout", type=cli.positive_float)
    args = p.parse_args(argv)          # a wrong argument: one line on stderr, exit 2

A wrong argument (unknown option or verb, bad choice, a value of the wrong kind or
range, a missing value or verb) prints

    hil run: error: argument --transport: invalid choice: 'cann' (choose from auto, socketcan, hub, virtual); see hil run --help

on stderr and exits with ``EXIT_USAGE`` = 2 (argparse's convention), never a usage
block. Subparsers inherit the class (``add_subparsers`` passes ``parser_class``).
Every parser made with it has ``--version`` (``hil run --version`` prints
``hil run 0.2.0.dev0``; :func:`version` says where the number comes from).
Standard library only: the entry points import it before anything heavy.
"""
from __future__ import annotations

import argparse
import re
import sys
import tomllib
from pathlib import Path
from typing import NoReturn, Sequence

EXIT_USAGE = 2
DIST_NAME = "aclamt"
_CHECKOUT_PYPROJECT = Path(__file__).resolve().parent.parent / "pyproject.toml"


def version() -> str:
    """The package version. From a checkout (a pyproject.toml of ``aclamt`` next to the
    packages) the checkout's own ``[project] version``: an editable install's metadata
    can be older than the code it runs. Otherwise the installed distribution's
    (``importlib.metadata``); ``unknown`` if neither says."""
    try:
        with open(_CHECKOUT_PYPROJECT, "rb") as f:
            project = tomllib.load(f).get("project", {})
        if project.get("name") == DIST_NAME and isinstance(project.get("version"), str):
            return project["version"]
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        pass
    from importlib import metadata
    try:
        return metadata.version(DIST_NAME)
    except metadata.PackageNotFoundError:
        return "unknown"


def one_line(text: str, limit: int = 400) -> str:
    """``text`` with every run of whitespace (newlines too) made one space, and cut to
    ``limit`` characters: a message that always fits one line."""
    flat = " ".join(str(text).split())
    return flat if len(flat) <= limit else flat[:limit - 3] + "..."


def nearest(word: object, names) -> str | None:
    """The name of ``names`` closest to a mistyped ``word`` (difflib), or None."""
    import difflib
    close = difflib.get_close_matches(str(word), [str(n) for n in names], n=1, cutoff=0.6)
    return close[0] if close else None


def did_you_mean(word: object, names, what: str = "allowed") -> str:
    """``did you mean 'kickdown'? allowed: a, b, c`` (or only the list when nothing is
    close): the tail of a refusal of a mistyped name."""
    names = [str(n) for n in names]
    near = nearest(word, names)
    return (f"did you mean {near!r}? " if near else "") + f"{what}: " + ", ".join(names)


def _unquote_choices(message: str) -> str:
    # argparse 3.11 writes "(choose from 'a', 'b')"; the names read better bare, and a
    # near one is named first
    def repl(m):
        names = [n.strip().strip("'") for n in m.group(2).split(",")]
        near = nearest(m.group(1), names)
        hint = f": did you mean {near!r}?" if near else ""
        return f"invalid choice: {m.group(1)!r}{hint} (choose from " + ", ".join(names) + ")"
    return re.sub(r"invalid choice: '([^']*)' \(choose from ([^)]*)\)", repl, message)


class ArgumentParser(argparse.ArgumentParser):
    """argparse.ArgumentParser whose errors are one line naming the problem and the
    --help to read, on stderr, exit status 2; and a ``--version``."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.add_argument("--version", action="version", version=f"%(prog)s {version()}",
                          help="print the program's name and the package version, and exit")

    def error(self, message: str) -> NoReturn:
        text = one_line(_unquote_choices(message))
        self.exit(EXIT_USAGE, f"{self.prog}: error: {text}; see {self.prog} --help\n")

    def add_subparsers(self, **kwargs):
        kwargs.setdefault("parser_class", type(self))
        return super().add_subparsers(**kwargs)

    def parse_args(self, args: Sequence[str] | None = None, namespace=None):
        # argparse reports an unknown option of a verb from the top parser ("hil: error:
        # unrecognized arguments"); name the verb whose options they are instead
        argv = list(sys.argv[1:] if args is None else args)
        ns, extras = self.parse_known_args(argv, namespace)
        if extras:
            self._owner(ns, argv, extras[0]).error("unrecognized arguments: " + " ".join(extras))
        return ns

    def _owner(self, ns, argv: list[str], extra: str) -> "ArgumentParser":
        """The parser whose arguments ``extra`` is among: the deepest verb given before it."""
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                name = getattr(ns, action.dest, None) if action.dest != argparse.SUPPRESS else None
                sub = action.choices.get(name) if name is not None else None
                if isinstance(sub, ArgumentParser) and name in argv:
                    rest = argv[argv.index(name) + 1:]
                    if extra in rest:
                        return sub._owner(ns, rest, extra)
        return self

    def require_verb(self, ns, dest: str = "verb") -> None:
        """One-line error when no verb was given (argparse's own text is poor)."""
        if getattr(ns, dest, None) is None:
            verbs = []
            for action in self._actions:
                if isinstance(action, argparse._SubParsersAction):
                    verbs = list(action.choices)
            self.error("a verb is required (" + ", ".join(verbs) + ")")


# ------------------------------------------------------------------ option types
# argparse turns ArgumentTypeError into "argument --x: <message>"
def _number(text: str, kind: type, what: str):
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None


def positive_float(text: str) -> float:
    """A finite number > 0 (a timeout, a duration)."""
    v = _number(text, float, "a number")
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number > 0")
    return v


def nonneg_float(text: str) -> float:
    """A finite number >= 0."""
    v = _number(text, float, "a number")
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number >= 0")
    return v


def positive_int(text: str) -> int:
    """An integer >= 1 (a count)."""
    v = _number(text, int, "an integer")
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v} must be an integer >= 1")
    return v


def port(text: str) -> int:
    """A TCP port 1..65535."""
    v = _number(text, int, "a port number")
    if not 1 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{v} is not a port (1..65535)")
    return v


def port_or_free(text: str) -> int:
    """A TCP port 1..65535, or 0 for a free one."""
    v = _number(text, int, "a port number")
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{v} is not a port (1..65535, or 0 for a free one)")
    return v


def out_dir(text: str) -> str:
    """An output directory: it may not exist yet, but neither it nor the nearest of its
    parents that exists may be a file (it could never be made)."""
    if not text:
        raise argparse.ArgumentTypeError("empty path")
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text} exists and is not a directory")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise argparse.ArgumentTypeError(f"{text}: {parent} is a file, not a directory")
            break
    return text


def out_file(text: str) -> str:
    """A file to write: not a directory, and its folder (made if missing) not under a file."""
    if not text:
        raise argparse.ArgumentTypeError("empty path")
    p = Path(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a directory, not a file")
    out_dir(str(p.parent) if str(p.parent) else ".")
    return text


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """``--interface/--channel/--bitrate/--can-context`` for an entry point's argparse
    parser; unset options fall back to python-can's configuration
    (:func:`canbus.bus.open_bus_from_args` opens the bus they name)."""
    from dbc.protocol import BITRATE
    group = parser.add_argument_group("CAN bus (default: python-can configuration: "
                                      "CAN_INTERFACE, CAN_CHANNEL, ~/.canrc)")
    group.add_argument("--interface", "-i", default=None,
                       help="socketcan | remote (the hub) | virtual, or any python-can "
                       "interface of a real adapter: slcan, pcan, kvaser, vector, gs_usb ...")
    group.add_argument("--channel", "-c", default=None,
                       help="vcan0 | ws://127.0.0.1:PORT/ | a virtual channel name | the "
                       "adapter's channel (/dev/ttyACM0, PCAN_USBBUS1, 0 ...)")
    group.add_argument("--bitrate", type=positive_int, default=None,
                       help=f"bit/s for an adapter (default {BITRATE}, the bus's)")
    group.add_argument("--can-context", default=None,
                       help="~/.canrc section / CAN_*_<context> variables to use")
