"""Every input on record and a scripting API (docs/hil.md "Provenance", "Scripting"):
report.json/md and the console header name the scenario, vehicle, calibration and DBC
with a content hash, the version and the commit; the output folder comes from the
scenario file's name; hil.run(...) is quiet when asked and returns typed objects."""
from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest

import hil
from hil import provenance, runner
from hil.results import Report, Shift
from plant import scenario as scn

ROOT = Path(__file__).resolve().parents[2]


def _sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]


@pytest.fixture(scope="module")
def own_files(tmp_path_factory):
    """A user's copies of the shipped vehicle and calibration, one value changed each."""
    d = tmp_path_factory.mktemp("own")
    veh = d / "heavy.toml"
    text = (ROOT / "plant/data/reference_sedan.toml").read_text()
    assert "mass_kg = 1400.0" in text
    veh.write_text(text.replace("mass_kg = 1400.0", "mass_kg = 1500.0"))
    cal = d / "cal.toml"
    cal.write_text((ROOT / "tcu/data/calibration.toml").read_text() + "\n# my copy\n")
    return veh, cal


@pytest.fixture(scope="module")
def api_run(tmp_path_factory, own_files):
    out = tmp_path_factory.mktemp("api")
    veh, cal = own_files
    return hil.run("one_upshift", transport="virtual", out=str(out), quiet=True,
                   vehicle=str(veh), calibration=str(cal)), out


def test_report_names_every_input_with_its_hash(api_run, own_files):
    res, out = api_run
    veh, cal = own_files
    p = json.loads((out / "report.json").read_text())["provenance"]
    inputs = p["inputs"]
    assert set(inputs) == {"scenario", "vehicle", "calibration", "dbc"}
    assert inputs["scenario"] == {"path": "plant/scenarios/one_upshift.toml",
                                  "sha256": _sha(scn.resolve("one_upshift")), "shipped": True}
    assert inputs["vehicle"] == {"path": str(veh), "sha256": _sha(veh), "shipped": False}
    assert inputs["calibration"]["sha256"] == _sha(cal) != _sha(ROOT / "tcu/data/calibration.toml")
    assert inputs["dbc"]["sha256"] == _sha(ROOT / "dbc/aclamt.dbc") and inputs["dbc"]["shipped"]
    assert p["set"] is None
    assert p["version"] == tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    if (ROOT / ".git").exists():
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
        assert p["commit"] == head.stdout.strip()[:12] and isinstance(p["modified"], bool)
    md = (out / "report.md").read_text()
    assert "## Inputs" in md and _sha(veh) in md and f"aclamt {p['version']}" in md


def test_the_console_header_names_the_inputs(tmp_path, capsys):
    res = runner.run(runner.RunOptions(scenario="one_upshift", transport="virtual", out=str(tmp_path)))
    assert res.code == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("hil: scenario one_upshift")
    inputs = lines[1]
    assert inputs.startswith("hil: inputs: scenario plant/scenarios/one_upshift.toml sha256:")
    for kind in ("vehicle", "calibration", "dbc"):
        assert f", {kind} " in inputs
    assert f"sha256:{_sha(ROOT / 'dbc/aclamt.dbc')}" in inputs and "; aclamt " in inputs


def test_set_keys_are_on_record():
    p = provenance.collect(scn.resolve("one_upshift"), set_values={"tol.mass_kg": 0.05})
    assert p.to_dict()["set"] == {"tol.mass_kg": 0.05}
    assert "--set tol.mass_kg=0.05" in p.line()
    assert provenance.Provenance.from_dict(p.to_dict()) == p


def test_the_result_is_typed(api_run):
    res, out = api_run
    assert res.code == 0 and res.passed and res.out_dir == out
    rep = res.report
    assert isinstance(rep, Report) and rep == json.loads((out / "report.json").read_text())
    assert [(s.from_gear, s.to_gear) for s in rep.upshifts] == [(1, 2)]
    s = rep.shifts[0]
    assert isinstance(s, Shift) and s.phases[0] == "HANDOVER" and s.n_e_start_rpm > 3000
    assert rep.passed and all(c.passed for c in rep.targets)
    assert rep.provenance.inputs[0].kind == "scenario"
    assert Report.load(out) == rep


def test_quiet_run_prints_nothing(tmp_path, capsys):
    res = hil.run("one_upshift", transport="virtual", out=str(tmp_path), quiet=True)
    assert res.code == 0 and capsys.readouterr().out == ""


def test_the_output_folder_is_the_scenario_files_name(tmp_path, monkeypatch, capsys):
    """A copy of a shipped scenario under another file name writes into hil-out/<stem>,
    whatever its name key says (here in a temporary working directory)."""
    mine = tmp_path / "my_kick.toml"
    shutil.copy(scn.resolve("one_upshift"), mine)
    assert runner.default_out(str(mine)) == Path("hil-out/my_kick")
    assert runner.default_out(None) == Path("hil-out/full_acceleration")
    monkeypatch.chdir(tmp_path)
    res = runner.run(runner.RunOptions(scenario=str(mine), transport="virtual", quiet=True))
    assert res.code == 0 and res.out_dir == Path("hil-out/my_kick")
    assert json.loads((tmp_path / "hil-out/my_kick/report.json").read_text())["scenario"] == "one_upshift"
    assert not (tmp_path / "hil-out/one_upshift").exists()


def test_a_sweep_as_in_the_docs(tmp_path):
    """The docs' sweep: the vehicle mass against the 1->2 shift, one run each."""
    base = (ROOT / "plant/data/reference_sedan.toml").read_text()
    assert "mass_kg = 1400.0" in base
    rows = []
    for mass in (1300.0, 1700.0):
        veh = tmp_path / f"veh_{mass:.0f}.toml"
        veh.write_text(base.replace("mass_kg = 1400.0", f"mass_kg = {mass}"))
        res = hil.run("one_upshift", vehicle=str(veh), transport="virtual", quiet=True,
                      out=str(tmp_path / f"m{mass:.0f}"))
        up = res.report.upshifts[0]
        rows.append((mass, up.duration_s, res.report["final_speed_kph"]))
        assert up.duration_s > 0 and res.report.provenance.inputs[1].sha256 != provenance.sha256_short(
            ROOT / "plant/data/reference_sedan.toml")
    assert rows[0][2] > rows[1][2]                  # the heavier car is slower at the end


def test_hil_report_rebuilds_the_checks_of_the_recorded_scenario(tmp_path, capsys):
    """hil report DIR finds the scenario by its provenance (same sha256): a fault run's
    rebuilt report has the same targets, fault checks and reaction as the run's."""
    from hil.__main__ import main
    out = tmp_path / "run"
    assert main(["run", "--scenario", "fault_sleeve_stuck", "--transport", "virtual", "--quiet",
                 "--out", str(out)]) == 0
    first = json.loads((out / "report.json").read_text())
    assert any(c["shift"] == "fault" for c in first["targets"])
    assert main(["report", str(out)]) == 0
    again = json.loads((out / "report.json").read_text())
    for key in ("targets", "fault_reaction", "provenance", "strategies", "shifts"):
        assert again[key] == first[key], key
    # a scenario file that changed since the run is not used: the checks are left out
    mine = tmp_path / "mine.toml"
    shutil.copy(scn.resolve("fault_sleeve_stuck"), mine)
    out2 = tmp_path / "run2"
    assert main(["run", "--scenario", str(mine), "--transport", "virtual", "--quiet", "--out", str(out2)]) == 0
    mine.write_text(mine.read_text().replace("t_start_s = 1.0", "t_start_s = 1.5"))
    assert main(["report", str(out2)]) == 0
    rebuilt = json.loads((out2 / "report.json").read_text())
    assert not any(c["shift"] in ("fault", "run") for c in rebuilt["targets"])
