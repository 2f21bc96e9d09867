"""tools.diag (udsoncan over can-isotp) against the TCU's server in a running loop."""
import re

import pytest

from plant import scenario as scn
from tcu.uds import dtc as M
from tools import diag as tool

import diag_helpers as h


def _run(loop, *argv):
    lines = []
    code = tool.main(["--interface", "virtual", "--channel", loop.channel, *argv], out=lines.append)
    return code, lines


@pytest.fixture(scope="module")
def crc_loop(tmp_path_factory):
    path = tmp_path_factory.mktemp("nvm") / "nvm.json"
    with h.BackgroundLoop(scn.load("fault_crc"), nvm=path) as loop:
        yield loop


def test_dtc_names_status_bits_and_the_snapshot(crc_loop):
    # fault_crc: ECU_Engine1 frames with a wrong CRC during the 1->2 synchronisation
    crc_loop.wait_for(lambda: crc_loop.ecu.memory.record(M.dtc_number("U3001-83")).status & M.CDTC)
    code, lines = _run(crc_loop, "dtc")
    assert code == 0, lines
    text = "\n".join(lines)
    assert "U3001-83  ECU_Engine1 E2E (CRC / alive counter) wrong" in text
    assert "confirmedDTC" in text and "testFailedSinceLastClear" in text and "pendingDTC" in text
    assert "occurrence counter (failed operation cycles) 1" in text
    assert "snapshot 0x01: vehicle speed = " in text and "km/h" in text
    assert "shift phase = " in text and "current gear = " in text
    assert "gearbox oil temperature = " in text and "degC" in text


def test_read_write_and_the_access_rules(crc_loop):
    code, lines = _run(crc_loop, "read", "F190", "F195", "0100", "vehicle speed")
    assert code == 0, lines
    assert lines[0] == "F190  VIN: ACLAMT0SIMULATION"
    assert lines[1] == "F195  system supplier ECU software version: ACLAMT-TCU 0.1.0"
    assert re.fullmatch(r"0100  current gear: (N|G[1-5]) \([0-5]\)", lines[2]), lines[2]
    assert re.fullmatch(r"0102  vehicle speed: [0-9.]+ km/h", lines[3]), lines[3]
    code, lines = _run(crc_loop, "write", "F190", "WVWZZZ1JZXW000001")
    assert code == 0, lines
    code, lines = _run(crc_loop, "read", "vin")
    assert lines == ["F190  VIN: WVWZZZ1JZXW000001"]
    code, _ = _run(crc_loop, "write", "F190", "WVWZZZ1JZXW00000I")   # an I: not a VIN
    assert code == tool.EXIT_REFUSED
    code, _ = _run(crc_loop, "read", "1234")
    assert code == tool.EXIT_USAGE
    code, _ = _run(crc_loop, "session", "programming")
    assert code == tool.EXIT_REFUSED


def test_a_routine_with_response_pending_and_clear(crc_loop):
    code, lines = _run(crc_loop, "routine", "0203")
    assert code == 0, lines
    assert lines[0].startswith("routine 0203 (bus check")
    assert any(l.strip().startswith("GBX_Speeds: valid in") for l in lines)
    code, lines = _run(crc_loop, "clear")
    assert code == 0 and lines == ["cleared all DTCs"]
    code, lines = _run(crc_loop, "dtc")
    assert code == 0
    assert "U3001-83" not in "\n".join(lines)
    assert crc_loop.ecu.memory.record(M.dtc_number("U3001-83")).status == M.STATUS_AFTER_CLEAR


def test_no_tcu_is_one_line_and_exit_3():
    import uuid
    code = tool.main(["--interface", "virtual", "--channel", f"nobody-{uuid.uuid4().hex[:6]}",
                      "--timeout", "0.3", "read", "F190"], out=lambda s: None)
    assert code == tool.EXIT_BUS
