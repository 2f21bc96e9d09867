"""The fault memory: debounce, the status bits over operation cycles, confirmation,
aging, the snapshot, the NVM (kept, corrupt)."""
import pytest

from tcu import nvm as tnvm
from tcu.uds import dtc as M
from tcu.uds.ecu import DiagEcu

F = M.F
SYNC = M.BY_FAULT[int(F.SYNC_TIMEOUT)]           # a shift monitor, no lamp
GBX = M.BY_FAULT[int(F.TIMEOUT_GBX_SPEEDS)]      # continuous, lamp
SNAP = lambda: {f"{d:04X}": 2.0 for d in M.SNAPSHOT_DIDS}


def cycles(mem, n, bits=0, shifts=0, t0=0.0):
    for i in range(n):
        mem.monitor(t0 + 0.01 * i, bits, shifts, SNAP)


def test_the_dtc_table_is_complete_and_unique():
    assert set(M.BY_FAULT) == {int(f) for f in F if f != F.NONE}
    assert len({d.number for d in M.DTCS}) == len(M.DTCS)
    for d in M.DTCS:
        assert M.dtc_code(d.number) == d.code
    assert M.dtc_number("P0603-46") == 0x060346 and M.dtc_number("U3001-87") == 0xF00187


def test_debounce_counts_up_and_down():
    mem = M.FaultMemory()
    r = mem.record(GBX.number)
    assert r.status == M.TNCSLC | M.TNCTOC
    cycles(mem, 1, 1 << int(F.TIMEOUT_GBX_SPEEDS))
    assert r.fdc == 64 and not r.status & M.TF                  # one sample: not yet
    cycles(mem, 1, 0)
    assert r.fdc == -8                                          # jumps down through 0
    cycles(mem, 2, 1 << int(F.TIMEOUT_GBX_SPEEDS))
    assert r.fdc == 127 and r.status & M.TF
    assert r.status & (M.TFTOC | M.PDTC | M.CDTC | M.TFSLC | M.WIR) == M.TFTOC | M.PDTC | M.CDTC | M.TFSLC | M.WIR
    assert not r.status & (M.TNCTOC | M.TNCSLC)
    cycles(mem, 15, 0)
    assert r.status & M.TF                                     # 15 x 8 < 128 + 127
    cycles(mem, 20, 0)
    assert not r.status & M.TF and r.fdc == -128
    assert r.status & M.TFTOC and r.status & M.CDTC            # history stays


def test_a_shift_monitor_passes_only_with_a_shift():
    mem = M.FaultMemory()
    r = mem.record(SYNC.number)
    cycles(mem, 2, 1 << int(F.SYNC_TIMEOUT), shifts=3)
    assert r.status & M.TF
    cycles(mem, 100, 0, shifts=3)
    assert r.status & M.TF                                     # no shift: test not run
    cycles(mem, 1, 0, shifts=4)
    assert not r.status & M.TF


def test_confirmation_over_operation_cycles_then_aging():
    mem = M.FaultMemory(settings=M.DtcSettings(aging_cycles=3))
    r = mem.record(SYNC.number)
    bit = 1 << int(F.SYNC_TIMEOUT)
    cycles(mem, 2, bit, shifts=1)
    assert r.status & M.PDTC and not r.status & M.CDTC         # one failed cycle, no lamp: pending
    mem.end_cycle()
    assert r.status & M.PDTC and not r.status & M.TFTOC and r.status & M.TNCTOC
    cycles(mem, 2, bit, shifts=1)
    assert r.status & M.CDTC and not r.status & M.WIR          # second failed cycle: confirmed
    assert r.occurrences == 2
    mem.end_cycle()
    for n in range(1, 4):                                      # passing cycles: pending off, aging on
        cycles(mem, 1, 0, shifts=0)
        cycles(mem, 1, 0, shifts=1)                            # a shift without the fault
        mem.end_cycle()
        assert not r.status & M.PDTC
        if n < 3:
            assert r.status & M.CDTC and r.aging == n
    assert not r.status & M.CDTC and r.snapshot is None         # aged out
    assert r.status & M.TFSLC                                  # failed since the last clear: stays
    # a cycle without a shift is not a passed cycle: no aging then
    mem2 = M.FaultMemory()
    cycles(mem2, 2, bit, shifts=1)
    mem2.end_cycle()
    cycles(mem2, 2, bit, shifts=1)
    mem2.end_cycle()
    r2 = mem2.record(SYNC.number)
    cycles(mem2, 50, 0, shifts=1)
    mem2.end_cycle()
    assert r2.aging == 0 and r2.status & M.PDTC


def test_the_snapshot_is_the_first_failing_sample():
    mem = M.FaultMemory()
    vals = iter(range(100))
    snap = lambda: {"0100": float(next(vals))}
    for i in range(5):
        mem.monitor(0.01 * i, 1 << int(F.TIMEOUT_GBX_SPEEDS), 0, snap)
    assert mem.record(GBX.number).snapshot == {"0100": 0.0}


def test_kept_in_the_nvm_across_processes(tmp_path):
    p = tmp_path / "nvm.json"
    e = DiagEcu(p, say=lambda s: None)
    cycles(e.memory, 3, 1 << int(F.TIMEOUT_GBX_SPEEDS))
    e.close()
    e2 = DiagEcu(p, say=lambda s: None)
    r = e2.memory.record(GBX.number)
    assert r.status & M.CDTC and r.status & M.PDTC and r.occurrences == 1
    assert not r.status & M.TFTOC and r.status & M.TNCTOC         # a new operation cycle
    assert e2.memory.operation_cycle == 2


@pytest.mark.parametrize("content", [b"{not json", b'{"format": "someone-else"}'])
def test_a_corrupt_file_gives_the_defaults_a_dtc_and_one_line(tmp_path, content):
    p = tmp_path / "nvm.json"
    e = DiagEcu(p, say=lambda s: None)
    cycles(e.memory, 3, 1 << int(F.TIMEOUT_GBX_SPEEDS))
    e.close()
    p.write_bytes(content)
    said = []
    e2 = DiagEcu(p, say=said.append)
    assert len(said) == 1 and str(p) in said[0] and "using the defaults" in said[0]
    assert e2.memory.record(GBX.number).status == M.STATUS_AFTER_CLEAR | 0  # the defaults
    nv = e2.memory.record(M.NVM_DTC.number)
    assert nv.status & M.TFSLC and nv.status & M.PDTC and not nv.status & M.TF
    e2.close()
    assert tnvm.Nvm.open(p).problem is None                       # written whole again


def test_a_bad_dtc_section_in_a_good_file(tmp_path):
    p = tmp_path / "nvm.json"
    n = tnvm.Nvm.open(p)
    n.write("dtc", {"version": 1, "records": {"X9999-99": {}}})
    n.write("adaptation", {"kept": 1})
    said = []
    e = DiagEcu(p, say=said.append)
    assert len(said) == 1 and "X9999-99" in said[0]
    assert e.memory.record(M.NVM_DTC.number).status & M.TFSLC
    e.close()
    assert tnvm.Nvm.open(p).section("adaptation") == {"kept": 1}   # another owner's section stays
