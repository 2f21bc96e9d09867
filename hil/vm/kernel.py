"""Debian's kernel for the micro-VM: fetch, unpack, depmod, and the module load order.

On first use the versioned package that ``linux-image-amd64`` depends on is fetched
(``apt-get download``), unpacked (``dpkg-deb -x``) and indexed (``depmod -b``); the
cache keeps only ``vmlinuz``, ``modules.dep`` and the modules asked for, in
``<cache>/<package>/`` with a ``ready`` file that records what is there.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from .host import VmError, cache_dir, locked, run_tool, which

KERNEL_META_PACKAGE = "linux-image-amd64"
# Modules the initramfs loads, in this order of targets; their dependencies are
# resolved from modules.dep and loaded first.  can-bcm is for python-can's
# socketcan send_periodic (broadcast manager).
DEFAULT_MODULES: tuple[str, ...] = (
    "virtio_pci", "9pnet_virtio", "9p",
    "can", "can-raw", "can-bcm", "can-dev", "vcan",
)


def resolve_kernel_package() -> str:
    """The versioned kernel package that linux-image-amd64 depends on (apt-cache, no network)."""
    override = os.environ.get("ACLAMT_VM_KERNEL_PKG")
    if override:
        return override
    r = subprocess.run(["apt-cache", "depends", KERNEL_META_PACKAGE],
                       capture_output=True, text=True)
    m = re.search(r"Depends:\s*(linux-image-\d\S*)", r.stdout or "")
    if r.returncode != 0 or not m:
        raise VmError(f"cannot resolve the kernel package from {KERNEL_META_PACKAGE} with apt-cache "
                      "(run: apt-get update)")
    return m.group(1)


def read_modules_dep(moddir: Path) -> dict[str, list[str]]:
    """depmod's modules.dep in ``moddir``: {module path: [dependency paths, nearest first]}."""
    deps = {}
    for line in (moddir / "modules.dep").read_text().splitlines():
        if ":" not in line:
            continue
        mod, rest = line.split(":", 1)
        deps[mod.strip()] = rest.split()
    return deps


def _modname(relpath: str) -> str:
    base = os.path.basename(relpath)
    for ext in (".ko", ".ko.xz", ".ko.zst", ".ko.gz"):
        if base.endswith(ext):
            base = base[: -len(ext)]
            break
    return base.replace("-", "_")


def module_load_order(deps: Mapping[str, Sequence[str]], targets: Iterable[str]) -> list[str]:
    """Relative module paths in load order (dependencies first) for the named targets."""
    by_name = {_modname(p): p for p in deps}
    order: list[str] = []
    seen: set[str] = set()

    def visit(path: str, stack: tuple[str, ...]) -> None:
        if path in seen:
            return
        if path in stack:
            raise VmError(f"module dependency cycle at {path}")
        # modules.dep lists every (transitive) dependency, nearest first: load them in reverse
        for dep in reversed(list(deps.get(path, ()))):
            visit(dep, stack + (path,))
        seen.add(path)
        order.append(path)

    for t in targets:
        p = by_name.get(t.replace("-", "_"))
        if p is None:
            raise VmError(f"kernel module {t} not found in modules.dep")
        visit(p, ())
    return order


def prepare_kernel(modules: Sequence[str] = DEFAULT_MODULES, cache: Path | None = None,
                   log=print) -> tuple[Path, str, list[str]]:
    """Kernel image, release and module load order, fetched into the cache on first use.

    Returns (kernel_dir, release, module_paths); kernel_dir holds ``vmlinuz`` and
    ``modules/<relative path>`` for every module in the order.
    """
    cache = cache or cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    pkg = _kernel_package(cache)
    kdir = cache / pkg
    want = list(modules)
    with locked(cache / ".lock"):
        ready = kdir / "ready"
        if ready.exists():
            info = json.loads(ready.read_text())
            order = _cached_order(kdir, want)
            if order is not None:
                return kdir, info["release"], order
            # keep what was cached and add what is asked for now
            want = list(dict.fromkeys(list(info.get("targets", [])) + want))
        log(f"[vm] fetching {pkg} into {cache} (first use) ...")
        order = _fetch_kernel(pkg, cache, kdir, want)
        info = json.loads((kdir / "ready").read_text())
        log(f"[vm] kernel {info['release']} ready ({len(order)} modules)")
        return kdir, info["release"], module_load_order(read_modules_dep(kdir), list(modules))


def _kernel_package(cache: Path) -> str:
    """The package to use: apt's answer, or offline the newest one the cache has ready."""
    try:
        return resolve_kernel_package()
    except VmError:
        cached = sorted(cache.glob("linux-image-*/ready"))
        if not cached:
            raise
        return cached[-1].parent.name


def _cached_order(kdir: Path, want: Sequence[str]) -> list[str] | None:
    """The load order of ``want`` when the cached kernel has every module of it, else None."""
    try:
        order = module_load_order(read_modules_dep(kdir), want)
    except (VmError, OSError):
        return None
    if all((kdir / "modules" / rel).exists() for rel in order):
        return order
    return None


def _fetch_kernel(pkg: str, cache: Path, kdir: Path, want: Sequence[str]) -> list[str]:
    """Download and unpack ``pkg``, keep vmlinuz and the modules of ``want`` in ``kdir``
    (replaced atomically, with its ``ready`` file); returns their load order."""
    tmp = Path(tempfile.mkdtemp(prefix="fetch-", dir=cache))
    try:
        deb = _download(pkg, tmp)
        root = tmp / "x"
        release, vmlinuz, moddir = _unpack(pkg, deb, root)
        order = module_load_order(read_modules_dep(moddir), want)
        new = cache / f".{pkg}.new"
        shutil.rmtree(new, ignore_errors=True)
        (new / "modules").mkdir(parents=True)
        shutil.copy2(vmlinuz, new / "vmlinuz")
        for rel in order:
            dst = new / "modules" / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            src = moddir / rel
            if src.suffix != ".ko":
                raise VmError(f"compressed module {rel}: busybox insmod needs plain .ko")
            shutil.copy2(src, dst)
        shutil.copy2(moddir / "modules.dep", new / "modules.dep")
        (new / "ready").write_text(json.dumps(
            {"package": pkg, "release": release, "targets": list(want), "order": order,
             "deb": deb.name}, indent=1))
        shutil.rmtree(kdir, ignore_errors=True)
        new.rename(kdir)
        return order
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _download(pkg: str, into: Path) -> Path:
    """``apt-get download pkg`` into the folder ``into``: the .deb."""
    try:
        run_tool(["apt-get", "download", "-q", pkg], f"apt-get download {pkg}", cwd=into)
    except VmError as e:
        raise VmError(f"{e} (stale apt lists? run: apt-get update)") from None
    debs = sorted(into.glob("*.deb"))
    if not debs:
        raise VmError(f"apt-get download {pkg} produced no .deb")
    return debs[0]


def _unpack(pkg: str, deb: Path, root: Path) -> tuple[str, Path, Path]:
    """``dpkg-deb -x`` and ``depmod -b``: (release, vmlinuz path, modules folder)."""
    run_tool(["dpkg-deb", "-x", str(deb), str(root)], "dpkg-deb -x")
    mods_root = root / "lib" / "modules"
    if not mods_root.is_dir():
        mods_root = root / "usr" / "lib" / "modules"
    releases = sorted(p.name for p in mods_root.iterdir() if p.is_dir())
    if not releases:
        raise VmError(f"{pkg} carries no lib/modules/<release>")
    release = releases[-1]
    vmlinuz = root / "boot" / f"vmlinuz-{release}"
    if not vmlinuz.exists():
        raise VmError(f"{pkg} carries no boot/vmlinuz-{release}")
    run_tool([which("depmod"), "-b", str(root), release], "depmod")
    return release, vmlinuz, mods_root / release
