"""Property tests: any in-range value round-trips within half a step; any payload
change that keeps a stale CRC is rejected; the codec is fast enough for 30x real time."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tools.bench_codec import measure, typical_values
from dbc.codec import Codec, Reason

CODEC = Codec()
NAMES = sorted(CODEC.messages)


@st.composite
def message_values(draw):
    name = draw(st.sampled_from(NAMES))
    spec = CODEC.spec(name)
    values = {}
    for s in spec.signals:
        lo, hi = min(s.minimum, s.maximum), max(s.minimum, s.maximum)
        if s.integer:
            values[s.name] = draw(st.integers(int(lo), int(hi)))
        else:
            values[s.name] = draw(st.floats(lo, hi, allow_nan=False))
    return name, values


@settings(max_examples=1500, deadline=None)
@given(message_values())
def test_any_in_range_value_round_trips(case) -> None:
    name, values = case
    msg = CODEC.encode(name, values)
    rx = _fresh_rx()
    res = rx.decode(msg, 0.0)
    assert res.ok, res
    for sig, value in values.items():
        step = abs(CODEC.spec(name).signal(sig).scale)
        assert math.isclose(res.values[sig], value, abs_tol=step / 2 + 1e-9), sig


_RX = Codec()


def _fresh_rx() -> Codec:
    _RX.reset_rx()
    _RX.failures.clear()
    return _RX


@settings(max_examples=1500, deadline=None)
@given(message_values(), st.integers(1, 7), st.integers(1, 255))
def test_payload_tampering_is_caught_by_the_crc(case, byte: int, xor: int) -> None:
    name, values = case
    msg = CODEC.encode(name, values)
    msg.data[byte] ^= xor
    res = _fresh_rx().decode(msg, 0.0)
    assert not res.ok and res.reason is Reason.CRC


def test_typical_bench_values_are_valid() -> None:
    tx, rx = Codec(), Codec()
    for name, values in typical_values(tx).items():
        assert rx.decode(tx.encode(name, values), 0.0).ok, name


def test_codec_cost_per_frame() -> None:
    """9 frames per 10 ms cycle at >= 30x real time leaves ~37 us per frame for
    everything; the codec must take well under 30 us (encode + decode)."""
    r = measure(frames=90, repeat=200)
    print(f"\nencode {r['encode_us']:.2f} us/frame, decode {r['decode_us']:.2f} us/frame")
    assert r["total_us"] < 30.0, r
