"""The slave fuzzed: random and malformed commands, wrong lengths, DAQ lists that overflow,
guessed keys. Nothing raises, nothing is written without the key, a calibration the
loader would refuse is never in effect, no packet exceeds a CAN frame, and in the closed
loop (lockstep) every TCU frame stays what it is without XCP."""
import random
import struct

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcu import calibration as tcal
from tcu.types import TcuInputs, TcuOutputs, TcuState
from tcu.xcp import measure, slave as xs
from tcu.xcp.image import CAL_BASE, to_raw

from loop import run
from xcp_helpers import Raw, new_slave

CODES = sorted(xs._MIN_LEN) + [0x00, 0x01, 0xF1, 0xF2, 0xF3, 0xEF, 0xEE, 0xED, 0xEC, 0xC0]
FUZZ = settings(max_examples=200, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])


def _addr_bytes():
    # addresses near the interesting places, and anywhere
    base = st.sampled_from([CAL_BASE, measure.MEAS_BASE, xs.ID_BASE, 0, 0xFFFFFFFC])
    return st.builds(lambda b, d: struct.pack("<I", (b + d) & 0xFFFFFFFF), base, st.integers(-8, 800))


packet = st.one_of(
    st.binary(min_size=0, max_size=8),                                           # anything
    st.builds(lambda c, rest: bytes([c]) + rest, st.sampled_from(CODES), st.binary(max_size=7)),
    st.builds(lambda c, a, b, addr: bytes([c, a, b, 0]) + addr,                 # address commands
              st.sampled_from([xs.SET_MTA, xs.SHORT_UPLOAD, xs.WRITE_DAQ]),
              st.integers(0, 255), st.integers(0, 255), _addr_bytes()),
    st.builds(lambda c, n, rest: bytes([c, n]) + rest,                          # lengths that lie
              st.sampled_from([xs.DOWNLOAD, xs.UPLOAD, xs.UNLOCK, xs.ALLOC_DAQ, xs.ALLOC_ODT,
                               xs.ALLOC_ODT_ENTRY]), st.integers(0, 255), st.binary(max_size=6)),
)


def _check_packets(pk):
    for p in pk:
        assert 1 <= len(p) <= 8, p
        if p[0] == 0xFE:
            assert len(p) == 2


@FUZZ
@given(st.lists(packet, min_size=1, max_size=60), st.booleans())
def test_random_commands_never_raise_and_never_write_while_locked(packets, connect_first):
    s = new_slave()
    raw = Raw(s)
    if connect_first:
        raw.connect()
    ref = s.image.reference
    for i, p in enumerate(packets):
        _check_packets(s.command(p))
        pk = s.on_event(i * 0.01, TcuInputs(), TcuOutputs(), TcuState())
        _check_packets(pk)
        assert len(pk) <= xs.MAX_ODT_TOTAL
        assert all(p[0] < 0xFC for p in pk)
    assert s.internal_errors == 0, s.last_internal_error
    assert s.image.writes == 0 and bytes(s.image.working) == ref
    assert s.ecu_page == 0 and s.ecu_calibration() is s.image.reference_cal


@FUZZ
@given(st.lists(st.tuples(st.integers(-4, 700), st.binary(min_size=1, max_size=6)), min_size=1, max_size=40))
def test_unlocked_random_downloads_never_put_an_invalid_calibration_in_effect(writes):
    s = new_slave()
    raw = Raw(s)
    raw.connect()
    raw.unlock()
    for off, data in writes:
        r = raw.download((CAL_BASE + off) & 0xFFFFFFFF, data)
        assert r[0] in (0xFF, 0xFE)
        if r[0] == 0xFE:
            assert r[1] in (xs.ERR_OUT_OF_RANGE, xs.ERR_ACCESS_DENIED, xs.ERR_WRITE_PROTECTED)
        cal = s.ecu_calibration()
        assert tcal.validate(to_raw(cal)) == cal          # what the loader would take, and only that
    assert s.internal_errors == 0, s.last_internal_error
    assert s.image.writes + s.image.refused <= len(writes)


@FUZZ
@given(st.lists(st.binary(min_size=0, max_size=8), min_size=1, max_size=30))
def test_guessed_keys_never_unlock(keys):
    s = new_slave()
    raw = Raw(s)
    for k in keys:
        raw.connect()
        r = raw.ok(xs.GET_SEED, 0, xs.RES_CALPAG)
        assert r[1] == 4
        resp = s.command(bytes([xs.UNLOCK, len(k)]) + k)
        assert resp[0][0] == 0xFE
        assert s.locked & xs.RES_CALPAG
    raw.connect()
    assert raw.download(CAL_BASE + 4, struct.pack("<f", 0.02))[1] == xs.ERR_ACCESS_LOCKED
    assert s.image.writes == 0


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 6), st.integers(0, 255), st.integers(0, 255)), min_size=1, max_size=40))
def test_daq_allocation_that_overflows_is_refused(ops):
    s = new_slave()
    raw = Raw(s)
    raw.connect()
    a = measure.BY_NAME["in.omega_e"].address
    for op, x, y in ops:
        cmd = [
            (xs.FREE_DAQ,),
            (xs.ALLOC_DAQ, 0, x, y),
            (xs.ALLOC_ODT, 0, x % 6, 0, y),
            (xs.ALLOC_ODT_ENTRY, 0, x % 6, 0, y % 12, x),
            (xs.SET_DAQ_PTR, 0, x % 6, 0, y % 12, x % 9),
            (xs.WRITE_DAQ, 0xFF, x % 9, 0, *struct.pack("<I", a + (y % 16))),
            (xs.START_STOP_DAQ_LIST, x % 3, y % 6, 0),
        ][op]
        _check_packets(raw.cmd(*cmd))
        raw.cmd(xs.SET_DAQ_LIST_MODE, xs.MODE_TIMESTAMP * (x & 1), y % 6, 0, 0, 0, 1, 0)
        raw.cmd(xs.START_STOP_SYNCH, 1)
        assert sum(len(lst.odts) for lst in s.daq) <= xs.MAX_ODT_TOTAL
        assert len(s.daq) <= xs.MAX_DAQ
        assert all(len(o.entries) <= xs.MAX_ODT_ENTRIES for lst in s.daq for o in lst.odts)
        pk = s.on_event(0.01, TcuInputs(), TcuOutputs(), TcuState())
        _check_packets(pk)
    assert s.internal_errors == 0, s.last_internal_error


def test_fuzzing_the_slave_in_the_closed_loop_changes_no_tcu_frame():
    """Lockstep full_acceleration: 5 random CRO frames after every cycle (and a DAQ list
    running from the start): the TCU's frames are byte for byte those of a run without XCP."""
    rng = random.Random(18)
    a = measure.BY_NAME
    sent = {"n": 0}

    def step(k, m):
        raw = Raw(m)
        if k == 0:
            raw.connect()
            raw.daq([[[(a["out.phase"].address, 1), (a["out.current_gear"].address, 1)],
                      [(a["in.omega_e"].address, 4)]]])
        for _ in range(5):
            code = rng.choice(CODES)
            if code in (xs.DISCONNECT, xs.FREE_DAQ):   # keep the DAQ list running most of the time
                code = xs.GET_STATUS
            m.command(bytes([code]) + bytes(rng.randrange(256) for _ in range(rng.randrange(8))))
            sent["n"] += 1

    base = run("full_acceleration", with_xcp=False)
    res = run("full_acceleration", with_xcp=True, master_step=step)
    assert sent["n"] > 4000
    assert res.tcu_frames == base.tcu_frames
    s = res.xcp.slave
    assert s.internal_errors == 0, s.last_internal_error
    assert s.image.writes == 0 and s.daq_packets > 0
