"""The bus log checks (hil/vm/buslog.py) and the smoke workload (tools/vm_smoke.py) on
python-can's virtual bus: fast, no VM."""
from __future__ import annotations

import pytest

from hil.vm import buslog
from tools import vm_smoke


def test_smoke_workload_and_checks_on_virtual_bus(tmp_path):
    """The workload and the log checks themselves, on python-can's virtual bus."""
    assert vm_smoke.run(tmp_path, 64, "virtual", "vm-smoke-test", 2.0) == 0
    trace = (tmp_path / "smoke-trace.log").read_text()
    (tmp_path / "candump.log").write_text(trace)
    assert vm_smoke.verify(tmp_path) == []

    lines = trace.splitlines()
    # a bad CRC, a lost frame (counter gap, count mismatch) and a non-candump line are all found
    ts, ch, frame = lines[5].split()
    can_id, data = frame.split("#")
    bad = f"{(int(data[:2], 16) ^ 0xFF):02X}" + data[2:]
    (tmp_path / "candump.log").write_text("\n".join(lines[:5] + [f"{ts} {ch} {can_id}#{bad}"] + lines[6:]) + "\n")
    assert any("CRC" in e for e in vm_smoke.verify(tmp_path))
    (tmp_path / "candump.log").write_text("\n".join(lines[:20] + lines[30:]) + "\n")
    errs = vm_smoke.verify(tmp_path)
    assert any("counter" in e for e in errs) and any("frames" in e for e in errs)
    (tmp_path / "candump.log").write_text("garbage\n")
    assert vm_smoke.verify(tmp_path)


def test_candump_log_lines(tmp_path):
    log = tmp_path / "x.log"
    log.write_text("(1.500000) vcan0 123#DEADBEEF\n\n(2.000000) vcan0 1ABCDEF0# R\n")
    assert buslog.read_candump_log(log) == [(1.5, "vcan0", 0x123, bytes.fromhex("DEADBEEF")),
                                            (2.0, "vcan0", 0x1ABCDEF0, b"")]
    log.write_text("(1.500000) vcan0 123#DEADBEE\n")          # an odd number of hex digits
    with pytest.raises(ValueError, match="x.log:1: not a candump -L line"):
        buslog.read_candump_log(log)


def test_unknown_id_wrong_length_and_error_cap():
    frames = [(0.0, "vcan0", 0x7FF, b"\x00")] * 25
    errors = buslog.check_bus_log(frames, max_errors=20)
    assert len(errors) == 21 and errors[0] == "frame 0: id 0x7FF is not in the DBC"
    assert errors[-1] == "... 5 more"
    import cantools
    from dbc import DBC_PATH
    msg = cantools.database.load_file(str(DBC_PATH)).messages[0]
    errors = buslog.check_bus_log([(0.0, "vcan0", msg.frame_id, b"\x00")])
    assert errors == [f"frame 0: {msg.name} has 1 bytes, DBC says {msg.length}"]
    assert buslog.e2e_data_id(msg) is not None


def test_compare_frames_allows_interleaving_but_not_per_id_changes():
    bus = [(0.0, "vcan0", 0x10, b"\x01"), (0.1, "vcan0", 0xA0, b"\x02"), (0.2, "vcan0", 0x10, b"\x03")]
    # another receiver saw the two senders interleaved differently: the same capture
    assert buslog.compare_frames(bus, [bus[1], bus[0], bus[2]]) == []
    # one identifier's own order changed, a payload differs, a frame is missing: all caught
    assert buslog.compare_frames(bus, [bus[2], bus[1], bus[0]]) != []
    assert buslog.compare_frames(bus, [bus[0], (0.1, "vcan0", 0xA0, b"\x09"), bus[2]]) != []
    errors = buslog.compare_frames(bus, bus[:2])
    assert errors and "3 frames on the bus, 2 in the trace" in errors[0]
