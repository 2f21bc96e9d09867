"""Vehicle files: defaults, user files, refusal of unknown / missing / non-physical keys."""
import re

import pytest

from plant import analysis as an
from plant.model import Plant
from plant.params import DEFAULT_VEHICLE_PATH, VehicleFileError, load_vehicle, with_overrides

REF_TEXT = DEFAULT_VEHICLE_PATH.read_text()


def test_reference_sedan_is_default():
    v = load_vehicle()
    assert v.driveline.J_e == 0.2 and v.driveline.J_p == 0.0065
    assert v.tau == (3.80, 2.06, 1.36, 1.03, 0.79) and v.tau_V == 0.79
    assert v.driveline.tau_f == 3.9 and v.vehicle.wheel_radius_m == 0.30
    assert v.vehicle.mass_kg == 1400.0 and v.vehicle.J_wheels == pytest.approx(3.6)
    assert v.T_e_max == pytest.approx(255.0)
    assert v.acl.mu_kinetic == pytest.approx(0.12)
    assert v.clutch.T_max_Nm == pytest.approx(1.5 * v.T_e_max, rel=0.05)
    assert v.acl.T_max_Nm == 300.0
    assert v.synchroniser.x_blocker_mm == 3.0 and v.synchroniser.x_engaged_mm == 8.0


def _write(tmp_path, text):
    f = tmp_path / "veh.toml"
    f.write_text(text)
    return f


def test_user_file_with_other_numbers(tmp_path):
    text = REF_TEXT.replace("mass_kg = 1400.0", "mass_kg = 1800.0").replace("J_e = 0.200", "J_e = 0.150")
    v = load_vehicle(_write(tmp_path, text))
    assert v.vehicle.mass_kg == 1800.0 and v.driveline.J_e == 0.15
    p = Plant(v, gear=2, v0=10.0)
    p.driver.pedal = 0.4
    p.advance(500)
    assert p.v_veh > 10.0
    assert an.inertia_ratio(v) == pytest.approx((0.15 + 0.0065) / 0.0065)


@pytest.mark.parametrize("old,new,key,reason", [
    ("mass_kg = 1400.0", "mass_kg = 1400.0\nmas_kg = 3.0", "vehicle.mas_kg", "unknown"),
    ("J_p = 0.0065 ", "", "driveline.J_p", "missing"),
    ("J_e = 0.200", "J_e = -0.2", "driveline.J_e", "non-physical"),
    ("tau = [3.80, 2.06, 1.36, 1.03, 0.79]", "tau = [3.80, 1.36, 2.06, 1.03, 0.79]", "driveline.tau", "order"),
    ("x_engaged_mm = 8.0", "x_engaged_mm = 2.0", "synchroniser.x_blocker_mm", "order"),
    ("mu_static = 0.13", "mu_static = 0.10", "acl.mu_static", "non-physical"),
    ("compliance = true", "compliance = 1", "driveline.compliance", "true or false"),
    ("mass_kg = 1400.0", 'mass_kg = "heavy"', "vehicle.mass_kg", "number"),
    ("[thermal]", "[thermals]\nx = 1\n[thermal]", "thermals", "unknown section"),
])
def test_refused_with_key_named(tmp_path, old, new, key, reason):
    assert old in REF_TEXT
    with pytest.raises(VehicleFileError) as exc:
        load_vehicle(_write(tmp_path, REF_TEXT.replace(old, new, 1)))
    assert isinstance(exc.value, ValueError)
    assert exc.value.key == key
    assert str(exc.value).startswith(key + ":")
    assert reason in str(exc.value)


def test_motoring_must_be_negative_and_lengths_match(tmp_path):
    bad = re.sub(r"motoring_Nm  = \[-12.0,", "motoring_Nm  = [12.0,", REF_TEXT)
    with pytest.raises(VehicleFileError, match="engine.motoring_Nm"):
        load_vehicle(_write(tmp_path, bad))
    bad = REF_TEXT.replace("pedal_fraction = [0.0, 0.02,", "pedal_fraction = [0.02,")
    with pytest.raises(VehicleFileError, match="engine.pedal_fraction"):
        load_vehicle(_write(tmp_path, bad))


def test_unreadable_files(tmp_path):
    with pytest.raises(VehicleFileError, match="no such vehicle file"):
        load_vehicle(tmp_path / "nope.toml")
    with pytest.raises(VehicleFileError, match="not valid TOML"):
        load_vehicle(_write(tmp_path, "[vehicle\nmass"))


def test_overrides_are_validated():
    v = load_vehicle()
    assert with_overrides(v, {"vehicle.mass_kg": 1500.0}).vehicle.mass_kg == 1500.0
    with pytest.raises(VehicleFileError, match="driveline.J_p"):
        with_overrides(v, {"driveline.J_p": 0.0})
    with pytest.raises(VehicleFileError, match="driveline.J_x"):
        with_overrides(v, {"driveline.J_x": 1.0})
