"""The calibration image: layout from the schema, checked writes, TOML round trip."""
import struct

import pytest

from tcu import calibration as tcal
from tcu.xcp import image
from tcu.xcp.image import CalImage, ImageError


@pytest.fixture
def img():
    return CalImage(tcal.load_calibration())


def _param(img, key):
    return next(p for p in img.params if p.key == key)


def test_every_schema_key_has_one_slot_without_overlap(img):
    keys = [f"{s}.{k}" if s else k for s, t in tcal.SCHEMA.items() for k in t]
    assert [p.key for p in img.params] == keys
    end = 0
    for p in img.params:
        assert p.offset == end and p.offset % 4 == 0
        end = p.offset + p.size
    assert img.size == end == len(img.reference)


def test_reference_page_holds_the_calibration_values(img):
    cal = img.reference_cal
    p = _param(img, "schedule.upshift_rpm")
    vals = struct.unpack_from("<5f", img.reference, p.offset)
    assert vals == pytest.approx(cal.schedule.upshift_rpm)
    p = _param(img, "clutch.lock_cycles")
    assert struct.unpack_from("<i", img.reference, p.offset)[0] == cal.clutch.lock_cycles
    p = _param(img, "strategy")
    assert img.reference[p.offset] == p.choices.index(cal.strategy)
    p = _param(img, "sync.reference_ramp")
    assert img.reference[p.offset] == int(cal.sync.reference_ramp)


def test_untouched_image_is_the_exact_calibration(img):
    # float32 on the page, but the values in effect stay the file's float64 ones
    assert img.calibration(image.WORKING_PAGE) is img.reference_cal
    p = _param(img, "acl.T_cap")
    c = img.write(p.address, img.reference[p.offset:p.offset + 4])     # same bytes again
    assert c == img.reference_cal


def test_write_in_limits_changes_only_that_key(img):
    p = _param(img, "schedule.upshift_rpm")
    c = img.write(p.address + 16, struct.pack("<f", 3200.0))
    assert c.schedule.upshift_rpm == (1700.0, 2500.0, 2900.0, 3300.0, 3200.0)
    ref = tcal.load_calibration()
    assert c.sync == ref.sync and c.schedule.downshift_rpm == ref.schedule.downshift_rpm
    assert img.calibration(image.REFERENCE_PAGE) == ref
    assert img.writes == 1


@pytest.mark.parametrize("key,raw,why", [
    ("schedule.upshift_rpm", struct.pack("<f", 9000.0), "above the maximum 8000"),
    ("schedule.upshift_rpm", struct.pack("<f", 900.0), "must be below schedule.upshift_rpm"),  # cross check
    ("acl.T_cap", struct.pack("<f", float("nan")), "finite"),
    ("clutch.lock_cycles", struct.pack("<i", 0), "below the minimum 1"),
    ("strategy", bytes((3, 0, 0, 0)), "not one of 0..2"),
    ("sync.reference_ramp", bytes((2, 0, 0, 0)), "not a bool"),
    ("motoring.enable", bytes((1, 1, 0, 0)), "must stay 0"),
])
def test_write_outside_limits_is_refused_and_changes_nothing(img, key, raw, why):
    before = bytes(img.working)
    with pytest.raises(ImageError) as e:
        img.write(_param(img, key).address, raw)
    assert why in str(e.value)
    assert bytes(img.working) == before and img.working_cal is img.reference_cal
    assert img.writes == 0 and img.refused == 1


def test_write_outside_the_segment_is_refused(img):
    with pytest.raises(ImageError):
        img.write(image.CAL_BASE + img.size - 2, b"\0\0\0\0")
    with pytest.raises(ImageError):
        img.write(image.CAL_BASE - 1, b"\0")


def test_written_float_is_the_shortest_decimal_of_its_float32(img):
    p = _param(img, "sync.kp")
    c = img.write(p.address, struct.pack("<f", 0.35))
    assert c.sync.kp == 0.35                      # not 0.3499999940395355


def test_working_page_saved_as_toml_loads_back_equal(img, tmp_path):
    p = _param(img, "schedule.upshift_rpm")
    img.write(p.address + 16, struct.pack("<f", 3100.0))
    img.write(_param(img, "strategy").address, bytes((1, 0, 0, 0)))
    f = tmp_path / "cal.toml"
    f.write_text(img.to_toml())
    back = tcal.load_calibration(f)
    assert back == img.working_cal
    assert back.strategy == "amt" and back.schedule.upshift_rpm[4] == 3100.0


def test_shipped_calibration_round_trips_through_toml(tmp_path):
    cal = tcal.load_calibration()
    f = tmp_path / "c.toml"
    f.write_text(image.to_toml(cal))
    assert tcal.load_calibration(f) == cal


def test_the_runner_takes_the_saved_toml(img, tmp_path):
    from hil import runner
    f = tmp_path / "cal.toml"
    f.write_text(img.to_toml())
    runner.validate_inputs(runner.RunOptions(calibration=str(f)))      # raises RunError if refused
