"""The diagnostic server in lockstep: a tester polling at 10 Hz never changes a control
cycle, and a fault scenario leaves its DTC in the fault memory."""
import pytest

from dbc.codec import UNKNOWN_MESSAGE

from plant import scenario as scn
from tcu.uds import dtc as M

import diag_helpers as h

POLL = [bytes.fromhex("22F190"), bytes.fromhex("1902AF"), bytes.fromhex("220100010101020103"),
        bytes.fromhex("3E00"), bytes.fromhex("190101"), bytes.fromhex("22F195"),
        bytes.fromhex("1904F0038301")]


def _poll_plan(n):
    """A request every 10 cycles (10 Hz), cycling through reads of every kind."""
    return {k: POLL[(k // 10) % len(POLL)] for k in range(5, n, 10)}


@pytest.mark.parametrize("name", ["one_upshift", "fault_crc"])
def test_a_tester_polling_at_10_hz_never_changes_a_control_cycle(name):
    sc = scn.load(name)
    _, bare, _ = h.run(sc, diag_on=False)
    node, polled, tester = h.run(sc, tester_factory=lambda b: h.LoopTester(b, _poll_plan(sc.n_cycles)))
    assert len(polled) == len(bare) == sc.n_cycles + 1
    assert polled == bare                       # every command frame, byte for byte
    assert len(tester.responses) >= sc.n_cycles // 10 - 2
    assert all(r[0] != 0x7F for _, r in tester.responses), [r.hex() for _, r in tester.responses if r[0] == 0x7F]
    assert UNKNOWN_MESSAGE not in node.codec.failures     # diagnostic frames never reach the codec


def test_a_fault_run_leaves_its_dtc_confirmed_with_a_snapshot(tmp_path):
    sc = scn.load("fault_crc")
    node, _, tester = h.run(sc, nvm=tmp_path / "nvm.json", tester_factory=lambda b: h.LoopTester(b, {}))
    mem = node.diag.memory
    d = M.BY_FAULT[int(M.F.E2E_ECU_ENGINE1)]
    r = mem.record(d.number)
    assert r.status & M.TFSLC and r.status & M.CDTC and r.status & M.PDTC
    assert r.occurrences == 1
    assert r.snapshot is not None and r.snapshot["0100"] in (0, 1, 2)   # gear at the failure
    assert r.snapshot["0102"] > 1.0                                     # km/h: rolling
    others = [M.dtc_code(n) for n, st in mem.by_mask(M.TFSLC) if n != d.number]
    assert others == []
    node.diag.close()
    again = M.FaultMemory(nvm=__import__("tcu.nvm", fromlist=["Nvm"]).Nvm.open(tmp_path / "nvm.json"))
    r2 = again.record(d.number)
    assert r2.status & M.CDTC and r2.snapshot == r.snapshot and r2.occurrences == 1


def test_two_runs_on_one_nvm_file_confirm_a_dtc_without_lamp(tmp_path):
    """fault_sleeve_stuck twice with the same NVM file: P1701-07 (no lamp) is pending after
    the first operation cycle and confirmed in the second."""
    sc = scn.load("fault_sleeve_stuck")
    d = M.BY_FAULT[int(M.F.SLEEVE_NOT_MOVING)]
    node, _, _ = h.run(sc, nvm=tmp_path / "nvm.json")
    r = node.diag.memory.record(d.number)
    assert r.status & M.PDTC and not r.status & M.CDTC
    node.diag.close()
    node2, _, _ = h.run(sc, nvm=tmp_path / "nvm.json")
    r2 = node2.diag.memory.record(d.number)
    assert node2.diag.memory.operation_cycle == 2
    assert r2.status & M.CDTC and r2.occurrences == 2 and not r2.status & M.WIR


def test_ecu_reset_at_standstill_restarts_the_controller_and_the_operation_cycle():
    sc = scn.load("one_upshift")          # starts at standstill
    plan = {3: bytes.fromhex("1101")}
    node, cmds, tester = h.run(sc, n_cycles=20, tester_factory=lambda b: h.LoopTester(b, plan))
    assert [r.hex() for _, r in tester.responses] == ["5101"]
    assert node.resets == 1 and node.diag.memory.operation_cycle == 2
    assert node.steps < 20                 # counted again from the reset


class FuzzTester:
    """Random frames on 0x7E1 and 0x7DF every cycle (seeded): every PCI kind, any length,
    guessed keys; only ECUReset (0x11), which may restart the controller at standstill by
    design, is left out."""

    def __init__(self, bus, seed=11):
        import random
        self.bus, self.rnd = bus, random.Random(seed)

    def before(self, k):
        import can
        from dbc import diag
        r = self.rnd
        for _ in range(r.randrange(0, 4)):
            u = r.random()
            if u < 0.3:                           # a valid request (guessed keys included)
                body = r.choice([b"\x22\xf1\x90", b"\x19\x02\xaf", b"\x3e\x00", b"\x10\x03", b"\x27\x01",
                                 b"\x19\x01\xff", b"\x14\xff\xff\xff", b"\x22\x01\x00\x01\x01",
                                 b"\x27\x02" + bytes(r.getrandbits(8) for _ in range(4))])
                data = bytearray((len(body),)) + body
                data += bytes((0xCC,)) * (8 - len(data))
            elif u < 0.6:                         # a single frame of a real service, random body
                body = bytes((r.choice([0x10, 0x14, 0x19, 0x22, 0x27, 0x2E, 0x31, 0x3E]),)) + bytes(
                    r.getrandbits(8) for _ in range(r.randrange(0, 7)))
                data = bytearray((len(body),)) + body
                data += bytes((0xCC,)) * (8 - len(data))
            else:
                n = r.randrange(0, 9)
                data = bytearray(r.getrandbits(8) for _ in range(n))
            if len(data) >= 2 and data[0] >> 4 in (0, 1) and 0x11 in data[1:3]:
                data[1] = data[2] = 0x22
            fid = r.choice([diag.TCU_REQUEST_ID, diag.TCU_REQUEST_ID, diag.FUNCTIONAL_REQUEST_ID])
            self.bus.send(can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=False))

    def after(self, k):
        while self.bus.recv(0) is not None:
            pass


def test_a_fuzzing_tester_never_changes_a_control_cycle():
    sc = scn.load("one_upshift")
    _, bare, _ = h.run(sc, diag_on=False)
    node, fuzzed, _ = h.run(sc, tester_factory=FuzzTester)
    assert fuzzed == bare
    assert sum(node.diag.server.counts.values()) > 100      # it did answer many requests
    assert node.resets == 0
