"""Micro-VM tests (real SocketCAN on vcan0 inside QEMU): marker `vm` and availability.

Select them with ``pytest -m vm``, leave them out with ``pytest -m "not vm"``.
In CI (the CI environment variable set) a VM that cannot start is a failure, never
a skip; elsewhere a missing host tool (qemu, busybox-static, ...) skips with the
apt packages to install.
"""
from __future__ import annotations

import os

import pytest


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "vm: boots the QEMU micro-VM with real SocketCAN vcan0 (slow: about 15 s a boot)")


@pytest.fixture(scope="session")
def vm_ready():
    """Tools checked, kernel fetched and initramfs built; skip (outside CI) or fail (in CI)."""
    from hil import vm

    try:
        vm.check_host_tools()
    except vm.VmError as e:
        if in_ci():
            pytest.fail(f"CI: the VM cannot start: {e}", pytrace=False)
        pytest.skip(f"VM tests need host tools: {e}")
    try:
        return vm.prepare(log=lambda msg: None)
    except vm.VmError as e:
        pytest.fail(f"the VM cannot be prepared: {e}", pytrace=False)
