"""Seeding: one root seed, independent per-stage generators.

Each stochastic stage gets its own ``numpy.random.Generator`` derived from the root seed and the
stage's name through ``SeedSequence``, so adding a draw in one stage never shifts another stage's
stream. There is no global seeding anywhere in nrtool.
"""

from __future__ import annotations

import zlib

import numpy as np

__all__ = ["derive_seed", "make_rng", "stage_rng"]


def _name_key(name: str) -> int:
    # crc32 is stable across processes and Python versions (unlike hash()).
    return zlib.crc32(name.encode("utf-8"))


def make_rng(seed: int | np.random.SeedSequence | None) -> np.random.Generator:
    """Return a PCG64 generator for ``seed`` (None gives fresh OS entropy)."""
    return np.random.default_rng(seed)


def derive_seed(root: int, *names: str | int) -> int:
    """Derive a 63-bit integer seed for ``names`` (e.g. ``("emulate", "dvs")``) from ``root``."""
    key = [int(root) & 0xFFFFFFFFFFFFFFFF]
    key += [_name_key(n) if isinstance(n, str) else int(n) for n in names]
    ss = np.random.SeedSequence(key)
    return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def stage_rng(root: int, *names: str | int) -> np.random.Generator:
    """Return the generator of one stage: ``make_rng(derive_seed(root, *names))``."""
    return make_rng(derive_seed(root, *names))
