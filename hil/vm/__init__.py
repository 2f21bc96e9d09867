"""Real SocketCAN without a CAN kernel: run a command inside a QEMU micro-VM on vcan0.

The host's kernel has no AF_CAN, but Debian's kernel package carries can.ko, vcan.ko
and friends.  This package

1. checks the host tools it needs (``host.py``; it installs nothing, ``tools/ci_apt.sh``
   does),
2. on first use fetches the Debian kernel package that ``linux-image-amd64`` depends
   on (``apt-get download``), unpacks it (``dpkg-deb -x``) and keeps only the kernel
   image and the modules it needs in a cache folder outside git
   (``$ACLAMT_VM_CACHE``, default ``~/.cache/aclamt-vm``) (``kernel.py``),
3. builds a busybox initramfs (busybox-static, cpio) whose init insmods the
   virtio/9p/CAN module chain (order from ``depmod``'s modules.dep), mounts the host
   root over 9p, creates and raises ``vcan0`` and chroots into the host root
   (``initramfs.py``),
4. boots ``qemu-system-x86_64`` (TCG, ``-cpu max``), and inside runs the given
   command in the repository with the host's own Python (``sys.executable``) while
   the real ``candump -L vcan0`` captures the bus to ``OUT/candump.log`` (``run.py``;
   the console's marks in ``console.py``),
5. brings back, in the host folder OUT (the same filesystem, shared over 9p):
   ``candump.log``, ``vm-command.log`` (the command's stdout+stderr),
   ``vm-console.log`` (the whole serial console, always), ``vm-exit-code``,
   ``vm-run.json`` (timings and outcome) and ``vm-run.sh`` (the script the VM ran),
6. checks what the bus carried against the DBC (``buslog.py``).

Library::

    from hil.vm import vm_run
    rc = vm_run([sys.executable, "tools/vm_smoke.py", "run", "--out", out], out, timeout_s=600)

CLI (``hil.vm.main(argv)``, ``cli.py``)::

    python -m hil vm-run --out OUT [--timeout S] -- CMD ARGS...
    python -m hil vm-run --out OUT                 # default workload: tools/vm_smoke.py
    python -m hil vm-run --prepare                 # only fetch the kernel, build the initramfs

(``python -m hil.vm`` is the same.) Return value / exit status: the command's exit code
when the VM ran it to the end; otherwise non-zero: 124 after the hard timeout (the VM
is killed), 125 when the VM failed before or around the command (module load, 9p
mount, vcan0, candump ...). ``vm-run.json`` says which, and why.
"""
from __future__ import annotations

from .buslog import check_bus_log, compare_frames, e2e_data_id, read_candump_log
from .cli import main
from .console import MARK, MARK_FAIL
from .host import HOST_TOOLS, VmError, cache_dir, check_host_tools, missing_host_tools
from .initramfs import INIT_SCRIPT, build_initramfs
from .kernel import (DEFAULT_MODULES, KERNEL_META_PACKAGE, module_load_order, prepare_kernel,
                     resolve_kernel_package)
from .run import (RC_TIMEOUT, RC_VM_FAILURE, REPO_ROOT, RUN_SCRIPT, SMOKE_SCRIPT, VmResult,
                  hil_run_command, prepare, smoke_command, vm_run, vm_run_result)

__all__ = [
    "DEFAULT_MODULES", "HOST_TOOLS", "INIT_SCRIPT", "KERNEL_META_PACKAGE", "MARK", "MARK_FAIL",
    "RC_TIMEOUT", "RC_VM_FAILURE", "REPO_ROOT", "RUN_SCRIPT", "SMOKE_SCRIPT", "VmError",
    "VmResult", "build_initramfs", "cache_dir", "check_bus_log", "check_host_tools",
    "compare_frames", "e2e_data_id", "hil_run_command", "main", "missing_host_tools",
    "module_load_order", "prepare", "prepare_kernel", "read_candump_log",
    "resolve_kernel_package", "smoke_command", "vm_run", "vm_run_result",
]
