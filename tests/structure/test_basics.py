"""Project basics: a licence, a changelog, ``--version`` on every command, and docs that
stand alone (no file outside the repository, no internal issue numbers)."""
from __future__ import annotations

import contextlib
import importlib
import io
import re
import tomllib
from pathlib import Path

import pytest

from canbus import cli

ROOT = Path(__file__).resolve().parents[2]
# every command-line entry point: module -> the argv prefix that reaches a parser
ENTRY_POINTS = {
    "hil.__main__": [], "plant.__main__": [], "tcu.__main__": [], "tcu.diagram": [],
    "hil.inproc": [], "hil.vm": [], "tools.bench": [],
    "tools.bench_codec": [], "tools.bench_plant": [], "tools.busload": [],
    "tools.fault_table": [], "tools.fuzz": [], "tools.paper_figures": [], "tools.vm_smoke": [],
    "tools.refdocs": [],
}
HIL_VERBS = ("run", "compare", "diff", "report", "calibrate", "scenarios", "hub", "vm-run")


def _pyproject_version() -> str:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]


def _main_modules() -> set[str]:
    """Every module of the repository's packages that defines main()."""
    found = set()
    for pkg in ("dbc", "canbus", "plant", "tcu", "hil", "tools"):
        for f in sorted((ROOT / pkg).glob("*.py")):
            if re.search(r"^def main\(", f.read_text(), re.M):
                found.add(f"{pkg}.{f.stem}")
    return found


def test_every_entry_point_is_listed():
    missing = _main_modules() - set(ENTRY_POINTS)
    assert not missing, f"add {sorted(missing)} to ENTRY_POINTS (they need --version and help)"


def _run_main(module: str, argv: list[str]) -> tuple[int, str, str]:
    mod = importlib.import_module(module)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = mod.main(argv)
        except SystemExit as e:
            code = e.code
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("module", sorted(ENTRY_POINTS))
def test_version_on_every_command(module):
    code, out, _ = _run_main(module, ENTRY_POINTS[module] + ["--version"])
    assert code == 0
    assert out.strip().endswith(" " + _pyproject_version()), out


@pytest.mark.parametrize("verb", HIL_VERBS)
def test_version_on_every_hil_verb(verb):
    code, out, _ = _run_main("hil.__main__", [verb, "--version"])
    assert code == 0
    assert out.strip() == f"hil {verb} {_pyproject_version()}"


def test_version_is_the_checkouts():
    assert cli.version() == _pyproject_version()


def test_licence_and_changelog():
    lic = (ROOT / "LICENSE").read_text()
    assert lic.startswith("MIT License")
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "License :: OSI Approved :: MIT License" in meta["classifiers"]
    log = (ROOT / "CHANGELOG.md").read_text()
    assert "## Unreleased" in log and "## 0.1.0" in log
    assert "LGPL" in (ROOT / "README.md").read_text()


def _repo_text_files():
    for f in sorted(ROOT.rglob("*")):
        rel = f.relative_to(ROOT)
        if rel.parts[0] in (".git", "hil-out", "build") or "__pycache__" in rel.parts \
                or rel.parts[0].endswith(".egg-info") or rel.parts[0].startswith("."):
            continue
        if f.is_file() and f.suffix in (".py", ".md", ".toml", ".dbc", ".sh", ".txt"):
            yield rel, f.read_text(errors="replace")


# what points outside the repository or into the project's internal tracker
OUTSIDE = [
    (re.compile(r"DESIGN(\.md)?\b|STYLE\.md"), "a design note that is not in the repository"),
    (re.compile(r"\b[Ii]ssue \d+|\b[Pp]oint \d+ of|\bthe issue\b"), "an internal issue reference"),
    (re.compile(r"/work/|/home/\w+|/tmp/bash_jobs"), "an absolute path of a machine"),
]


def test_docs_and_code_stand_alone():
    bad = []
    for rel, text in _repo_text_files():
        if rel.name in ("CHANGELOG.md",) or rel == Path("tests/structure/test_basics.py"):
            continue
        for i, line in enumerate(text.splitlines(), 1):
            for rx, why in OUTSIDE:
                if rx.search(line):
                    bad.append(f"{rel}:{i}: {why}: {line.strip()[:80]}")
    assert not bad, "\n".join(bad)
