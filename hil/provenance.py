"""What a run was made of: every input file with a content hash, the package version and
the commit of the checkout, for report.json/md and the console header.

    inputs      scenario, vehicle, calibration, DBC (and the TCU's NVM file as the run
                starts with it, if any): the path (a shipped default by its path in the
                checkout) and the first 12 hex digits of the file's sha256; the
                ``--set`` keys and values when the run has any
    version     the ``[project] version`` of the checkout's pyproject.toml, else the
                installed distribution's
    commit      ``git rev-parse HEAD`` of the checkout (12 digits) and whether tracked
                files differ from it; null when the code does not run from a checkout
"""
from __future__ import annotations

import functools
import hashlib
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DIST_NAME = "aclamt"
HASH_DIGITS = 12


def sha256_short(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 16), b""):
            h.update(chunk)
    return h.hexdigest()[:HASH_DIGITS]


def version() -> str:
    """The package version (the checkout's pyproject version, else the installed one)."""
    from canbus.cli import version as _version
    return _version()


@functools.lru_cache(maxsize=4)
def git_commit(root: Path = ROOT) -> tuple[str | None, bool | None]:
    """(commit, modified) of the checkout at ``root``; (None, None) outside one. Asked
    once per process (a sweep of many runs does not ask git each time)."""
    if not (root / ".git").exists():
        return None, None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return None, None
        st = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                            capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None, None
    return head.stdout.strip()[:HASH_DIGITS], (bool(st.stdout.strip()) if st.returncode == 0 else None)


@dataclass(frozen=True)
class InputFile:
    kind: str                 # scenario | vehicle | calibration | dbc
    path: str                 # as given; a shipped default: its path in the checkout
    sha256: str               # first 12 hex digits
    shipped: bool             # the file that comes with the package

    def to_dict(self) -> dict[str, Any]:
        return {"path": self.path, "sha256": self.sha256, "shipped": self.shipped}


@dataclass(frozen=True)
class Provenance:
    inputs: tuple[InputFile, ...]
    version: str
    commit: str | None
    modified: bool | None     # tracked files differ from the commit
    set_values: dict[str, Any] = field(default_factory=dict)   # the --set keys of the run

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"package": DIST_NAME, "version": self.version, "commit": self.commit,
                             "modified": self.modified,
                             "inputs": {f.kind: f.to_dict() for f in self.inputs}}
        d["set"] = dict(self.set_values) if self.set_values else None
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Provenance":
        return cls(inputs=tuple(InputFile(kind=k, path=v["path"], sha256=v["sha256"], shipped=v["shipped"])
                                for k, v in (d.get("inputs") or {}).items()),
                   version=d.get("version") or "unknown", commit=d.get("commit"),
                   modified=d.get("modified"), set_values=dict(d.get("set") or {}))

    def line(self) -> str:
        """One console line: every input with its hash, the version and the commit."""
        parts = [f"{f.kind} {f.path} sha256:{f.sha256}" for f in self.inputs]
        if self.set_values:
            parts.append("--set " + " ".join(f"{k}={v}" for k, v in self.set_values.items()))
        code = f"{DIST_NAME} {self.version}"
        if self.commit:
            code += f", commit {self.commit}" + (" (modified)" if self.modified else "")
        return "inputs: " + ", ".join(parts) + "; " + code


def _input(kind: str, given: str | Path | None, default: Path) -> InputFile:
    path = Path(given) if given is not None else default
    shipped = path.resolve() == default.resolve()
    try:
        shown = str(path.resolve().relative_to(ROOT)) if shipped else str(given)
    except ValueError:
        shown = str(path)
    return InputFile(kind=kind, path=shown, sha256=sha256_short(path), shipped=shipped)


def collect(scenario: str | Path, vehicle: str | Path | None = None, calibration: str | Path | None = None,
            dbc: str | Path | None = None, set_values: dict[str, Any] | None = None,
            nvm: str | Path | None = None) -> Provenance:
    """The provenance of a run: ``scenario`` is the resolved scenario file; the others
    None for the shipped defaults. The files were validated (they exist). ``nvm``: the
    TCU's NVM file as the run starts with it (recorded if it exists)."""
    from dbc import DBC_PATH
    from plant.params import DEFAULT_VEHICLE_PATH
    from tcu.calibration import DEFAULT_PATH as DEFAULT_CALIBRATION
    scenario = Path(scenario)
    inputs = (InputFile("scenario", _shown_scenario(scenario), sha256_short(scenario),
                        scenario.resolve().parent == (ROOT / "plant" / "scenarios").resolve()),
              _input("vehicle", vehicle, DEFAULT_VEHICLE_PATH),
              _input("calibration", calibration, DEFAULT_CALIBRATION),
              _input("dbc", dbc, Path(DBC_PATH)))
    if nvm is not None and Path(nvm).is_file():
        inputs += (InputFile("nvm", str(nvm), sha256_short(nvm), False),)
    commit, modified = git_commit()
    return Provenance(inputs=inputs, version=version(), commit=commit, modified=modified,
                      set_values=dict(set_values or {}))


def _shown_scenario(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)
