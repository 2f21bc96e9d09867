"""The micro-VM's host checks and kernel (hil/vm/host.py, hil/vm/kernel.py): fast, no VM."""
from __future__ import annotations

import pytest

from hil.vm import host, kernel
from hil.vm.host import VmError


def test_missing_tool_names_the_apt_package(monkeypatch):
    monkeypatch.setitem(host.HOST_TOOLS, "no-such-tool-for-aclamt", "some-debian-package")
    with pytest.raises(VmError) as e:
        host.check_host_tools()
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
    order = kernel.module_load_order(deps, ["9p", "can_raw"])
    assert order.index("kernel/fs/netfs/netfs.ko") < order.index("kernel/fs/fscache/fscache.ko")
    assert order.index("kernel/fs/fscache/fscache.ko") < order.index("kernel/fs/9p/9p.ko")
    assert order.index("kernel/net/can/can.ko") < order.index("kernel/net/can/can-raw.ko")
    assert len(order) == len(set(order)) == 6
    with pytest.raises(VmError):
        kernel.module_load_order(deps, ["vcan"])


def test_module_dependency_cycle_is_refused():
    deps = {"a.ko": ["b.ko"], "b.ko": ["a.ko"]}
    with pytest.raises(VmError, match="cycle"):
        kernel.module_load_order(deps, ["a"])


def test_modules_dep_is_read_and_a_cached_kernel_is_reused(tmp_path):
    """A kernel folder whose ready file and modules are there is used as it is: no fetch."""
    kdir = tmp_path / "linux-image-9.9.9-test"
    (kdir / "modules" / "kernel/net/can").mkdir(parents=True)
    (kdir / "modules.dep").write_text("kernel/net/can/can.ko:\n"
                                      "kernel/net/can/can-raw.ko: kernel/net/can/can.ko\n")
    (kdir / "modules" / "kernel/net/can/can.ko").write_bytes(b"")
    assert kernel.read_modules_dep(kdir) == {"kernel/net/can/can.ko": [],
                                             "kernel/net/can/can-raw.ko": ["kernel/net/can/can.ko"]}
    # can-raw's file is missing: the cached kernel does not have what is asked for
    assert kernel._cached_order(kdir, ["can-raw"]) is None
    (kdir / "modules" / "kernel/net/can/can-raw.ko").write_bytes(b"")
    assert kernel._cached_order(kdir, ["can-raw"]) == ["kernel/net/can/can.ko",
                                                       "kernel/net/can/can-raw.ko"]


def test_offline_falls_back_to_the_newest_cached_kernel(monkeypatch, tmp_path):
    def no_apt():
        raise VmError("cannot resolve")
    monkeypatch.setattr(kernel, "resolve_kernel_package", no_apt)
    with pytest.raises(VmError):
        kernel._kernel_package(tmp_path)
    for name in ("linux-image-6.1.0-1-amd64", "linux-image-6.1.0-9-amd64"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "ready").write_text("{}")
    assert kernel._kernel_package(tmp_path) == "linux-image-6.1.0-9-amd64"


def test_cache_dir_env_override(monkeypatch, tmp_path):
    monkeypatch.setenv("ACLAMT_VM_CACHE", str(tmp_path / "c"))
    assert host.cache_dir() == (tmp_path / "c").resolve()


def test_static_elf_detection(tmp_path):
    text = tmp_path / "script"
    text.write_text("#!/bin/sh\n")
    assert not host.is_static_elf(str(text))
    assert not host.is_static_elf(str(tmp_path / "absent"))
    import sys
    assert not host.is_static_elf(sys.executable)  # a dynamic ELF: it has a PT_INTERP
