"""Scenario files: every shipped one loads; a bad one is refused with the key and the reason."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, strategies as st

from plant import scenario as scn

REQUIRED = {"full_acceleration", "full_acceleration_amt", "full_acceleration_mt", "kickdown",
            "tip_out", "brake_to_stop", "grade_launch", "cruise", "one_upshift", "part_load"}


def test_shipped_scenarios_load():
    names = set(scn.list_scenarios())
    assert REQUIRED <= names
    for n in names:
        s = scn.load(n)
        assert s.name == n
        assert s.duration_s > 0
        assert 0.0 <= s.pedal(0.0) <= 1.0


def test_full_acceleration_is_fig8():
    s = scn.load(None)
    assert s.name == "full_acceleration" and s.strategy == "acl"
    assert s.gear0 == 1 and s.speed0_kph == 0.0
    assert s.pedal(s.duration_s) == 1.0
    assert scn.load("full_acceleration_amt").strategy == "amt"
    assert scn.load("full_acceleration_mt").strategy == "mt"


def test_one_upshift_is_short():
    assert scn.load("one_upshift").duration_s <= 6.0


def test_grade_launch_is_ten_percent():
    s = scn.load("grade_launch")
    assert math.isclose(math.tan(s.grade_rad(5.0)), 0.10)


def test_user_file_by_path(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text('name = "mine"\nduration_s = 3\n[initial]\nspeed_kph = 50\ngear = 3\n'
                 '[driver]\npedal_pct = [[0, 10], [1, 10], [1, 80]]\n')
    s = scn.load(str(p))
    assert (s.gear0, s.speed0_kph) == (3, 50.0)
    assert s.pedal_pct(0.5) == 10.0 and s.pedal_pct(1.0) == 80.0   # a step: the later value


@pytest.mark.parametrize("text,key,reason", [
    ('duration_s = 3\n', "name", "required"),
    ('name = "x"\n', "duration_s", "required"),
    ('name = "x"\nduration_s = 3\npedal = 1\n', "pedal", "unknown key"),
    ('name = "x"\nduration_s = 3\n[driver]\npedal_pct = [[0, 0], [2, 150]]\n',
     "driver.pedal_pct[1] value", "above the maximum 100"),
    ('name = "x"\nduration_s = 3\n[driver]\nbrake_bar = [[2, 0], [1, 5]]\n',
     "driver.brake_bar[1]", "must not decrease"),
    ('name = "x"\nduration_s = 3\n[initial]\ngear = 7\n', "initial.gear", "not a gear"),
    ('name = "x"\nduration_s = 3\nstrategy = "cvt"\n', "strategy", "not one of"),
    ('name = "x"\nduration_s = 3\n[[faults]]\nkind = "drop"\nmessage = "TCU_Status"\nt_start_s = 1\n',
     "faults[0].message", "not a message the plant sends"),
    ('name = "x"\nduration_s = 3\n[[faults]]\nkind = "plant"\nt_start_s = 1\n',
     "faults[0].name", "required"),
    ('name = "x"\nduration_s = "long"\n', "duration_s", "must be a number"),
    ('name = "x"\nduration_s = 3\n[driver\n', "<file>", "not valid TOML"),
])
def test_bad_file_refused_with_key_and_reason(tmp_path, text, key, reason):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(scn.ScenarioError) as ei:
        scn.load(str(p))
    assert ei.value.key == key
    assert reason in ei.value.reason
    assert f"key '{key}'" in str(ei.value)


def test_unknown_name_and_missing_path():
    with pytest.raises(scn.ScenarioError, match="no shipped scenario"):
        scn.load("no_such_scenario")
    with pytest.raises(scn.ScenarioError, match="no such file"):
        scn.load("/nonexistent/x.toml")


@given(st.lists(st.tuples(st.floats(0, 100), st.floats(0, 100)), min_size=1, max_size=8),
       st.floats(-10, 200))
def test_profile_stays_within_its_breakpoints(points, t):
    points = sorted(points, key=lambda p: p[0])
    prof = scn.Profile(tuple(p[0] for p in points), tuple(p[1] for p in points))
    v = prof(t)
    vals = [p[1] for p in points]
    assert min(vals) - 1e-9 <= v <= max(vals) + 1e-9


def test_a_mistyped_name_or_key_names_the_near_one():
    with pytest.raises(scn.ScenarioError, match=r"did you mean 'kickdown'\? have: brake_to_stop, "):
        scn.load("kikdown")
    with pytest.raises(scn.ScenarioError) as e:
        scn.from_dict({"name": "x", "duration_s": 3, "drivr": {}})
    assert "unknown key (did you mean 'driver'? allowed: " in str(e.value)
    with pytest.raises(scn.ScenarioError, match=r"'GBX_Speed' is not a message the plant sends \(did you mean 'GBX_Speeds'\?"):
        scn.from_dict({"name": "x", "duration_s": 3,
                       "faults": [{"kind": "drop", "message": "GBX_Speed", "t_start_s": 1.0}]})
    with pytest.raises(scn.ScenarioError) as e:
        scn.load("zzzz")
    assert "did you mean" not in str(e.value) and "have: brake_to_stop" in str(e.value)
