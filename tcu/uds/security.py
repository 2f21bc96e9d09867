"""SecurityAccess (0x27) level 1: seed and key, an attempt counter and a delay.

requestSeed (0x01) answers a 4-byte seed (zero if already unlocked); sendKey (0x02)
checks ``key_of(seed)``. ``MAX_ATTEMPTS`` wrong keys in a row answer NRC 0x36 and lock
the level for ``DELAY_S`` of the node's clock, during which requestSeed answers 0x37;
the same delay runs after every power-up (ISO 14229-1 9.4: against a reset to get more
guesses). The failed-attempt count persists in the NVM section "uds". A seed is good for
one sendKey. Standard library only.

The key function is this project's (a real ECU's is the OEM's secret); the tester
(tools/diag.py) holds the same. It is no protection against anyone who reads this file,
only the gate the protocol asks for.
"""
from __future__ import annotations

import random

SECRET = 0x5A3C96E1
MAX_ATTEMPTS = 3
DELAY_S = 10.0
SEED_BYTES = 4


def key_of(seed: bytes) -> bytes:
    """The key for ``seed`` (4 bytes): rotate-xor-add over 32 bits."""
    s = int.from_bytes(seed, "big")
    x = (s ^ SECRET) & 0xFFFFFFFF
    x = ((x << 7) | (x >> 25)) & 0xFFFFFFFF
    x = (x + 0x1D3A5E71) & 0xFFFFFFFF
    return x.to_bytes(4, "big")


class SecurityAccess:
    """One level's state. ``now`` is the node's clock (simulated time in lockstep)."""

    def __init__(self, failed_attempts: int = 0, now: float = 0.0, rng: random.Random | None = None):
        self.rng = rng if rng is not None else random.Random()
        self.unlocked = False
        self.failed = max(0, min(255, int(failed_attempts)))
        self.seed: bytes | None = None
        # a power-up with attempts spent waits the delay before the next guess
        self.locked_until = now + DELAY_S if self.failed >= MAX_ATTEMPTS else None
        self.changed = False          # the persistent count changed (caller writes NVM)

    def lock(self) -> None:
        """Session change, reset: locked again, any seed forgotten."""
        self.unlocked = False
        self.seed = None

    def request_seed(self, now: float) -> tuple[int, bytes]:
        """(0, seed) or (NRC, b"")."""
        if self.locked_until is not None and now < self.locked_until:
            return 0x37, b""
        if self.unlocked:
            return 0, bytes(SEED_BYTES)
        seed = b"\x00" * SEED_BYTES
        while not any(seed) or seed == b"\xff" * SEED_BYTES:
            seed = self.rng.getrandbits(8 * SEED_BYTES).to_bytes(SEED_BYTES, "big")
        self.seed = seed
        return 0, seed

    def send_key(self, key: bytes, now: float) -> int:
        """0 (unlocked) or the NRC."""
        if self.locked_until is not None and now < self.locked_until:
            return 0x37
        if self.seed is None:
            return 0x24                           # sendKey without a seed
        seed, self.seed = self.seed, None
        if len(key) != SEED_BYTES:
            return 0x13
        if key == key_of(seed):
            self.unlocked = True
            if self.failed:
                self.failed, self.changed = 0, True
            self.locked_until = None
            return 0
        self.failed = min(255, self.failed + 1)
        self.changed = True
        if self.failed >= MAX_ATTEMPTS:
            self.locked_until = now + DELAY_S
            return 0x36
        return 0x35
