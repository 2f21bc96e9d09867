"""canbus.bus.LocalBus behaves as python-can's ``virtual`` bus (it only costs less)."""
from __future__ import annotations

import threading
import time
import uuid

import can
import pytest

from canbus.bus import LocalBus


def _fields(m: can.Message) -> tuple:
    return (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.is_error_frame, m.dlc,
            bytes(m.data), m.is_fd, m.is_rx, m.bitrate_switch, m.error_state_indicator)


def _trio(kind: str, **kw):
    ch = f"t-{uuid.uuid4().hex[:8]}"
    if kind == "local":
        return [LocalBus(ch, **kw) for _ in range(3)], ch
    return [can.Bus(interface="virtual", channel=ch, **kw) for _ in range(3)], ch


FRAMES = [can.Message(arbitration_id=i * 7 % 0x800, data=bytes((i + j) % 256 for j in range(i % 9)),
                      is_extended_id=False) for i in range(40)] + \
         [can.Message(arbitration_id=0x1ABCDEF, data=b"\x01\x02", is_extended_id=True),
          can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=3, is_extended_id=False)]


@pytest.mark.parametrize("own", [False, True])
def test_same_frames_as_virtual(own):
    got = {}
    for kind in ("virtual", "local"):
        buses, ch = _trio(kind, receive_own_messages=own)
        try:
            for i, f in enumerate(FRAMES):
                buses[i % 3].send(f)
            seen = []
            for b in buses:
                m = b.recv(0)
                while m is not None:
                    assert m.channel == ch
                    assert m.timestamp > 0
                    assert m is not f
                    seen.append(_fields(m))
                    m = b.recv(0)
                seen.append("|")
            got[kind] = seen
        finally:
            for b in buses:
                b.shutdown()
    assert got["local"] == got["virtual"]


def test_copies_are_independent_and_share_one_stamp():
    (a, b, c), _ = _trio("local")
    try:
        msg = can.Message(arbitration_id=0x10, data=bytearray(8), is_extended_id=False)
        a.send(msg)
        mb, mc = b.recv(0), c.recv(0)
        assert mb is not mc and mb.data is not mc.data and mb.data is not msg.data
        mb.data[0] = 0xFF
        assert mc.data[0] == 0 and msg.data[0] == 0
        assert mb.timestamp == mc.timestamp
        assert msg.timestamp == 0.0 and msg.channel is None     # the sent frame is untouched
    finally:
        for x in (a, b, c):
            x.shutdown()


def test_timeouts_blocking_and_filters():
    (a, b, c), _ = _trio("local")
    try:
        t0 = time.monotonic()
        assert b.recv(0) is None
        assert b.recv(0.05) is None
        assert time.monotonic() - t0 >= 0.04
        threading.Timer(0.05, lambda: a.send(can.Message(arbitration_id=0x42, is_extended_id=False))).start()
        m = b.recv(5.0)
        assert m is not None and m.arbitration_id == 0x42
        assert c.recv(1.0).arbitration_id == 0x42
        c.set_filters([{"can_id": 0x100, "can_mask": 0x7FF, "extended": False}])
        a.send(can.Message(arbitration_id=0x99, is_extended_id=False))
        a.send(can.Message(arbitration_id=0x100, is_extended_id=False))
        assert c.recv(0.5).arbitration_id == 0x100
        assert c.recv(0) is None
    finally:
        for x in (a, b, c):
            x.shutdown()


def test_shutdown():
    (a, b, c), ch = _trio("local")
    b.shutdown()
    b.shutdown()                                 # twice is fine
    a.send(can.Message(arbitration_id=1, is_extended_id=False))
    assert c.recv(0).arbitration_id == 1
    with pytest.raises(can.CanOperationError):
        b.send(can.Message(arbitration_id=1, is_extended_id=False))
    with pytest.raises(can.CanOperationError):
        b.recv(0)
    a.shutdown()
    c.shutdown()
    assert ch not in LocalBus._channels
