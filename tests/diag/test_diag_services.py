"""The UDS services one by one: positive answers and every negative response code the
server uses, the session rules, SecurityAccess's attempt counter and delay (on the
node's clock), functional addressing and the S3 timer."""
import random

import pytest

from tcu import nvm as tnvm
from tcu.uds import dids as D, dtc as M, server as S
from tcu.uds.security import DELAY_S, MAX_ATTEMPTS, key_of


class Srv:
    def __init__(self, tmp_path=None, moving=False):
        self.nvm = tnvm.Nvm.open(tmp_path / "nvm.json" if tmp_path else None)
        self.mem = M.FaultMemory(nvm=self.nvm if tmp_path else None)
        self.live = D.LiveValues(v_veh=10.0 if moving else 0.0)
        self.s = S.UdsServer(self.mem, self.nvm, self.live, standstill=lambda: self.live.v_veh < 0.3,
                             rng=random.Random(1))
        self.now = 0.0

    def __call__(self, hexreq, functional=False, dt=0.01):
        self.now += dt
        r = self.s.handle(bytes.fromhex(hexreq.replace(" ", "")), self.now, functional)
        return None if r is None else r.hex()

    def unlock(self):
        assert self("1003").startswith("5003")
        seed = bytes.fromhex(self("2701")[4:])
        assert self("2702" + key_of(seed).hex()) == "6702"


def nrc(sid, code):
    return f"7f{sid:02x}{code:02x}"


def test_session_control_and_tester_present():
    t = Srv()
    assert t("1001") == "5001003201f4"
    assert t("1003") == "5003003201f4"
    assert t("22F186") == "62f18603"
    assert t("1002") == nrc(0x10, 0x12)                # programming: no boot loader
    assert t("1004") == nrc(0x10, 0x12)
    assert t("10") == nrc(0x10, 0x13)
    assert t("100300") == nrc(0x10, 0x13)
    assert t("1081") is None                           # suppressPosRspMsgIndicationBit
    assert t("22F186") == "62f18601"
    assert t("3E00") == "7e00"
    assert t("3E80") is None
    assert t("3E01") == nrc(0x3E, 0x12)
    assert t("3E0000") == nrc(0x3E, 0x13)
    assert t("AA") == nrc(0xAA, 0x11)


def test_a_session_transition_locks_again():
    t = Srv()
    t.unlock()
    assert t.s.security.unlocked
    assert t("1003").startswith("5003")                  # extended -> extended
    assert not t.s.security.unlocked


def test_s3_timer_follows_the_node_clock():
    t = Srv()
    t.unlock()
    t.s.tick(t.now + S.S3_S - 0.1)
    assert t.s.session == S.EXTENDED
    t.s.tick(t.now + S.S3_S + 0.1)
    assert t.s.session == S.DEFAULT and not t.s.security.unlocked


def test_read_did_lengths_and_ranges():
    t = Srv()
    t.live.gear, t.live.v_veh, t.live.omega_e, t.live.oil_temp_c = 3, 25.0, 314.159, 90.0
    assert t("22F190") == "62f190" + D.DEFAULT_VIN.encode().hex()
    r = bytes.fromhex(t("2201000102010301040000"[:-4]))
    assert r[:4] == bytes.fromhex("62010003") and r[4:6] == bytes.fromhex("0102")
    assert int.from_bytes(r[6:8], "big") == 9000                     # 90 km/h in 0.01 km/h
    assert int.from_bytes(r[10:12], "big") == 3000                   # rpm
    assert r[14] == 130                                              # 90 degC + 40
    assert t("221234") == nrc(0x22, 0x31)
    assert t("22F1901234") == "62f190" + D.DEFAULT_VIN.encode().hex()   # the known ones
    assert t("22F1") == nrc(0x22, 0x13)
    assert t("22") == nrc(0x22, 0x13)
    assert t("22" + "0100" * 9) == nrc(0x22, 0x13)


def test_write_needs_extended_session_and_security(tmp_path):
    t = Srv(tmp_path)
    vin = "WVWZZZ1JZXW000001".encode().hex()
    assert t("2EF190" + vin) == nrc(0x2E, 0x7F)
    assert t("1003").startswith("5003")
    assert t("2EF190" + vin) == nrc(0x2E, 0x33)
    t.unlock()
    assert t("2EF190" + vin[:-2]) == nrc(0x2E, 0x13)
    assert t("2E0100" + "03") == nrc(0x2E, 0x31)                      # read-only DID
    assert t("2EF190" + "WVWZZZ1JZXW00000O".encode().hex()) == nrc(0x2E, 0x31)
    assert t("2EF190" + vin) == "6ef190"
    assert t("22F190") == "62f190" + vin
    again = Srv(tmp_path)                                             # kept in the NVM
    assert again("22F190") == "62f190" + vin


def test_security_access_seed_key_attempts_and_delay(tmp_path):
    t = Srv(tmp_path)
    assert t("2701") == nrc(0x27, 0x7F)
    assert t("1003").startswith("5003")
    assert t("270200000000") == nrc(0x27, 0x24)                      # key without a seed
    assert t("2703") == nrc(0x27, 0x12)
    assert t("270100") == nrc(0x27, 0x13)
    seed = bytes.fromhex(t("2701")[4:])
    assert len(seed) == 4 and any(seed)
    assert t("2702" + "00") == nrc(0x27, 0x13)
    for i in range(1, MAX_ATTEMPTS):
        seed = bytes.fromhex(t("2701")[4:])
        bad = bytes(b ^ 0xFF for b in key_of(seed))
        assert t("2702" + bad.hex()) == nrc(0x27, 0x35)
    seed = bytes.fromhex(t("2701")[4:])
    assert t("2702" + bytes(4).hex()) == nrc(0x27, 0x36)
    assert t("2701") == nrc(0x27, 0x37)                              # the delay runs
    # a reset (a new server on the same NVM) does not buy more guesses
    t2 = Srv(tmp_path)
    assert t2("1003").startswith("5003")
    assert t2("2701") == nrc(0x27, 0x37)
    t.now += DELAY_S
    seed = bytes.fromhex(t("2701")[4:])
    assert t("2702" + key_of(seed).hex()) == "6702"
    assert t("2701") == "67010" + "0" * 7                            # unlocked: zero seed
    assert t.s.security.failed == 0
    assert tnvm.Nvm.open(tmp_path / "nvm.json").section("uds")["failed_attempts"] == 0


def test_reset_and_routines():
    t = Srv(moving=True)
    assert t("1101") == nrc(0x11, 0x22)                              # not at standstill
    assert t("1103") == nrc(0x11, 0x7E)                              # soft reset: extended only
    assert t("1102") == nrc(0x11, 0x12)
    assert t("3101 0203") == nrc(0x31, 0x7F)
    t.unlock()
    assert t("1101") == nrc(0x11, 0x22)
    assert t("3101 0201") == nrc(0x31, 0x22)                         # adaptation reset: standstill
    t.live.v_veh = 0.0
    assert t("3101 0201") == "71010201" + "00"
    assert t("3103 0203") == nrc(0x31, 0x24)                         # no results yet
    assert t("3101 9999") == nrc(0x31, 0x31)
    assert t("3104 0203") == nrc(0x31, 0x12)
    assert t("3101 020300") == nrc(0x31, 0x13)
    assert t("3101") == nrc(0x31, 0x13)
    assert t("3101 0203") == nrc(0x31, 0x78)                         # response pending
    assert t("22F190") == nrc(0x22, 0x21)                            # busy meanwhile
    t.live.msg_status = (0, 0, 1, 0, 0)
    out = []
    for i in range(S.BUS_CHECK_CYCLES + 5):
        t.now += 0.01
        out += [r.hex() for r in t.s.tick(t.now)]
    assert out == ["71010203" + "64" * 2 + "00" + "64" * 2]          # GBX_Speeds never valid
    assert t("3103 0203") == "71030203" + "64" * 2 + "00" + "64" * 2
    assert t("1101") == "5101" and t.s.reset_requested == 1


def test_a_long_routine_repeats_response_pending():
    t = Srv()
    t.unlock()
    assert t("3101 0203") == nrc(0x31, 0x78)
    t.s.live.msg_status = (0,) * 5
    pend = 0
    t0 = t.now
    while t.s.routine is not None:
        t.now += 0.5                                   # a slow node: 0.5 s between ticks
        pend += sum(r.hex() == nrc(0x31, 0x78) for r in t.s.tick(t.now))
    assert t.now - t0 >= 49 and pend >= 20             # one 0x78 per PENDING_REPEAT_S


def test_functional_requests_drop_the_negative_responses_of_7_5():
    t = Srv()
    assert t("3E00", functional=True) == "7e00"
    assert t("AA", functional=True) is None                          # 0x11
    assert t("1004", functional=True) is None                        # 0x12
    assert t("221234", functional=True) is None                      # 0x31
    assert t("2701", functional=True) is None                        # 0x7F
    assert t("10", functional=True) == nrc(0x10, 0x13)               # 0x13 is answered


def test_dtc_services():
    t = Srv()
    t.mem.monitor(0.0, 0, 0, dict)
    assert t("190101") == "5901ff010000"
    bits = 1 << int(M.F.SYNC_TIMEOUT)
    snap = {f"{d:04X}": 1.0 for d in M.SNAPSHOT_DIDS}
    for i in range(2):
        t.mem.monitor(0.01 * i, bits, 0, lambda: dict(snap))
    d = M.BY_FAULT[int(M.F.SYNC_TIMEOUT)].number
    assert t("190109") == "5901ff010001"
    r = t("1902FF")
    assert r.startswith("5902ff") and f"{d:06x}" in r
    st = int(r[r.index(f"{d:06x}") + 6:][:2], 16)
    assert st & M.TF and st & M.PDTC and not st & M.CDTC            # no lamp: confirmed next cycle
    r = t(f"1904{d:06x}01")
    assert r.startswith(f"5904{d:06x}") and r[12:16] == "0105"      # record 1, five DIDs
    assert t(f"1906{d:06x}01") == f"5906{d:06x}{st:02x}0101"
    assert t(f"1906{d:06x}ff") == f"5906{d:06x}{st:02x}01010200037f"
    assert t(f"1906{d:06x}07") == nrc(0x19, 0x31)
    assert t("1904123456 01".replace(" ", "")) == nrc(0x19, 0x31)
    assert t("1905") == nrc(0x19, 0x12)
    assert t("1902") == nrc(0x19, 0x13)
    assert t("14FFFF") == nrc(0x14, 0x13)
    assert t("14123456") == nrc(0x14, 0x31)
    assert t(f"14{d:06x}") == "54"
    assert t("190109") == "5901ff010000"
