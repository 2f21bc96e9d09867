"""The whole suite: it never writes into the user's output folder.

``hil run`` and the tools write into ``hil-out/`` of the checkout by default; a test
gives every run a directory of its own (``tmp_path``). The session fixture below
takes a listing of ``hil-out/`` (names, sizes, modification times) at the start and
fails the session's last test if it changed.
"""
from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
USER_OUT = ROOT / "hil-out"


def _listing(root: Path) -> dict[str, tuple[int, int]]:
    if not root.is_dir():
        return {}
    out = {}
    for p in root.rglob("*"):
        try:
            st = p.lstat()
        except OSError:
            continue
        out[str(p.relative_to(root))] = (st.st_size, st.st_mtime_ns)
    return out


@pytest.fixture(scope="session", autouse=True)
def user_output_untouched():
    before = _listing(USER_OUT)
    yield
    after = _listing(USER_OUT)
    changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
    assert not changed, (f"a test wrote into {USER_OUT} (the user's output folder): "
                         + ", ".join(changed[:10]) + (" ..." if len(changed) > 10 else ""))
