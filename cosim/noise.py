"""Seeded white measurement noise, one sample per communication point."""

from __future__ import annotations

import numpy as np

from cosim.errors import ConfigError

__all__ = ["MeasurementNoise"]

_BLOCK = 10_000


class MeasurementNoise:
    """Gaussian samples of standard deviation ``std`` (m), drawn in blocks.

    ``sample(k)`` must be called with ``k = 0, 1, 2, ...`` in order (the master's and the
    plain loop's step index), so both get the same numbers for the same seed. Memory
    stays at one block, however long the run.
    """

    def __init__(self, std: float, seed: int) -> None:
        if not (std >= 0.0 and np.isfinite(std)):
            raise ConfigError(f"noise standard deviation {std!r} m is invalid: valid is [0, inf)")
        self.std = float(std)
        self._rng = np.random.default_rng(seed)
        self._base = 0
        self._block = self._draw()

    def _draw(self) -> list[float]:
        return self._rng.normal(0.0, self.std, _BLOCK).tolist()

    def sample(self, k: int) -> float:
        """Noise at step ``k`` (m)."""
        j = k - self._base
        if j >= _BLOCK:
            self._base += _BLOCK
            self._block = self._draw()
            j -= _BLOCK
        return self._block[j]
