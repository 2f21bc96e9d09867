"""The bench's seed & key: UNLOCK's key is the first 4 bytes of SHA-256 over a shared
secret, the resource byte and the seed. A bench lock (it keeps a script from calibrating
by accident), not security: the secret is in this file. The master side uses the same
function (pyxcp: ``General.seed_n_key_function = tcu.xcp.seedkey.key_from_seed``).
"""
from __future__ import annotations

import hashlib

SECRET = b"aclamt-tcu-xcp-bench"
KEY_LENGTH = 4


def key_from_seed(resource: int, seed: bytes) -> bytes:
    """The key that unlocks ``resource`` (XCP resource bit: 0x01 CAL/PAG, 0x04 DAQ) for ``seed``."""
    return hashlib.sha256(SECRET + bytes((resource & 0xFF,)) + bytes(seed)).digest()[:KEY_LENGTH]
