"""The micro-VM runner (hil/vm.py): real SocketCAN on vcan0, captured by the real candump.

The workload is tools/vm_smoke.py (DBC frames with E2E CRC and counters, sent and read
back over socketcan).  To run the HIL itself instead, change WORKLOAD to
``lambda out: vm.hil_run_command("<one-upshift scenario>", out)`` and add the phase
checks on what comes back.
"""
from __future__ import annotations

import json
import sys

import pytest

from hil import vm
from tools import vm_smoke

WORKLOAD = lambda out: vm.smoke_command(out, frames=200)  # noqa: E731
SMOKE_TIMEOUT_S = 300


# ----------------------------------------------------------------- in the VM

@pytest.fixture(scope="module")
def smoke_run(vm_ready, tmp_path_factory):
    out = tmp_path_factory.mktemp("vm-smoke")
    res = vm.vm_run_result(WORKLOAD(out), out, timeout_s=SMOKE_TIMEOUT_S, log=lambda m: None)
    return out, res


@pytest.mark.vm
def test_smoke_runs_in_vm(smoke_run):
    out, res = smoke_run
    console = (out / "vm-console.log").read_text(errors="replace")
    assert res.returncode == 0, f"{res.error}\n--- console tail ---\n{console[-4000:]}"
    assert res.outcome == "ok"
    assert res.boot_s is not None and res.boot_s < SMOKE_TIMEOUT_S
    saved = json.loads((out / "vm-run.json").read_text())
    assert saved["returncode"] == 0 and saved["kernel"] == res.kernel
    assert (out / "vm-exit-code").read_text().strip() == "0"
    assert "vcan0 up" in console
    result = json.loads((out / "smoke-result.json").read_text())
    assert result["in_vm"] and result["interface"] == "socketcan" and result["channel"] == "vcan0"
    assert result["frames_received"] == result["frames_wanted"] == 200


@pytest.mark.vm
def test_candump_log_decodes_and_matches_trace(smoke_run):
    out, res = smoke_run
    assert res.returncode == 0, res.error
    frames = vm.read_candump_log(out / "candump.log")
    assert len(frames) == 200
    assert {ch for _, ch, _, _ in frames} == {"vcan0"}
    assert vm_smoke.verify(out) == []


@pytest.mark.vm
def test_command_exit_code_comes_back(vm_ready, tmp_path):
    res = vm.vm_run_result(["sh", "-c", "echo in-vm; cansend vcan0 123#DEADBEEF; exit 7"],
                           tmp_path, timeout_s=SMOKE_TIMEOUT_S, log=lambda m: None)
    assert res.returncode == 7 and res.outcome == "command-failed", res.error
    assert "in-vm" in (tmp_path / "vm-command.log").read_text()
    assert vm.read_candump_log(tmp_path / "candump.log")[0][2:] == (0x123, bytes.fromhex("DEADBEEF"))


@pytest.mark.vm
def test_hard_timeout_kills_the_vm(vm_ready, tmp_path):
    res = vm.vm_run_result(["sleep", "600"], tmp_path, timeout_s=15, log=lambda m: None)
    assert res.returncode == vm.RC_TIMEOUT and res.outcome == "timeout"
    assert res.wall_s < 60
    assert "hard timeout" in res.error
    assert (tmp_path / "vm-console.log").stat().st_size > 0


@pytest.mark.vm
def test_failure_inside_vm_is_nonzero_with_console(vm_ready, tmp_path):
    # without the vcan module, `ip link add ... type vcan` fails inside the VM
    mods = tuple(m for m in vm.DEFAULT_MODULES if m != "vcan")
    res = vm.vm_run_result(["true"], tmp_path, timeout_s=SMOKE_TIMEOUT_S, modules=mods,
                           log=lambda m: None)
    assert res.returncode == vm.RC_VM_FAILURE and res.outcome == "vm-failure"
    assert "vcan0" in res.error
    assert vm.MARK_FAIL in (tmp_path / "vm-console.log").read_text(errors="replace")


# ----------------------------------------------------------------- host only (fast)

def test_missing_tool_names_the_apt_package(monkeypatch):
    monkeypatch.setitem(vm.HOST_TOOLS, "no-such-tool-for-aclamt", "some-debian-package")
    with pytest.raises(vm.VmError) as e:
        vm.check_host_tools()
    msg = str(e.value)
    assert "\n" not in msg
    assert "no-such-tool-for-aclamt" in msg and "apt-get install" in msg and "some-debian-package" in msg


def test_module_load_order_puts_dependencies_first():
    deps = {
        "kernel/fs/9p/9p.ko": ["kernel/net/9p/9pnet.ko", "kernel/fs/fscache/fscache.ko",
                               "kernel/fs/netfs/netfs.ko"],
        "kernel/fs/fscache/fscache.ko": ["kernel/fs/netfs/netfs.ko"],
        "kernel/fs/netfs/netfs.ko": [],
        "kernel/net/9p/9pnet.ko": [],
        "kernel/net/can/can.ko": [],
        "kernel/net/can/can-raw.ko": ["kernel/net/can/can.ko"],
    }
    order = vm.module_load_order(deps, ["9p", "can_raw"])
    assert order.index("kernel/fs/netfs/netfs.ko") < order.index("kernel/fs/fscache/fscache.ko")
    assert order.index("kernel/fs/fscache/fscache.ko") < order.index("kernel/fs/9p/9p.ko")
    assert order.index("kernel/net/can/can.ko") < order.index("kernel/net/can/can-raw.ko")
    assert len(order) == len(set(order)) == 6
    with pytest.raises(vm.VmError):
        vm.module_load_order(deps, ["vcan"])


def test_cache_dir_env_override(monkeypatch, tmp_path):
    monkeypatch.setenv("ACLAMT_VM_CACHE", str(tmp_path / "c"))
    assert vm.cache_dir() == (tmp_path / "c").resolve()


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


def test_cli_rejects_both_scenario_and_command(capsys):
    with pytest.raises(SystemExit):
        vm.main(["--scenario", "x", "--", "true"])


def test_hil_run_command_uses_socketcan_and_this_python(tmp_path):
    cmd = vm.hil_run_command("upshift_1_2", tmp_path)
    assert cmd[0] == sys.executable and "socketcan" in cmd and "upshift_1_2" in cmd


def test_compare_frames_allows_interleaving_but_not_per_id_changes():
    from hil import vm
    bus = [(0.0, "vcan0", 0x10, b"\x01"), (0.1, "vcan0", 0xA0, b"\x02"), (0.2, "vcan0", 0x10, b"\x03")]
    # another receiver saw the two senders interleaved differently: the same capture
    assert vm.compare_frames(bus, [bus[1], bus[0], bus[2]]) == []
    # one identifier's own order changed, a payload differs, a frame is missing: all caught
    assert vm.compare_frames(bus, [bus[2], bus[1], bus[0]]) != []
    assert vm.compare_frames(bus, [bus[0], (0.1, "vcan0", 0xA0, b"\x09"), bus[2]]) != []
    errors = vm.compare_frames(bus, bus[:2])
    assert errors and "3 frames on the bus, 2 in the trace" in errors[0]
