"""The XCP frames on the bus: ids outside the DBC and the diagnostic range, reserved by the
contract, and the bus load with DAQ running."""
import cantools

from dbc import DBC_PATH, contract, xcp
from tcu.xcp import slave as xs
from tools.busload import bus_load, frame_bits, main


def test_xcp_ids_are_free_of_the_dbc_and_of_diagnostics():
    db = cantools.database.load_file(str(DBC_PATH))
    ids = {m.frame_id for m in db.messages}
    assert not ids & set(xcp.CAN_IDS)
    assert all(i > max(ids) for i in xcp.CAN_IDS)            # lower priority than every control frame
    diagnostic = {0x7DF, *range(0x7E0, 0x7F0)}               # OBD/UDS (ISO 15765-4), UDS 0x7E1/0x7E9
    assert not diagnostic & set(xcp.CAN_IDS)
    assert contract.problems(db) == []


def test_contract_refuses_a_message_on_an_xcp_id(tmp_path):
    text = DBC_PATH.read_text()
    text += f'\nBO_ {xcp.CRO_ID} Clash: 8 PLANT\n SG_ X : 0|8@1+ (1,0) [0|255] "" TCU\n'
    f = tmp_path / "clash.dbc"
    f.write_text(text)
    db = cantools.database.load_file(str(f))
    found = contract.problems(db)
    assert found == [f"Clash frame id {xcp.CRO_ID:#05x} is reserved for XCP (dbc/xcp.py)"]


def test_bus_load_with_the_20_signal_daq_and_at_the_slaves_limit():
    _, base = bus_load()
    _, with_daq = bus_load(xcp_daq_frames=9)                 # 20 signals: 9 ODTs (tools/xcp_demo.py)
    assert abs((with_daq - base) - 100 * 9 * frame_bits(8) * 100 / 500_000) < 1e-9   # 100 events/s
    assert with_daq <= 50.0
    _, at_limit = bus_load(xcp_daq_frames=xs.MAX_ODT_TOTAL)  # whatever a master configures
    assert at_limit <= 50.0
    assert main(["--xcp-daq", "9", "--limit", "50"]) == 0
