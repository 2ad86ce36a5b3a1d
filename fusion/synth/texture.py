"""Procedural solid textures: colour as a deterministic function of the 3D surface point.

Each part of the scene has a material (a palette of base, dark-spot and light-spot colours and
a frequency scale). Its colour at a point is its base colour modulated by multi-octave value
noise, overlaid with sharp-edged dark and light spots (thresholded noise) that give SIFT many
stable features. The noise is trilinear interpolation in periodic random lattices (one
64³ table per octave, rotated and shifted per part), evaluated with
:func:`scipy.ndimage.map_coordinates`, so no UV maps are needed and every sample costs one
lookup per octave. Everything is vectorised and depends only on the seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from fusion.geometry import random_rotation
from fusion.synth.spec import TextureSpec

F32 = NDArray[np.float32]

_TABLE = 64
_OBJECT_FREQ = 1.6
_PART_SHIFT_M = 100.0
_THREADS = 2
_THREAD_MIN = 200_000

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Material:
    """A palette: base, dark-spot and light-spot colours (linear 0..1) and a frequency scale."""

    base: RGB
    dark: RGB
    light: RGB
    frequency_scale: float = 1.0


MATERIALS: dict[str, Material] = {
    "ground": Material((0.46, 0.44, 0.38), (0.18, 0.2, 0.16), (0.72, 0.7, 0.6), 0.8),
    "floor": Material((0.62, 0.47, 0.33), (0.26, 0.16, 0.1), (0.88, 0.78, 0.62)),
    "wall": Material((0.78, 0.74, 0.66), (0.22, 0.28, 0.46), (0.97, 0.94, 0.86)),
    "ceiling": Material((0.86, 0.86, 0.83), (0.42, 0.4, 0.36), (1.0, 1.0, 0.98)),
    "wood": Material((0.56, 0.36, 0.2), (0.22, 0.12, 0.06), (0.84, 0.64, 0.42), _OBJECT_FREQ),
    "metal": Material((0.42, 0.44, 0.47), (0.12, 0.12, 0.14), (0.78, 0.8, 0.82), _OBJECT_FREQ),
    "stone": Material((0.62, 0.6, 0.56), (0.28, 0.26, 0.24), (0.9, 0.88, 0.82), _OBJECT_FREQ),
    "bronze": Material((0.55, 0.42, 0.22), (0.12, 0.3, 0.24), (0.92, 0.8, 0.5), _OBJECT_FREQ),
    "crate": Material((0.68, 0.3, 0.22), (0.18, 0.1, 0.3), (0.96, 0.82, 0.32), _OBJECT_FREQ),
}
"""The materials parts can have, by name."""


@dataclass(frozen=True)
class SolidTexture:
    """A seeded solid texture over a fixed list of parts.

    Attributes:
        tables: (L, 64, 64, 64) float32 random lattices in [0, 1), one per octave.
        matrices: (L, 3, 3) float32 per-octave lattice transform (rotation × frequency in
            cycles per metre).
        shifts: (L, 3) float32 per-octave lattice shift, cells.
        part_scale: (P,) float32 frequency scale per part.
        part_shift: (P, 3) float32 per-part shift applied before the octave transforms, m.
        weights: (L,) float32 octave amplitudes (sum 1).
        base: (P, 3) float32 base colours.
        dark: (P, 3) float32 dark-spot colours.
        light: (P, 3) float32 light-spot colours.
        contrast: strength of the noise modulation.
        fbm_mean: mean of the octave sum (from a sample), for normalisation.
        fbm_std: standard deviation of the octave sum.
        dark_threshold: dark spots where the dark-spot octave exceeds this.
        light_threshold: light spots where the light-spot octave is below this.
    """

    tables: F32
    matrices: F32
    shifts: F32
    part_scale: F32
    part_shift: F32
    weights: F32
    base: F32
    dark: F32
    light: F32
    contrast: float
    fbm_mean: float
    fbm_std: float
    dark_threshold: float
    light_threshold: float

    @property
    def octaves(self) -> int:
        """Number of noise octaves L."""
        return int(self.tables.shape[0])

    def _layers(self, xyz: NDArray[np.floating], part: NDArray[np.integer]) -> list[F32]:
        p = np.asarray(part, dtype=np.intp)
        q = np.asarray(xyz, dtype=np.float32) * self.part_scale[p][:, None]
        q += self.part_shift[p]
        qt = np.ascontiguousarray(q.T)

        def octave(j: int) -> F32:
            # (3, N) lattice coordinates, element-wise (BLAS results could depend on N)
            m, c = self.matrices[j], self.shifts[j]
            coords = np.empty_like(qt)
            for r in range(3):
                coords[r] = m[r, 0] * qt[0] + m[r, 1] * qt[1] + m[r, 2] * qt[2] + c[r]
            return ndimage.map_coordinates(
                self.tables[j], coords, order=1, mode="grid-wrap", prefilter=False
            )

        if len(p) < _THREAD_MIN or self.octaves == 1:
            return [octave(j) for j in range(self.octaves)]
        with ThreadPoolExecutor(max_workers=min(self.octaves, _THREADS)) as pool:
            return list(pool.map(octave, range(self.octaves)))

    def colour(self, xyz: NDArray[np.floating], part: NDArray[np.integer]) -> F32:
        """Colour (N, 3) float32 in [0, 1] at (N, 3) lidar_local points of parts ``part`` (N,)."""
        n = len(part)
        if n == 0:
            return np.empty((0, 3), dtype=np.float32)
        layers = self._layers(xyz, part)
        fbm = np.zeros(n, dtype=np.float32)
        for w, v in zip(self.weights, layers):
            fbm += w * v
        z = (fbm - self.fbm_mean) / self.fbm_std
        gain = np.clip(1.0 + self.contrast * 0.45 * z, 0.15, 1.85).astype(np.float32)
        p = np.asarray(part, dtype=np.intp)
        rgb = self.base[p] * gain[:, None]
        dark = layers[min(1, self.octaves - 1)] > self.dark_threshold
        light = layers[-1] < self.light_threshold
        rgb[light] = self.light[p[light]] * (0.85 + 0.3 * layers[0][light, None])
        rgb[dark] = self.dark[p[dark]] * (0.7 + 0.6 * layers[0][dark, None])
        return np.clip(rgb, 0.0, 1.0, out=rgb)

    def luminance(self, xyz: NDArray[np.floating], part: NDArray[np.integer]) -> F32:
        """Brightness (N,) float32 in [0, 1] (Rec. 709 luma of :meth:`colour`)."""
        return luma(self.colour(xyz, part))


def _octave_sample(table: F32, rng: np.random.Generator, n: int = 200_000) -> F32:
    coords = (rng.random((3, n)) * _TABLE).astype(np.float32)
    return ndimage.map_coordinates(table, coords, order=1, mode="grid-wrap", prefilter=False)


def make_texture(
    materials: Sequence[str], spec: TextureSpec, rng: np.random.Generator
) -> SolidTexture:
    """Build the texture for parts with the given ``materials`` (keys of :data:`MATERIALS`).

    Args:
        materials: one material name per part, in part order.
        spec: frequencies, octaves, contrast and spot coverage.
        rng: the texture's own random stream (fixes lattices, shifts and colour jitter).

    Raises:
        KeyError: an unknown material.
    """
    L, P = spec.octaves, len(materials)
    tables = rng.random((L, _TABLE, _TABLE, _TABLE), dtype=np.float32)
    octave_freq = spec.frequency * spec.lacunarity ** np.arange(L)
    matrices = np.stack([random_rotation(rng) * f for f in octave_freq]).astype(np.float32)
    shifts = (rng.random((L, 3)) * _TABLE).astype(np.float32)
    part_scale = np.array([MATERIALS[m].frequency_scale for m in materials], dtype=np.float32)
    part_shift = (rng.random((P, 3)) * _PART_SHIFT_M).astype(np.float32)
    weights = 0.55 ** np.arange(L)
    weights = (weights / weights.sum()).astype(np.float32)
    jitter = 1.0 + 0.08 * rng.uniform(-1.0, 1.0, size=(P, 3))

    def palette(which: str) -> F32:
        colours = np.array([getattr(MATERIALS[m], which) for m in materials], dtype=np.float64)
        return np.clip(colours * jitter, 0.0, 1.0).astype(np.float32)

    samples = [_octave_sample(tables[j], rng) for j in range(L)]
    fbm = sum((w * s for w, s in zip(weights, samples)), np.zeros_like(samples[0]))
    half = spec.spots / 2
    return SolidTexture(
        tables=tables,
        matrices=matrices,
        shifts=shifts,
        part_scale=part_scale,
        part_shift=part_shift,
        weights=weights,
        base=palette("base"),
        dark=palette("dark"),
        light=palette("light"),
        contrast=spec.contrast,
        fbm_mean=float(fbm.mean()),
        fbm_std=float(max(fbm.std(), 1e-6)),
        dark_threshold=float(np.quantile(samples[min(1, L - 1)], 1.0 - half)) if half else 2.0,
        light_threshold=float(np.quantile(samples[-1], half)) if half else -1.0,
    )


def luma(rgb: F32) -> F32:
    """Rec. 709 luma (N,) of (N, 3) colours (element-wise, so independent of batching)."""
    return (0.2126 * rgb[:, 0] + 0.7152 * rgb[:, 1] + 0.0722 * rgb[:, 2]).astype(np.float32)
