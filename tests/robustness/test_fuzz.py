"""Fuzzing the TCU's receive path and step: tools/fuzz.py in closed loop with
the plant (full acceleration, then kick-down ...), random and mutated frames mixed
among the valid ones every 10 ms cycle (see tools/fuzz.py for the kinds and checks).

CI runs FRAMES = 20 000 fuzz frames into the TCU (and 2 000 into the plant), a few
seconds. The full count (100 000) runs on request:

    ACLAMT_FUZZ_FRAMES=100000 python -m pytest tests/robustness/test_fuzz.py

(or ``python -m tools.fuzz --frames 100000 [--seed N]`` for the summary on screen).
"""
from __future__ import annotations

import os
from dataclasses import replace

import pytest

from dbc.codec import Codec, Reason
from dbc import e2e
from tcu import core
from tcu.node import TcuNode
from tcu.types import SleeveTarget as S
from tools import fuzz

FRAMES = int(os.environ.get("ACLAMT_FUZZ_FRAMES", "20000"))
SEED = int(os.environ.get("ACLAMT_FUZZ_SEED", str(fuzz.DEFAULT_SEED)))


@pytest.fixture(scope="module")
def report():
    return fuzz.run(FRAMES, SEED)


def test_no_violation(report):
    assert report.violations == 0, report.summary()


def test_it_sent_what_it_claims(report):
    assert report.frames == FRAMES
    assert sum(report.frames_by_kind.values()) == FRAMES
    for kind in fuzz.KINDS:
        assert report.frames_by_kind[kind] > 0, kind
    # every frame got a verdict: fuzz frames and the genuine ones
    assert sum(report.verdicts.values()) == FRAMES + report.genuine_frames
    assert report.plant_frames == FRAMES // 10
    assert report.steps > FRAMES / (2 * fuzz.DEFAULT_RATE)


def test_every_rejection_reason_was_exercised(report):
    for reason in ("UNKNOWN_ID", "LENGTH", "CRC", "REPEATED", "WRONG_SEQUENCE", "COUNTER", "RANGE"):
        assert report.verdicts[reason] > 0, reason
        assert report.plant_verdicts[reason] > 0, f"plant {reason}"
    assert report.stale > 0
    assert report.verdicts["OK"] > report.genuine_frames / 2   # the genuine frames mostly pass
    # the kinds that must fail before the E2E checks all did
    for kind, reason in (("unknown_id", "UNKNOWN_ID"), ("extended_id", "UNKNOWN_ID"),
                         ("remote", "UNKNOWN_ID"), ("error_frame", "UNKNOWN_ID"),
                         ("fd", "UNKNOWN_ID"), ("wrong_length", "LENGTH"), ("bitflip", "CRC")):
        by = report.verdicts_by_kind[kind]
        assert by[reason] == sum(by.values()) == report.frames_by_kind[kind], kind
    # replays: repeated and older ones rejected without moving the reference, the few
    # accepted were in the window
    assert report.verdicts_by_kind["replay"]["REPEATED"] > 0
    assert report.verdicts_by_kind["replay"]["WRONG_SEQUENCE"] > 0
    accepted = report.verdicts_by_kind["replay"]["OK"]
    assert accepted == report.replays_accepted_in_sequence + report.replays_accepted_after_gap


def test_the_tcu_was_fuzzed_while_it_shifted(report):
    assert report.shifts >= 1
    for phase in ("LAUNCH", "DRIVE", "HANDOVER", "DISENGAGE", "SYNC", "LIMP"):
        assert report.phases[phase] > 0, phase
    assert report.faults, "the storms raised no fault"
    assert report.guard_corrections >= 0


def test_deterministic_per_seed():
    a, b, c = fuzz.run(1500, 11), fuzz.run(1500, 11), fuzz.run(1500, 12)
    key = lambda r: (r.frames_by_kind, r.verdicts, r.phases, r.faults, r.plant_verdicts,  # noqa: E731
                     r.genuine_frames, r.steps)
    assert key(a) == key(b)
    assert key(a) != key(c)


# ---------------------------------------------- the checks can fail: seeded defects
class _CrcBlindCodec(Codec):
    """A receiver that forgot its CRC check (recomputes the CRC before checking)."""

    def decode(self, msg, now):
        spec = self._by_id.get(msg.arbitration_id)
        if spec is not None and len(msg.data) == spec.length and not msg.is_extended_id:
            msg = fuzz._copy(msg)
            msg.data[0] = e2e.crc_profile2(msg.data, spec.data_id)
        return super().decode(msg, now)


class _StoringCodec(Codec):
    """A receiver that stores what it decoded even when a later check failed."""

    def decode(self, msg, now):
        res = super().decode(msg, now)
        if not res.ok and res.reason in (Reason.COUNTER, Reason.REPEATED, Reason.WRONG_SEQUENCE):
            spec = self._by_id[msg.arbitration_id]
            vals = spec.unpack(msg.data)
            if vals is not None:
                spec.rx.latest = vals
        return res


class _TieUpCore:
    """A controller whose every output asks for 150 Nm of ACL and both rails."""
    initial_state = staticmethod(core.initial_state)

    @staticmethod
    def step(inputs, state, cal):
        out, s = core.step(inputs, state, cal)
        return replace(out, T_ACL_req=150.0, sleeve_target_12=S.LOW, sleeve_target_34=S.LOW), s


@pytest.mark.parametrize("make, what", [
    (lambda sc: TcuNode(strategy=sc.strategy, codec=_CrcBlindCodec()), "verdict"),
    (lambda sc: TcuNode(strategy=sc.strategy, codec=_StoringCodec()), "rejected frame stored"),
])
def test_a_receiver_defect_is_found(make, what):
    rep = fuzz.run(3000, 5, make_tcu=make)
    assert rep.violation_kinds[what] > 0, rep.summary()


def test_an_output_defect_is_found():
    def make(sc):
        node = TcuNode(strategy=sc.strategy)
        node.core = _TieUpCore
        return node
    rep = fuzz.run(1000, 5, make_tcu=make)
    assert rep.violation_kinds["invariant"] > 0
    texts = " ".join(rep.examples)
    assert "two rails out of neutral" in texts and "tie-up" in texts


def test_the_command_line_summary(capsys):
    assert fuzz.main(["--frames", "800", "--seed", "2"]) == 0
    out = capsys.readouterr().out
    assert "800 fuzz frames to the TCU" in out and "VIOLATIONS 0" in out
    for kind in fuzz.KINDS:
        assert kind in out
