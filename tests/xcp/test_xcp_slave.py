"""The slave's commands, byte for byte, without a bus."""
import struct

import pytest

from tcu import calibration as tcal
from tcu.types import TcuInputs, TcuOutputs, TcuState
from tcu.xcp import measure, slave as xs
from tcu.xcp.image import CAL_BASE, REFERENCE_PAGE, WORKING_PAGE

from xcp_helpers import Raw, new_slave


@pytest.fixture
def m():
    return Raw(new_slave())


def _addr(s, key):
    return next(p for p in s.image.params if p.key == key).address


def test_silent_until_connect_then_connect_response(m):
    assert m.cmd(xs.GET_STATUS) == [] and m.cmd(xs.DOWNLOAD, 1, 0) == []
    r = m.connect()
    assert r == bytes((0xFF, xs.RES_CALPAG | xs.RES_DAQ, 0xC0, 8, 8, 0, 1, 1))
    st = m.ok(xs.GET_STATUS)
    assert st[2] == xs.RES_CALPAG              # calibration locked, DAQ free


def test_synch_unknown_and_short_commands(m):
    m.connect()
    assert m.err(xs.SYNCH) == xs.ERR_CMD_SYNCH
    assert m.err(0x01) == xs.ERR_CMD_UNKNOWN
    assert m.err(xs.SET_MTA, 0, 0) == xs.ERR_CMD_SYNTAX
    assert m.err(xs.DOWNLOAD, 4, 1, 2) == xs.ERR_CMD_SYNTAX


def test_comm_mode_info_and_get_id(m):
    m.connect()
    assert len(m.ok(xs.GET_COMM_MODE_INFO)) == 8
    r = m.ok(xs.GET_ID, 1)
    n = struct.unpack_from("<I", r, 4)[0]
    assert m.upload(xs.ID_BASE, n) == b"aclamt_tcu"


def test_every_write_refused_while_locked(m):
    m.connect()
    s = m.s
    a = _addr(s, "schedule.upshift_rpm")
    assert m.download(a, struct.pack("<f", 3200.0))[1] == xs.ERR_ACCESS_LOCKED
    assert m.err(xs.SET_CAL_PAGE, 0x03, 0, REFERENCE_PAGE) == xs.ERR_ACCESS_LOCKED
    assert m.err(xs.COPY_CAL_PAGE, 0, 1, 0, 0) == xs.ERR_ACCESS_LOCKED
    assert s.image.writes == 0 and bytes(s.image.working) == s.image.reference
    assert s.ecu_calibration() is s.image.reference_cal


def test_unlock_then_download_takes_effect_on_the_ecu_page(m):
    m.connect()
    s = m.s
    assert m.unlock()[1] == 0                  # nothing locked any more
    a = _addr(s, "schedule.upshift_rpm") + 16
    assert m.download(a, struct.pack("<f", 3000.0))[0] == 0xFF
    assert s.ecu_calibration().schedule.upshift_rpm[4] == 3000.0
    assert struct.unpack("<f", m.upload(a, 4))[0] == 3000.0
    # out of the schema's limits: refused with ERR_OUT_OF_RANGE, nothing written
    assert m.download(a, struct.pack("<f", 9999.0))[1] == xs.ERR_OUT_OF_RANGE
    assert s.ecu_calibration().schedule.upshift_rpm[4] == 3000.0
    # the ECU back on the reference page: the controller gets the file's calibration
    m.ok(xs.SET_CAL_PAGE, 0x01, 0, REFERENCE_PAGE)
    assert m.ok(xs.GET_CAL_PAGE, 0x01, 0)[3] == REFERENCE_PAGE
    assert s.ecu_calibration() == tcal.load_calibration()
    # XCP access on the reference page: read-only
    m.ok(xs.SET_CAL_PAGE, 0x02, 0, REFERENCE_PAGE)
    assert m.download(a, struct.pack("<f", 3100.0))[1] == xs.ERR_WRITE_PROTECTED
    assert struct.unpack("<f", m.upload(a, 4))[0] == 3500.0
    m.ok(xs.SET_CAL_PAGE, 0x83, 0, WORKING_PAGE)
    m.ok(xs.COPY_CAL_PAGE, 0, 1, 0, 0)         # reference -> working
    assert s.ecu_calibration() == tcal.load_calibration()
    assert m.err(xs.SET_CAL_PAGE, 0x01, 0, 7) == xs.ERR_PAGE_NOT_VALID
    assert m.err(xs.SET_CAL_PAGE, 0x01, 3, 0) == xs.ERR_SEGMENT_NOT_VALID
    assert m.err(xs.GET_CAL_PAGE, 0x03, 0) == xs.ERR_MODE_NOT_VALID


def test_wrong_key_disconnects_and_stays_locked(m):
    m.connect()
    r = m.ok(xs.GET_SEED, 0, xs.RES_CALPAG)
    assert r[1] == 4
    assert m.err(xs.UNLOCK, 4, 1, 2, 3, 4) == xs.ERR_ACCESS_LOCKED
    assert m.cmd(xs.GET_STATUS) == []          # disconnected
    m.connect()
    assert m.ok(xs.GET_STATUS)[2] == xs.RES_CALPAG
    assert m.err(xs.UNLOCK, 4, 1, 2, 3, 4) == xs.ERR_SEQUENCE   # no seed asked
    assert m.ok(xs.GET_SEED, 0, xs.RES_DAQ)[1] == 0             # DAQ is not protected


def test_upload_in_slave_block_mode_and_short_upload(m):
    m.connect()
    s = m.s
    data = m.upload(CAL_BASE, 40)
    assert data == s.image.reference[:40]
    assert len(m.cmd(xs.UPLOAD, 40)) == 6      # 40 bytes, 7 a packet
    r = m.ok(xs.SHORT_UPLOAD, 4, 0, 0, *struct.pack("<I", CAL_BASE + 4))
    assert r[1:] == s.image.reference[4:8]
    assert m.err(xs.SHORT_UPLOAD, 8, 0, 0, *struct.pack("<I", CAL_BASE)) == xs.ERR_OUT_OF_RANGE
    assert m.err(xs.SHORT_UPLOAD, 4, 0, 0, *struct.pack("<I", 0x500)) == xs.ERR_ACCESS_DENIED
    assert m.err(xs.SHORT_UPLOAD, 4, 0, 1, *struct.pack("<I", CAL_BASE)) == xs.ERR_OUT_OF_RANGE


def test_measurements_read_the_last_cycle(m):
    m.connect()
    s = m.s
    s.on_event(1.23, TcuInputs(omega_e=314.0), TcuOutputs(phase=5, current_gear=2), TcuState(cycle=123))
    v = measure.BY_NAME
    assert struct.unpack("<f", m.upload(v["in.omega_e"].address, 4))[0] == pytest.approx(314.0)
    assert m.upload(v["out.phase"].address, 1) == bytes((5,))
    assert struct.unpack("<i", m.upload(v["state.cycle"].address, 4))[0] == 123
    assert m.download(v["in.omega_e"].address, b"\0\0\0\0")[1] == xs.ERR_ACCESS_LOCKED
    m.unlock()
    assert m.download(v["in.omega_e"].address, b"\0\0\0\0")[1] == xs.ERR_WRITE_PROTECTED


def test_daq_lists_packets_pids_and_timestamps(m):
    m.connect()
    v = measure.BY_NAME
    lists = [[[(v["out.phase"].address, 1), (v["out.current_gear"].address, 1)],
              [(v["in.omega_e"].address, 4), (v["out.fault_code"].address, 1)]],
             [[(v["out.limp"].address, 1)], [(v["state.cycle"].address, 4)]]]
    pids = m.daq(lists)
    assert pids == [0, 2]
    assert m.ok(xs.GET_STATUS)[1] & 0x40       # DAQ running
    pk = m.s.on_event(0.5, TcuInputs(omega_e=100.0), TcuOutputs(phase=7, current_gear=3, fault_code=9),
                      TcuState(cycle=50))
    assert [p[0] for p in pk] == [0, 1, 2, 3]
    assert struct.unpack_from("<I", pk[0], 1)[0] == 500_000      # 0.5 s in us
    assert pk[0][5:] == bytes((7, 3))
    assert struct.unpack_from("<f", pk[1], 1)[0] == 100.0 and pk[1][5] == 9
    assert struct.unpack_from("<I", pk[2], 1)[0] == 500_000 and pk[2][5] == 0
    assert struct.unpack_from("<i", pk[3], 1)[0] == 50
    assert all(len(p) <= 8 for p in pk)
    ts = m.ok(xs.GET_DAQ_CLOCK)
    assert struct.unpack_from("<I", ts, 4)[0] == 500_000
    m.ok(xs.START_STOP_SYNCH, 0)
    assert m.s.on_event(0.51, None, None, None) == []


def test_daq_processor_and_resolution_info(m):
    m.connect()
    p = m.ok(xs.GET_DAQ_PROCESSOR_INFO)
    assert p[1] & 0x01 and p[1] & 0x10            # dynamic, timestamps
    assert struct.unpack_from("<H", p, 2)[0] == xs.MAX_DAQ and struct.unpack_from("<H", p, 4)[0] == 1
    r = m.ok(xs.GET_DAQ_RESOLUTION_INFO)
    assert r[2] == 7 and r[5] == 0x3C and struct.unpack_from("<H", r, 6)[0] == 1
    e = m.ok(xs.GET_DAQ_EVENT_INFO, 0, 0, 0)
    assert (e[4], e[5]) == (10, 6)                 # 10 x 1 ms
    assert m.upload(xs.ID_BASE, e[3]) == b"10ms"


def test_daq_sequence_and_limits(m):
    m.connect()
    v = measure.BY_NAME["in.omega_e"].address
    assert m.err(xs.ALLOC_ODT, 0, 0, 0, 1) == xs.ERR_SEQUENCE          # no ALLOC_DAQ yet
    m.ok(xs.FREE_DAQ)
    assert m.err(xs.ALLOC_DAQ, 0, xs.MAX_DAQ + 1, 0) == xs.ERR_MEMORY_OVERFLOW
    m.ok(xs.ALLOC_DAQ, 0, 2, 0)
    assert m.err(xs.ALLOC_ODT, 0, 5, 0, 1) == xs.ERR_OUT_OF_RANGE
    assert m.err(xs.ALLOC_ODT, 0, 0, 0, xs.MAX_ODT_TOTAL + 1) == xs.ERR_MEMORY_OVERFLOW
    m.ok(xs.ALLOC_ODT, 0, 0, 0, 2)
    assert m.err(xs.ALLOC_DAQ, 0, 1, 0) == xs.ERR_SEQUENCE
    assert m.err(xs.ALLOC_ODT_ENTRY, 0, 0, 0, 0, 8) == xs.ERR_MEMORY_OVERFLOW
    m.ok(xs.ALLOC_ODT_ENTRY, 0, 0, 0, 0, 2)
    m.ok(xs.ALLOC_ODT_ENTRY, 0, 0, 0, 1, 1)
    assert m.err(xs.WRITE_DAQ, 0xFF, 4, 0, *struct.pack("<I", v)) == xs.ERR_SEQUENCE   # no pointer
    m.ok(xs.SET_DAQ_PTR, 0, 0, 0, 0, 0)
    assert m.err(xs.WRITE_DAQ, 0xFF, 4, 0, *struct.pack("<I", 0x100)) == xs.ERR_OUT_OF_RANGE
    assert m.err(xs.WRITE_DAQ, 3, 1, 0, *struct.pack("<I", v)) == xs.ERR_OUT_OF_RANGE     # bit entry
    m.ok(xs.WRITE_DAQ, 0xFF, 4, 0, *struct.pack("<I", v))
    assert m.err(xs.WRITE_DAQ, 0xFF, 4, 0, *struct.pack("<I", v)) == xs.ERR_DAQ_CONFIG    # 8 bytes > 7
    m.ok(xs.WRITE_DAQ, 0xFF, 2, 0, *struct.pack("<I", v))
    assert m.err(xs.WRITE_DAQ, 0xFF, 1, 0, *struct.pack("<I", v)) == xs.ERR_OUT_OF_RANGE  # past the ODT
    # the first ODT holds 6 bytes: with the 4-byte timestamp it no longer fits one frame
    m.ok(xs.SET_DAQ_LIST_MODE, xs.MODE_TIMESTAMP, 0, 0, 0, 0, 1, 0)
    assert m.err(xs.START_STOP_DAQ_LIST, 1, 0, 0) == xs.ERR_DAQ_CONFIG
    assert m.err(xs.SET_DAQ_LIST_MODE, 0x02, 0, 0, 0, 0, 1, 0) == xs.ERR_MODE_NOT_VALID  # STIM
    assert m.err(xs.SET_DAQ_LIST_MODE, 0, 0, 0, 1, 0, 1, 0) == xs.ERR_OUT_OF_RANGE       # event 1
    m.ok(xs.SET_DAQ_LIST_MODE, 0, 0, 0, 0, 0, 1, 0)
    assert m.err(xs.START_STOP_DAQ_LIST, 1, 0, 0) == xs.ERR_DAQ_CONFIG    # ODT 1's entry not written
    m.ok(xs.SET_DAQ_PTR, 0, 0, 0, 1, 0)
    m.ok(xs.WRITE_DAQ, 0xFF, 1, 0, *struct.pack("<I", v))
    assert m.ok(xs.START_STOP_DAQ_LIST, 1, 0, 0)[1] == 0
    assert m.err(xs.ALLOC_DAQ, 0, 1, 0) == xs.ERR_DAQ_ACTIVE
    assert m.err(xs.SET_DAQ_PTR, 0, 0, 0, 0, 0) == xs.ERR_DAQ_ACTIVE
    assert len(m.s.on_event(0.01, None, None, None)) == 2
    m.ok(xs.DISCONNECT)
    assert not m.s.daq_running and m.s.on_event(0.02, None, None, None) == []
