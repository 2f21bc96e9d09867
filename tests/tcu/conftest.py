"""tests/tcu: the TCU core on its own (no bus, no plant)."""
import pytest

from tcu.calibration import load_calibration


@pytest.fixture(scope="session")
def cal():
    return load_calibration()


@pytest.fixture(scope="session")
def cal_amt():
    return load_calibration(overrides={"strategy": "amt"})


@pytest.fixture(scope="session")
def cal_mt():
    return load_calibration(overrides={"strategy": "mt"})
