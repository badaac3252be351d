"""Vectorised per-environment random streams.

Each environment of a batch owns one 64-bit SplitMix64 state, so the numbers an
environment draws depend only on its own seed, never on the batch it sits in or on
the batch size. That is what makes a seeded episode bit-identical whether it runs
alone (the PettingZoo wrapper, the runtime) or as one of 4096 (training).
"""

from __future__ import annotations

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_INV_2_53 = 1.0 / float(1 << 53)


class BatchRng:
    """One SplitMix64 stream per environment, drawn from all at once."""

    def __init__(self, seeds: np.ndarray | int, batch_size: int | None = None):
        seeds = np.atleast_1d(np.asarray(seeds, dtype=np.uint64))
        if batch_size is not None and seeds.size == 1:
            seeds = seeds.repeat(batch_size) + np.arange(batch_size, dtype=np.uint64)
        self.state = seeds.copy()
        # Decorrelate neighbouring seeds before the first draw.
        for _ in range(2):
            self._next()

    def reseed(self, rows: np.ndarray, seeds: np.ndarray) -> None:
        """Restart the streams of environments `rows` from `seeds` (one each), as a new BatchRng would."""
        self.state[rows] = BatchRng(seeds).state

    @property
    def batch_size(self) -> int:
        return self.state.size

    def _next(self) -> np.ndarray:
        with np.errstate(over="ignore"):
            self.state += _GOLDEN
            z = self.state.copy()
            z = (z ^ (z >> np.uint64(30))) * _M1
            z = (z ^ (z >> np.uint64(27))) * _M2
            return z ^ (z >> np.uint64(31))

    def uniform(self, *shape: int) -> np.ndarray:
        """Uniform numbers in [0, 1), shape (B, *shape)."""
        n = int(np.prod(shape)) if shape else 1
        out = np.empty((n, self.batch_size))
        for k in range(n):
            out[k] = (self._next() >> np.uint64(11)).astype(np.float64) * _INV_2_53
        return np.moveaxis(out, 0, -1).reshape((self.batch_size, *shape))

    def normal(self, *shape: int) -> np.ndarray:
        """Standard normal numbers (Box–Muller), shape (B, *shape)."""
        u1 = self.uniform(*shape)
        u2 = self.uniform(*shape)
        return np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2.0 * np.pi * u2)


def draw_episode_seed(generator: np.random.Generator) -> np.uint64:
    """The next episode's seed from an environment's seed stream (sim/env.py, the batched TorchRL env)."""
    return np.uint64(generator.integers(0, 2**63 - 1, dtype=np.int64))
