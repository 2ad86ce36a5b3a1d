"""Counter-based random numbers: a value per (seed, stream, index), independent of chunking.

The LiDAR draws its noise and dropouts per ray index, so casting the scan in chunks of any size
gives bit-identical points. Random streams for whole-scene choices use
:func:`stream_rng` (a NumPy generator seeded by ``(seed, stream)``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

_M64 = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15
_C1 = np.uint64(0xBF58476D1CE4E5B9)
_C2 = np.uint64(0x94D049BB133111EB)

STREAM_TEXTURE = 1
STREAM_CAMERAS = 2
STREAM_PHOTO_CLOUD = 3
STREAM_TRANSFORM = 4
STREAM_LIDAR = 5


def _mix_int(x: int) -> int:
    x = (x + _GOLDEN) & _M64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _M64
    return x ^ (x >> 31)


def stream_rng(seed: int, *keys: int) -> np.random.Generator:
    """A NumPy generator for one purpose (``keys``) of a scene with ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([seed, *keys]))


def hash_uniform(
    seed: int, keys: tuple[int, ...], index: NDArray[np.integer]
) -> NDArray[np.float64]:
    """Uniform values in (0, 1), one per ``index`` (N,), a pure function of seed/keys/index."""
    key = _mix_int(seed)
    for k in keys:
        key = _mix_int(key ^ k)
    z = np.asarray(index, dtype=np.uint64) * np.uint64(_GOLDEN) + np.uint64(key)
    z ^= z >> np.uint64(30)
    z *= _C1
    z ^= z >> np.uint64(27)
    z *= _C2
    z ^= z >> np.uint64(31)
    return ((z >> np.uint64(11)).astype(np.float64) + 0.5) * (1.0 / (1 << 53))


def hash_normal(
    seed: int, keys: tuple[int, ...], index: NDArray[np.integer]
) -> NDArray[np.float64]:
    """Standard normal values, one per ``index`` (N,) (Box–Muller on two hashed uniforms)."""
    u1 = hash_uniform(seed, (*keys, 0x6E31), index)
    u2 = hash_uniform(seed, (*keys, 0x6E32), index)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)
