"""ISO-TP in the TCU on the node's clock, and the server fuzzed: random and malformed
frames, wrong lengths, consecutive frames out of order, flow-control abuse, guessed keys.
No exception, no write and no routine without unlock, the server answers afterwards."""
import random

from hypothesis import HealthCheck, given, settings, strategies as st

from dbc import diag
from tcu.uds import server as S
from tcu.uds.ecu import DiagEcu

PROPS = settings(max_examples=300, deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow])
PAD = bytes((diag.PADDING,))


def frame(hexdata):
    b = bytes.fromhex(hexdata.replace(" ", ""))
    return b.ljust(8, PAD)


class Bench:
    def __init__(self, tmp=None):
        self.e = DiagEcu(tmp, rng=random.Random(7), say=lambda s: None)
        self.t = 0.0
        self.sent = []

    def cycle(self, *frames, dt=0.01, fid=diag.TCU_REQUEST_ID):
        for f in frames:
            self.e.feed(fid, f)
        self.t += dt
        out = self.e.cycle(self.t)
        self.sent += out
        return out


def test_a_multi_frame_request_and_response_with_flow_control():
    b = Bench()
    vin = b"WVWZZZ1JZXW000001"
    b.e.server.session = S.EXTENDED
    b.e.server.security.unlocked = True
    req = b"\x2e\xf1\x90" + vin                                   # 20 bytes: FF + 2 CF
    out = b.cycle(frame("10 14" + req[:6].hex()))
    assert out == [(diag.TCU_RESPONSE_ID, frame(f"30 {diag.BLOCKSIZE:02x} {diag.STMIN_MS:02x}"))]   # FC
    b.cycle(frame("21" + req[6:13].hex()))
    out = b.cycle(frame("22" + req[13:].hex()))
    assert out == [(diag.TCU_RESPONSE_ID, frame("03 6e f1 90"))]
    out = b.cycle(frame("03 22 f1 90"))                           # 20-byte response: FF
    assert out[0][1][:5] == bytes.fromhex("10 14 62 f1 90")
    out = b.cycle(frame("30 00 00"))                              # tester's FC: all CFs at once
    assert [f[1][0] for f in out] == [0x21, 0x22]
    assert out[0][1][1:] + out[1][1][1:8] == vin[3:]


def test_isotp_timeouts_run_on_the_node_clock_not_the_wall():
    b = Bench()
    b.cycle(frame("10 14 2e f1 90 41 41 41"))                    # a first frame, then nothing
    for _ in range(90):
        b.cycle()                                                 # 0.9 s of node time
    assert not b.e.link.errors
    for _ in range(20):
        b.cycle()                                                 # past N_Cr = 1 s
    assert b.e.link.errors.get("ConsecutiveFrameTimeoutError") == 1
    # a long response the tester never lets go on (no FC): N_Bs, then the next request works
    b.cycle(frame("03 22 f1 90"))
    for _ in range(110):
        b.cycle()
    assert b.e.link.errors.get("FlowControlTimeoutError") == 1
    assert b.cycle(frame("02 3e 00")) == [(diag.TCU_RESPONSE_ID, frame("02 7e 00"))]


def test_flow_control_from_the_tester_stmin_on_the_node_clock_wait_and_overflow():
    b = Bench()
    b.cycle(frame("03 22 f1 90"))                                  # 20-byte response: FF
    sent_at = []
    out = b.cycle(frame("30 00 32"))                               # go on, STmin 50 ms
    sent_at += [b.t for f in out if f[1][0] >> 4 == 2]
    for _ in range(20):
        out = b.cycle()
        sent_at += [b.t for f in out if f[1][0] >> 4 == 2]
    assert len(sent_at) == 2 and sent_at[1] - sent_at[0] >= 0.05 - 1e-9   # node time apart
    b.cycle(frame("03 22 f1 90"))
    assert b.cycle(frame("31 00 00")) == []                        # wait (wftmax 0): ignored, counted
    assert b.e.link.errors.get("UnsupportedWaitFrameError") == 1
    assert [f[1][0] for f in b.cycle(frame("30 00 00"))] == [0x21, 0x22]   # a CTS goes on
    b.cycle(frame("03 22 f1 90"))
    assert b.cycle(frame("32 00 00")) == []                        # overflow: the transfer ends
    assert b.e.link.errors.get("OverflowError") == 1
    assert b.cycle(frame("30 00 00")) == []                        # a late CTS: nothing to send
    assert b.cycle(frame("02 3e 00")) == [(diag.TCU_RESPONSE_ID, frame("02 7e 00"))]


def test_functional_single_frames_only():
    b = Bench()
    assert b.cycle(frame("02 3e 00"), fid=diag.FUNCTIONAL_REQUEST_ID) == [(diag.TCU_RESPONSE_ID, frame("02 7e 00"))]
    assert b.cycle(frame("10 14 22 f1 90 00 00 00"), fid=diag.FUNCTIONAL_REQUEST_ID) == []   # no FC
    assert b.cycle(frame("02 22 12"), fid=diag.FUNCTIONAL_REQUEST_ID) == [(diag.TCU_RESPONSE_ID, frame("03 7f 22 13"))]
    assert b.cycle(frame("03 22 12 34"), fid=diag.FUNCTIONAL_REQUEST_ID) == []   # 0x31 silent
    assert b.cycle(frame("09 3e 00"), fid=diag.FUNCTIONAL_REQUEST_ID) == []      # bad SF length


# ------------------------------------------------------------------------- fuzz
pci = st.sampled_from([0x00, 0x01, 0x02, 0x03, 0x07, 0x08, 0x0F, 0x10, 0x11, 0x1F, 0x20, 0x21,
                       0x22, 0x2F, 0x30, 0x31, 0x32, 0x3F, 0x40, 0xFF])
raw_frame = st.tuples(pci, st.binary(min_size=0, max_size=8)).map(lambda t: (bytes((t[0],)) + t[1])[:8])
uds_req = st.one_of(
    st.binary(min_size=0, max_size=12),
    st.tuples(st.sampled_from([0x10, 0x11, 0x14, 0x19, 0x22, 0x27, 0x2E, 0x31, 0x3E, 0x85, 0x28]),
              st.binary(min_size=0, max_size=24)).map(lambda t: bytes((t[0],)) + t[1]),
    st.binary(min_size=4, max_size=4).map(lambda k: b"\x27\x02" + k),          # guessed keys
    st.just(b"\x10\x03"), st.just(b"\x27\x01"),
)


def _segment(req: bytes, rnd: random.Random) -> list[bytes]:
    """ISO-TP frames of req, then maybe mangled: CFs reordered, dropped, duplicated."""
    if len(req) <= 7:
        return [bytes((len(req),)) + req]
    frames = [bytes((0x10 | (len(req) >> 8), len(req) & 0xFF)) + req[:6]]
    sn, i = 1, 6
    while i < len(req):
        frames.append(bytes((0x20 | (sn & 0xF),)) + req[i:i + 7])
        sn, i = sn + 1, i + 7
    how = rnd.random()
    if how < 0.2 and len(frames) > 2:
        frames[1], frames[2] = frames[2], frames[1]
    elif how < 0.3:
        frames.pop(rnd.randrange(1, len(frames)))
    elif how < 0.4:
        frames.insert(1, frames[1])
    return frames


@PROPS
@given(st.lists(st.one_of(raw_frame.map(lambda f: ("raw", f)), uds_req.map(lambda r: ("req", r)),
                          st.integers(0, 150).map(lambda n: ("wait", n))), min_size=1, max_size=40),
       st.integers(0, 2 ** 32 - 1))
def test_fuzz_no_exception_no_unlocked_action_and_still_answering(items, seed):
    rnd = random.Random(seed)
    b = Bench()
    vin0 = b.e.server.vin
    b.e.nvm.write("adaptation", {"learned": 1})          # what routine 0201 would clear
    for kind, x in items:
        if kind == "raw":
            fid = rnd.choice([diag.TCU_REQUEST_ID, diag.FUNCTIONAL_REQUEST_ID])
            b.cycle(x, fid=fid)
        elif kind == "req":
            for f in _segment(x, rnd):
                b.cycle(f.ljust(8, PAD) if rnd.random() < 0.8 else f)
        else:
            for _ in range(x):
                b.cycle()
        srv = b.e.server
        if not srv.security.unlocked:
            assert srv.vin == vin0                         # no write without unlock
            assert srv.routine is None and not srv.results  # no routine without unlock
            assert b.e.nvm.section("adaptation") == {"learned": 1}
    for f in b.sent:                                       # everything sent is a valid frame of ours
        assert f[0] == diag.TCU_RESPONSE_ID and len(f[1]) == 8
    # afterwards: idle long enough for any transfer to time out, then a plain request works
    b.e.server.routine = None
    for _ in range(250):
        b.cycle()
    assert b.cycle(frame("02 3e 00")) == [(diag.TCU_RESPONSE_ID, frame("02 7e 00"))]


def test_a_flood_of_frames_is_bounded():
    b = Bench()
    for i in range(10_000):
        b.e.feed(diag.TCU_REQUEST_ID, frame("02 3e 00"))
    out = b.cycle()
    assert b.e.dropped == 10_000 - 64
    assert len(out) <= 64
