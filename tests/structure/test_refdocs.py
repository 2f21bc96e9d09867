"""The reference documents are generated from the code (python -m tools.refdocs) and
tested against it: not stale, every key and signal documented, report.json's keys the
documented ones, both ways and on two transports."""
from __future__ import annotations

import json
import re
from pathlib import Path

import cantools
import pytest

from tools import refdocs

ROOT = Path(__file__).resolve().parents[2]


def test_generated_documents_are_not_stale():
    assert refdocs.stale() == [], "run: python -m tools.refdocs --write"


def test_the_check_command_says_stale(monkeypatch, capsys):
    monkeypatch.setitem(refdocs.DOCS, "docs/glossary.md", lambda: "something else\n")
    assert refdocs.main(["--check"]) == 1
    assert "stale: docs/glossary.md" in capsys.readouterr().err


def _rows(text: str) -> dict[str, list[str]]:
    """First cell (without backticks) -> the cells of each Markdown table row."""
    out = {}
    for line in text.splitlines():
        if line.startswith("| `"):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
            out[cells[0].strip("`")] = cells
    return out


def test_every_calibration_key_is_documented():
    from tcu.calibration import DEFAULT_PATH, SCHEMA, load_calibration
    rows = _rows((ROOT / "docs/reference/calibration.md").read_text())
    cal = load_calibration(DEFAULT_PATH)
    n = 0
    for sec, keys in SCHEMA.items():
        for k, (kind, lo, hi, desc) in keys.items():
            name = f"{sec}.{k}" if sec else k
            cells = rows[name]
            n += 1
            assert cells[5], f"{name}: no meaning"
            if lo is not None:
                assert cells[3] == f"{lo:g} .. {hi:g}", name
            value = getattr(getattr(cal, sec), k) if sec else getattr(cal, k)
            shown = cells[4]
            if isinstance(value, tuple):
                assert shown == "[" + ", ".join(f"{v:g}" for v in value) + "]", name
            elif isinstance(value, bool):
                assert shown == str(value).lower(), name
            elif isinstance(value, float):
                assert shown == f"{value:g}", name
    assert n == len(rows) and n > 120


def test_every_message_and_signal_is_documented():
    from dbc import DBC_PATH
    db = cantools.database.load_file(str(DBC_PATH))
    text = (ROOT / "docs/reference/dbc.md").read_text()
    for m in db.messages:
        sec = text.split(f"## {m.name} (0x{m.frame_id:03X}")[1].split("\n## ")[0]
        rows = _rows(sec)
        assert set(rows) == {s.name for s in m.signals}, m.name
        for s in m.signals:
            c = rows[s.name]
            assert c[1].startswith(f"{s.start}\\|{s.length}") and c[3] == f"{s.scale:g}", s.name
            assert c[8], f"{m.name}.{s.name}: no meaning (add a CM_ SG_ comment to the DBC)"
            for raw, label in (s.choices or {}).items():
                assert f"{raw} {label}" in c[7]
        assert f"every {m.cycle_time} ms" in text


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    """report.json of one_upshift in one process and over the hub (two processes)."""
    from hil import runner
    out = {}
    for transport in ("virtual", "hub"):
        d = tmp_path_factory.mktemp(transport)
        res = runner.run(runner.RunOptions(scenario="one_upshift", transport=transport, out=str(d),
                                           quiet=True))
        assert res.code == 0, res.message
        out[transport] = json.loads((d / "report.json").read_text())
    return out


def test_report_keys_are_the_documented_ones_on_every_transport(reports):
    from hil.report_schema import REPORT_KEYS, SHIFT_KEYS, TARGET_KEYS
    rows = _rows((ROOT / "docs/reference/report.md").read_text())
    assert set(rows) >= set(REPORT_KEYS) | set(SHIFT_KEYS)
    for transport, r in reports.items():
        assert set(r) == set(REPORT_KEYS), (transport, set(r) ^ set(REPORT_KEYS))
        assert r["shifts"]
        for s in r["shifts"]:
            assert set(s) == set(SHIFT_KEYS), (transport, set(s) ^ set(SHIFT_KEYS))
        for t in r["targets"]:
            assert set(t) == set(TARGET_KEYS)
    assert reports["hub"]["exit_codes"] == {"tcu": 0, "plant": 0}
    assert reports["virtual"]["exit_codes"] is None


def _code_words() -> set[str]:
    words: set[str] = set()
    for pkg in ("dbc", "canbus", "plant", "tcu", "hil"):
        for f in (ROOT / pkg).rglob("*"):
            if f.suffix in (".py", ".toml", ".dbc"):
                words |= set(re.findall(r"[A-Za-z_][A-Za-z_0-9]*", f.read_text()))
    return words


def test_every_glossary_name_is_in_the_code():
    words = _code_words()
    for sym, _, _, _, names in refdocs.GLOSSARY:
        for n in names:
            for part in n.split("."):
                assert part in words, f"glossary {sym}: {n} ({part}) is not a name of the code"
    text = (ROOT / "docs/glossary.md").read_text()
    for sym in ("tau_i", "J*", "omega_p", "T_g", "(omega_p)_next", "k_P"):
        assert sym in text


def test_architecture_shows_every_layer_and_its_imports():
    text = (ROOT / "docs/architecture.md").read_text()
    imp = refdocs.package_imports()
    for name, _ in refdocs.LAYERS:
        line = next(ln for ln in text.splitlines() if ln.startswith(f"| {name} "))
        assert line.endswith("imports: " + (", ".join(sorted(imp[name], key=[n for n, _ in refdocs.LAYERS].index)) or "-"))
    assert imp["tcu"].isdisjoint({"plant", "hil", "tools"}) and imp["plant"].isdisjoint({"tcu", "hil", "tools"})
    for msg in ("TCU_EngineTorqueReq", "HIL_Sync", "VEH_Dynamics"):
        assert msg in text
