"""Calibration: one TOML, validated at load with an error naming the bad key."""
from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

from tcu import calibration as tc
from tcu.calibration import CalibrationError, load_calibration, validate, with_strategy

TCU = Path(tc.__file__).parent


def raw():
    with open(tc.DEFAULT_PATH, "rb") as f:
        return tomllib.load(f)


def test_default_file_loads_with_strategy_acl():
    cal = load_calibration()
    assert cal.strategy == "acl" and cal.strategy_id == 0
    assert cal.vehicle.gear_ratios == (3.80, 2.06, 1.36, 1.03, 0.79)
    assert cal.vehicle.final_ratio == 3.9 and cal.J_star == pytest.approx(0.2065)
    assert cal.schedule.upshift_rpm[-1] == 3500.0        # full load, section 6


@pytest.mark.parametrize("name, sid", [("amt", 1), ("mt", 2), ("acl", 0)])
def test_strategy_override(name, sid):
    cal = load_calibration(overrides={"strategy": name})
    assert cal.strategy == name and cal.strategy_id == sid
    assert with_strategy(load_calibration(), name).strategy_id == sid


def test_dotted_and_nested_overrides():
    assert load_calibration(overrides={"sync.kp": 2.5}).sync.kp == 2.5
    assert load_calibration(overrides={"sync": {"ki": 7.0}}).sync.ki == 7.0


@pytest.mark.parametrize("overrides, key, words", [
    ({"strategy": "dct"}, "strategy", "one of"),
    ({"sync.kp": -1.0}, "sync.kp", "below the minimum"),
    ({"sync.kp": "fast"}, "sync.kp", "number"),
    ({"sync.cycles": 2.5}, "sync.cycles", "integer"),
    ({"motoring.enable": 1}, "motoring.enable", "true or false"),
    ({"sync.bogus": 1.0}, "sync.bogus", "unknown key"),
    ({"vehicle.gear_ratios": [3.8, 2.06, 1.36, 1.03]}, "vehicle.gear_ratios", "5 entries"),
    ({"vehicle.gear_ratios": [3.8, 2.06, 2.5, 1.03, 0.79]}, "vehicle.gear_ratios", "decreasing"),
    ({"schedule.downshift_rpm": [1000.0, 1100.0, 3000.0, 1500.0, 1600.0]}, "schedule.downshift_rpm[2]", "below"),
    ({"upshift.T_acl_max": 350.0}, "upshift.T_acl_max", "acl.T_cap"),
    ({"sync.dw_rpm": 40.0}, "sync.dw_rpm", "engage_dw_max_rpm"),
    ({"sleeve.blocker_mm": 0.8}, "sleeve.blocker_mm", "between"),
])
def test_bad_values_are_refused_naming_the_key(overrides, key, words):
    with pytest.raises(CalibrationError) as e:
        load_calibration(overrides=overrides)
    assert e.value.key == key and words in e.value.reason and key in str(e.value)
    assert isinstance(e.value, ValueError)


def test_missing_key_and_section_are_named():
    r = raw()
    del r["sync"]["kd"]
    with pytest.raises(CalibrationError, match="sync.kd.*missing"):
        validate(r)
    r = raw()
    del r["amt"]
    with pytest.raises(CalibrationError, match="'amt'.*missing section"):
        validate(r)
    r = raw()
    r["extra"] = 1
    with pytest.raises(CalibrationError, match="'extra'.*unknown"):
        validate(r)


def test_unreadable_or_broken_file(tmp_path):
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("strategy = \n")
    with pytest.raises(CalibrationError, match="not valid TOML"):
        load_calibration(bad)


def test_every_schema_key_is_in_the_shipped_file():
    r = raw()
    for sec, keys in tc.SCHEMA.items():
        table = r if sec == "" else r[sec]
        assert set(keys) <= set(table), f"[{sec}] lacks {set(keys) - set(table)}"


# numbers the controller may contain: indices, gear and rail numbers, unit conversions
ALLOWED = {0, 1, 2, 3, 4, 5, 12, 15, 30, 34, 256, 0.0, 0.5, 1.0, 30.0, 1.0e-3, 1.0e9, -1}   # 0.5: ZV shaper halves


@pytest.mark.parametrize("module", ["core.py", "schedule.py", "supervision.py", "invariants.py"])
def test_controller_has_no_calibration_literals(module):
    tree = ast.parse((TCU / module).read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) \
                and not isinstance(node.value, bool) and node.value not in ALLOWED:
            found.append((node.lineno, node.value))
    assert not found, f"numeric literals in tcu/{module}: {found}"
