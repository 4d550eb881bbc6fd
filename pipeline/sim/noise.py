"""Counter-based random numbers: a value depends only on (episode seed, counter, channel).

So a batch of N episodes draws exactly what N single runs draw, in any order and at any batch size, without one
generator object per episode in the physics loop. SplitMix64 finaliser as the hash (Steele et al., 2014).
"""

from __future__ import annotations

import numpy as np

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLD = np.uint64(0x9E3779B97F4A7C15)


def _mix(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def uniform(seeds: np.ndarray, counter: int | np.ndarray, n: int, stream: int = 0) -> np.ndarray:
    """Uniform floats in (0, 1), shape ``(len(seeds), n)``, for one counter value (scalar or per episode)."""
    with np.errstate(over="ignore"):
        base = _mix(seeds.astype(np.uint64) * _GOLD + np.uint64(stream) * np.uint64(0xD1B54A32D192ED03))
        ctr = np.broadcast_to(np.asarray(counter, dtype=np.uint64), seeds.shape)[:, None]
        z = base[:, None] + (ctr * np.uint64(n) + np.arange(n, dtype=np.uint64)) * _GOLD
        bits = _mix(z) >> np.uint64(11)
    return (bits.astype(np.float64) + 0.5) / float(1 << 53)


def normal(seeds: np.ndarray, counter: int | np.ndarray, n: int, stream: int = 0) -> np.ndarray:
    """Standard normal floats, shape ``(len(seeds), n)`` (Box–Muller on two counter-based uniforms)."""
    u1 = uniform(seeds, 2 * counter, n, stream)
    u2 = uniform(seeds, 2 * counter + 1, n, stream)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


def integers(seeds: np.ndarray, counter: int | np.ndarray, n: int, high: int, stream: int = 0) -> np.ndarray:
    """Uniform integers in ``[0, high)``, shape ``(len(seeds), n)``."""
    return np.minimum((uniform(seeds, counter, n, stream) * high).astype(np.int64), high - 1)
