"""Vehicle file and calibration agree (hil.agreement): a calibration written for another
car is refused at start in one line naming the key, a derived one (hil calibrate) runs."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from hil import agreement
from hil.__main__ import main as hil_main
from plant import params
from tcu import calibration

ROOT = Path(__file__).resolve().parents[2]
SEDAN = params.DEFAULT_VEHICLE_PATH.read_text()


def _car(tmp_path: Path, name: str, *subs: tuple[str, str]) -> Path:
    text = SEDAN
    for old, new in subs:
        assert old in text
        text = text.replace(old, new, 1)
    p = tmp_path / name
    p.write_text(text)
    return p


T330 = ("250.0,  253.0,  255.0,", "250.0,  253.0,  330.0,")       # 330 Nm at 3000 rpm
TAU2 = ("tau = [3.80, 2.06,", "tau = [3.80, 2.20,")


def _lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


def test_shipped_files_agree():
    assert agreement.check(params.load_vehicle(), calibration.load_calibration()) == []


def test_every_coupled_key_exists_on_both_sides():
    for c in agreement.COUPLED:
        sec, _, key = c.cal_key.partition(".")
        assert key in calibration.SCHEMA[sec], c.cal_key
        names = re.findall(r"[a-z_]+\.[A-Za-z_0-9]+", c.vehicle_key)
        assert names, c.vehicle_key
        for n in names:
            vs, _, vk = n.partition(".")
            assert vk in params.SCHEMA[vs], n
        assert c.relation in ("eq", "le", "ge")


def test_a_330_nm_car_with_the_shipped_calibration_is_refused_in_one_line(tmp_path, capsys):
    car = _car(tmp_path, "heavy.toml", T330)
    out = tmp_path / "run"
    code = hil_main(["run", "--vehicle", str(car), "--transport", "virtual", "--scenario", "one_upshift",
                     "--out", str(out)])
    o, e = capsys.readouterr()
    lines = _lines(o + e)
    assert code == 1 and len(lines) == 1, lines
    assert "engine.T_max = 255 Nm" in lines[0] and "330" in lines[0]
    assert "gear_ratios" not in lines[0]
    assert not out.exists()                     # refused before anything is written


def test_a_ratio_mismatch_is_refused_naming_the_gear(tmp_path, capsys):
    car = _car(tmp_path, "ratio.toml", TAU2)
    code = hil_main(["run", "--vehicle", str(car), "--transport", "virtual", "--scenario", "one_upshift",
                     "--out", str(tmp_path / "run")])
    lines = _lines("".join(capsys.readouterr()))
    assert code == 1 and len(lines) == 1
    assert "vehicle.gear_ratios[1] = 2.06 != the vehicle's driveline.tau[1] = 2.2" in lines[0]
    assert "engine.T_max" not in lines[0]


def test_an_upshift_line_over_the_rev_limiter_is_refused(tmp_path):
    car = params.load_vehicle(_car(tmp_path, "lowrev.toml", ("rev_limit_rpm = 6500.0", "rev_limit_rpm = 3400.0")))
    bad = agreement.check(car, calibration.load_calibration())
    assert [m.coupling.cal_key for m in bad] == ["engine.max_rpm", "schedule.upshift_rpm"] or \
        [m.coupling.cal_key for m in bad] == ["schedule.upshift_rpm"]
    assert "schedule.upshift_rpm = 3500 rpm must be <= the vehicle's engine.rev_limit_rpm = 3400 rpm" in \
        agreement.mismatch_line(bad, "V", "C")


def test_allow_mismatch_warns_once_and_runs_on(tmp_path, capsys):
    from hil import runner
    car = _car(tmp_path, "heavy.toml", T330)
    runner.validate_inputs(runner.RunOptions(scenario="one_upshift", vehicle=str(car), allow_mismatch=True))
    lines = _lines(capsys.readouterr().out)
    assert len(lines) == 1 and lines[0].startswith("hil: warning (--allow-mismatch):") and "engine.T_max" in lines[0]


def test_the_derived_calibration_agrees_and_runs(tmp_path, capsys):
    car = _car(tmp_path, "mine.toml", T330, TAU2)
    cal = tmp_path / "sub" / "my_cal.toml"
    assert hil_main(["calibrate", "--vehicle", str(car), "--out", str(cal)]) == 0
    said = capsys.readouterr().out
    assert "vehicle.gear_ratios, engine.T_max, engine.full_load_Nm from the vehicle file" in said
    derived = calibration.load_calibration(cal)
    assert derived.engine.T_max == 330.0 and derived.vehicle.gear_ratios[1] == 2.2
    assert derived.engine.full_load_Nm[derived.engine.full_load_rpm.index(3000.0)] == 330.0
    assert agreement.check(params.load_vehicle(car), derived) == []
    # every other key is the base's: the files differ only in the header, those three lines
    # (the ratios, T_max, the full-load curve)
    # and the keys scaled to the car (hil.agreement.SCALED_KEYS): the sync PID's limits with
    # T_max, the ACL plateau's cap with T_max, the trajectories' shuffle modes with the 2nd gear's
    # (J* is the base's: kp, ki stay), the launch's engine speed with the full load's fall
    # (330 Nm only at 3000 rpm: under 97 % of it from about 3050 rpm, the launch held lower)
    base = calibration.DEFAULT_PATH.read_text().splitlines()
    new = [ln for ln in cal.read_text().splitlines() if not ln.startswith("# Derived") and
           not ln.startswith("# and the base")]
    diff = [(a, b) for a, b in zip(base, new) if a != b]
    scaled = [b.split("=")[0].strip() for a, b in diff
              if b.split("=")[0].strip() in {k.partition(".")[2] for k in agreement.SCALED_KEYS}]
    assert sorted(scaled) == ["T_acl_max", "i_limit", "out_limit", "rpm_target_max", "shuffle_hz"], diff
    assert derived.launch.rpm_target_max < calibration.load_calibration().launch.rpm_target_max
    assert len(base) == len(new) and len(diff) == 3 + len(scaled), diff
    assert hil_main(["calibrate", "--vehicle", str(car), "--calibration", str(cal), "--check"]) == 0
    out = tmp_path / "run"
    code = hil_main(["run", "--vehicle", str(car), "--calibration", str(cal), "--transport", "virtual",
                     "--scenario", "one_upshift", "--out", str(out), "--quiet"])
    assert code == 0 and (out / "report.json").is_file()


def test_calibrate_keeps_an_existing_file(tmp_path, capsys):
    cal = tmp_path / "my_cal.toml"
    cal.write_text("mine\n")
    assert hil_main(["calibrate", "--vehicle", str(params.DEFAULT_VEHICLE_PATH), "--out", str(cal)]) == 1
    assert "exists: kept" in capsys.readouterr().err
    assert cal.read_text() == "mine\n"
    assert hil_main(["calibrate", "--vehicle", str(params.DEFAULT_VEHICLE_PATH), "--out", str(cal),
                     "--force"]) == 0
    assert cal.read_text().endswith(calibration.DEFAULT_PATH.read_text())


def test_check_lists_every_coupled_key(tmp_path, capsys):
    car = _car(tmp_path, "heavy.toml", T330)
    assert hil_main(["calibrate", "--vehicle", str(car), "--check"]) == 1
    o, e = capsys.readouterr()
    rows = {ln.split()[0]: ln for ln in o.splitlines()[1:]}
    assert set(rows) == {c.cal_key for c in agreement.COUPLED}
    assert rows["engine.T_max"].endswith("DISAGREE") and rows["vehicle.J_e"].endswith("ok")


def test_a_bad_vehicle_for_calibrate_is_one_line(tmp_path, capsys):
    car = _car(tmp_path, "bad.toml", ("mass_kg = 1400.0", "mass_kg = -1.0"))
    assert hil_main(["calibrate", "--vehicle", str(car), "--out", str(tmp_path / "c.toml")]) == 1
    lines = _lines("".join(capsys.readouterr()))
    assert len(lines) == 1 and "vehicle.mass_kg" in lines[0]
    assert not (tmp_path / "c.toml").exists()


def test_the_howto_names_every_coupled_key():
    text = (ROOT / "docs" / "howto-own-car.md").read_text()
    for c in agreement.COUPLED:
        assert f"`{c.cal_key}`" in text, c.cal_key
