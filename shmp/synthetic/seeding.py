"""Seeds of the synthetic dataset: every random draw from ``(seed, names...)``.

A draw never depends on the order of rendering, so frames can be rendered in
any order and in parallel with the same bytes.
"""

from __future__ import annotations

import zlib

import numpy as np

__all__ = ["rng_for"]


def rng_for(seed: int, *names) -> np.random.Generator:
    """A generator seeded by the dataset seed and a path of names/numbers (order-free)."""
    words = [int(seed) & 0xFFFFFFFF] + [zlib.crc32(str(n).encode()) for n in names]
    return np.random.default_rng(np.random.SeedSequence(words))
