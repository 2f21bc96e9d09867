"""The TCU's non-volatile memory: one small JSON file, sections by owner.

    nvm = Nvm.open("tcu-nvm.json")      # missing: empty; corrupt or foreign: empty + problem
    data = nvm.section("dtc")            # a copy of the owner's dict ({} if none)
    nvm.write("dtc", data)               # atomic: temp file, fsync, os.replace, fsync dir

The file is ``{"format": "aclamt-tcu-nvm", "version": 1, "crc32": N, "sections": {...}}``;
``crc32`` is zlib's CRC-32 over the canonical JSON of ``sections`` (sorted keys, no
spaces), so a hand edit or a torn write that still parses is caught too. Owners:
``"dtc"`` (the fault memory, tcu/uds/dtc.py), ``"uds"`` (identification written by a
tester), ``"adaptation"`` (learned values, a later issue). An owner that reads its
section validates its own content.

A kill at any moment loses at most the update being written: the old file stays whole
until ``os.replace`` swaps in the new, complete and synced one. A file that cannot be
read as ours (not JSON, a wrong format or version tag, a CRC that does not match) gives
the defaults (no sections), ``problem`` says why in one line, and the next write
replaces it. No exception leaves this module on a bad file; a failed write (disk full,
read-only directory) is reported in ``write_error`` and the previous file stays.
Standard library only.
"""
from __future__ import annotations

import json
import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

FORMAT = "aclamt-tcu-nvm"
VERSION = 1
MAX_BYTES = 1 << 20
"""A file larger than this is not ours (the fault memory is a few kB)."""


def _canonical(sections: dict) -> bytes:
    return json.dumps(sections, sort_keys=True, separators=(",", ":")).encode("utf-8")


def crc32(sections: dict) -> int:
    return zlib.crc32(_canonical(sections)) & 0xFFFFFFFF


def encode(sections: dict) -> bytes:
    doc = {"format": FORMAT, "version": VERSION, "crc32": crc32(sections), "sections": sections}
    return (json.dumps(doc, sort_keys=True, indent=1) + "\n").encode("utf-8")


def decode(raw: bytes) -> dict:
    """The sections of a file's bytes; ValueError naming the first thing wrong."""
    if len(raw) > MAX_BYTES:
        raise ValueError(f"{len(raw)} bytes, more than an NVM file holds ({MAX_BYTES})")
    if not raw.strip():
        raise ValueError("empty file")
    try:
        doc = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"not JSON ({' '.join(str(e).split())[:80]})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise ValueError(f"not a TCU NVM file (format {found!r}, expected {FORMAT!r})")
    if doc.get("version") != VERSION:
        raise ValueError(f"version {doc.get('version')!r}, this TCU reads {VERSION}")
    sections = doc.get("sections")
    if not isinstance(sections, dict) or not all(isinstance(v, dict) for v in sections.values()):
        raise ValueError("sections is not a table of tables")
    want = doc.get("crc32")
    if not isinstance(want, int) or want != crc32(sections):
        raise ValueError(f"CRC mismatch (stored {want!r}, computed {crc32(sections)})")
    return sections


@dataclass
class Nvm:
    """The memory image of one NVM file (``path`` None: RAM only, nothing persists)."""
    path: Path | None = None
    sections: dict[str, dict] = field(default_factory=dict)
    problem: str | None = None       # why the file was not used (None: read fine or absent)
    write_error: str | None = None   # the last failed write, if any
    writes: int = 0

    @classmethod
    def open(cls, path: str | Path | None) -> "Nvm":
        if path is None:
            return cls()
        p = Path(path)
        nvm = cls(path=p)
        try:
            raw = p.read_bytes()
        except FileNotFoundError:
            return nvm                               # first power-up: the defaults
        except IsADirectoryError:
            nvm.problem = f"{p}: is a directory, not an NVM file"
            return nvm
        except OSError as e:
            nvm.problem = f"{p}: cannot read: {e.strerror or e}"
            return nvm
        try:
            nvm.sections = decode(raw)
        except ValueError as e:
            nvm.problem = f"{p}: {e}; using the defaults"
        return nvm

    def section(self, owner: str) -> dict:
        """A deep copy of the owner's section ({} if none)."""
        return json.loads(json.dumps(self.sections.get(owner, {})))

    def write(self, owner: str, data: dict | None) -> bool:
        """Replace (``None``: remove) the owner's section and write the file atomically;
        False (and ``write_error``) if the file could not be written."""
        if data is None:
            self.sections.pop(owner, None)
        else:
            self.sections[owner] = json.loads(json.dumps(data))   # JSON-clean, detached
        if self.path is None:
            return True
        try:
            write_atomic(self.path, encode(self.sections))
        except OSError as e:
            self.write_error = f"{self.path}: cannot write: {e.strerror or e}"
            return False
        self.write_error = None
        self.writes += 1
        return True


def write_atomic(path: Path, data: bytes, before_replace: Any = None) -> None:
    """Write ``data`` to a temporary file beside ``path``, fsync it, ``os.replace`` it over
    ``path`` and fsync the directory. ``before_replace`` (tests): called between the
    fsync and the replace, where a kill leaves the old file whole."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        view = memoryview(data)
        while view:
            n = os.write(fd, view)
            view = view[n:]
        os.fsync(fd)
    except BaseException:
        os.close(fd)
        _unlink(tmp)
        raise
    os.close(fd)
    if before_replace is not None:
        before_replace(tmp)
    try:
        os.replace(tmp, path)
    except BaseException:
        _unlink(tmp)
        raise
    try:
        dfd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


def _unlink(p: Path) -> None:
    try:
        os.unlink(p)
    except OSError:
        pass
