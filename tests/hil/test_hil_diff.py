"""hil diff A B: two runs side by side, shift by shift; the shift speed in the console
summary and report.md."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil import diff as hdiff
from hil import report
from hil.__main__ import main as hil_main
from tcu.calibration import DEFAULT_PATH

LINE = "upshift_rpm   = [1700.0, 2500.0, 2900.0, 3300.0, 3500.0]"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """one_upshift with the shipped calibration (A) and with a 3000 rpm full-load line (B)."""
    from hil import runner
    root = tmp_path_factory.mktemp("diff")
    cal = root / "cal3000.toml"
    text = DEFAULT_PATH.read_text()
    assert LINE in text
    cal.write_text(text.replace(LINE, LINE.replace("3500.0]", "3000.0]")))
    a, b = root / "a", root / "b"
    for d, c in ((a, None), (b, cal)):
        res = runner.run(runner.RunOptions(scenario="one_upshift", transport="virtual", out=str(d),
                                           calibration=str(c) if c else None, quiet=True))
        assert res.code == 0
    return a, b, root


def _snapshot(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir()) if p.is_file()}


def test_diff_shift_by_shift(runs, capsys):
    a, b, root = runs
    before = (_snapshot(a), _snapshot(b))
    out = root / "d"
    assert hil_main(["diff", str(a), str(b), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert (_snapshot(a), _snapshot(b)) == before            # A and B only read
    d = json.loads((out / "diff.json").read_text())
    ra, rb = (json.loads((x / "report.json").read_text()) for x in (a, b))
    first = d["shifts"][0]
    assert first["shift"] == "1->2 upshift" and first["in_a"] and first["in_b"]
    rows = {r["key"]: r for r in first["rows"]}
    sa = next(s for s in ra["shifts"] if s["kind"] == "upshift")
    sb = next(s for s in rb["shifts"] if s["kind"] == "upshift")
    for key in ("n_e_start_rpm", "duration_s", "min_accel_gearless_mps2", "peak_jerk_mps3",
                "acl_energy_J", "clutch_energy_J"):
        assert rows[key]["a"] == sa[key] and rows[key]["b"] == sb[key]
        assert rows[key]["b_minus_a"] == pytest.approx(sb[key] - sa[key], abs=1e-6)
    for ph, v in sa["phase_durations_s"].items():
        assert rows[f"phase:{ph}"]["a"] == v
    # the 3000 rpm line shifts earlier: the shift speed shows it
    assert sb["n_e_start_rpm"] < sa["n_e_start_rpm"] - 100
    md = (out / "diff.md").read_text()
    assert "| engine speed at start | rpm | " in md and "## Shift 1: 1->2 upshift" in md
    assert f"{sa['n_e_start_rpm']:.0f}" in printed and f"{sb['n_e_start_rpm']:.0f}" in printed
    assert (out / "diff.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_pairing_by_kind_and_order():
    def s(f, t, t0, kind="upshift"):
        return {"from_gear": f, "to_gear": t, "kind": kind, "t_start_s": t0, "duration_s": 0.5,
                "phase_durations_s": {"SYNC": 0.2}}
    a = [s(1, 1, 0.0, "startup"), s(1, 2, 1.0), s(2, 3, 2.0), s(3, 2, 4.0, "downshift")]
    b = [s(1, 2, 1.1), s(2, 3, 2.5), s(3, 4, 3.0)]
    pairs = hdiff.pair_shifts(a, b)
    got = [((x or {}).get("t_start_s"), (y or {}).get("t_start_s")) for x, y in pairs]
    assert got == [(1.0, 1.1), (2.0, 2.5), (None, 3.0), (4.0, None)]
    d = hdiff.diff({"shifts": a}, {"shifts": b})
    lines = "\n".join(hdiff.table_lines(d, "A", "B"))
    assert "3->4 upshift (only in B)" in lines and "3->2 downshift (only in A)" in lines


def test_a_run_without_report_json_is_built_from_its_files(runs, tmp_path):
    a, b, _ = runs
    bare = tmp_path / "bare"
    bare.mkdir()
    for f in ("trace.log", "plant.csv", "events.json"):
        (bare / f).write_bytes((a / f).read_bytes())
    d = hdiff.run_diff(a, bare, tmp_path / "d", quiet=True, with_plot=False)
    assert d["shifts"] and all(s["in_a"] and s["in_b"] for s in d["shifts"])
    assert all(r["b_minus_a"] in (0, None) for s in d["shifts"] for r in s["rows"])
    assert not (bare / "report.json").exists()


def test_not_a_run_directory_is_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert hil_main(["diff", str(tmp_path / "empty"), str(tmp_path / "nope"), "--out", str(tmp_path / "d")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "neither report.json nor trace.log" in err[0]
    assert not (tmp_path / "d").exists()


def test_shift_speed_in_summary_and_report_md(runs):
    a, _, _ = runs
    r = json.loads((a / "report.json").read_text())
    up = next(s for s in r["shifts"] if s["kind"] == "upshift")
    lines = report.summary_lines(r)
    head = next(ln for ln in lines if ln.startswith("shift"))
    assert head.split()[3] == "n_e"
    row = next(ln for ln in lines if ln.startswith("1->2"))
    assert row.split()[3] == f"{up['n_e_start_rpm']:.0f}"
    assert any(ln.startswith("units:") and "n_e = engine speed at the start" in ln for ln in lines)
    md = (a / "report.md").read_text()
    assert "| engine speed at start rpm |" in md
    assert f"| {up['t_start_s']:.2f} | {up['n_e_start_rpm']:.0f} |" in md
