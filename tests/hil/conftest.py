"""Shared helpers of the HIL tests."""
from __future__ import annotations

import importlib.util

import pytest


def _have(mod: str) -> bool:
    try:
        return importlib.util.find_spec(mod) is not None
    except ModuleNotFoundError:
        return False


HAVE_LOOP = all(_have(m) for m in ("plant.model", "tcu.core", "tcu.adapter", "dbc.codec"))
needs_loop = pytest.mark.skipif(not HAVE_LOOP, reason="plant model, TCU core/adapter or codec not in the tree yet")
