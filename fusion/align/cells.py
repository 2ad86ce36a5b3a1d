"""One sort per chunk: voxel occupancy and exact integer moments of grid cells, mergeable.

Each point gets a packed int64 key ``[cell x | cell y | cell z | voxel in cell | offset in
voxel]`` (cells ``cell_voxels`` voxels wide, a power of two). Sorting the keys once groups the
points by cell and, inside a cell, by voxel. From the sorted keys, per cell:

* the number of **occupied voxels** (every point is voxelised; cells with too few occupied
  voxels are not trusted);
* the **moments** (count, sums, sums of products) of the points inside the cell's inscribed
  sphere, exact in int64 from the points' integer offsets to the cell centre: no float
  round-off however large the georeferenced coordinates. The sphere is an isotropic
  neighbourhood: a cube would tilt the normals of noisy oblique walls towards the grid axes.

Every chunk uses one grid anchored at the file's minimum, and cells carry a global key, so the
moments of chunks are simply added (:func:`merge_moments`): a cell whose points lie in several
chunks (a seam, or a surface scanned from several stations) gets exactly the plane it would get
from a single batch. Only voxel occupancy is summed over chunks rather than united.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

I64 = NDArray[np.int64]
_MOMENTS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
_KEY_BITS = 21
_KEY_BIAS = 1 << (_KEY_BITS - 1)


@dataclass(frozen=True)
class CellMoments:
    """Per-cell statistics (cells with at least one point), keyed globally.

    Attributes:
        keys: (c,) global cell keys (sorted, unique).
        points: (c,) points inside each cell's sphere.
        voxels: (c,) occupied voxels per cell (whole cell).
        sums: (c, 3) int64 sums of the points' doubled offsets to the cell centre (file units).
        second: (c, 6) int64 sums of products xx, xy, xz, yy, yz, zz of those offsets.
    """

    keys: I64
    points: I64
    voxels: I64
    sums: I64
    second: I64

    @staticmethod
    def empty() -> CellMoments:
        """No cells."""
        z = np.zeros(0, np.int64)
        return CellMoments(z, z, z, np.zeros((0, 3), np.int64), np.zeros((0, 6), np.int64))

    def __len__(self) -> int:
        return len(self.keys)


def _bits(n: int) -> int:
    return max(1, int(n).bit_length())


def grid_base(
    xyz_int: NDArray[np.int32], cu: int, origin: Sequence[int]
) -> tuple[list[int], list[int]]:
    """Where this chunk's local cell 0 starts (per axis), and its global cell index.

    The grid is anchored at ``origin`` (one point of the file, the same for every chunk)
    minus half a cell — a plane at the file's minimum (a floor, an outer wall of an
    axis-aligned building) then crosses cells through their centres — and the local grid
    starts at the whole cell just below this chunk's minimum, which keeps the keys short.
    """
    base, first = [], []
    for k in range(3):
        anchor = int(origin[k]) - cu // 2
        m = (int(xyz_int[k].min()) - anchor) // cu
        base.append(anchor + m * cu)
        first.append(m)
    return base, first


def _global_keys(cells: Sequence[I64], first: Sequence[int]) -> I64:
    g = [np.asarray(c, np.int64) + f + _KEY_BIAS for c, f in zip(cells, first, strict=True)]
    if any(int(a.min(initial=0)) < 0 or int(a.max(initial=0)) >= 1 << _KEY_BITS for a in g):
        raise ValueError("the cloud spans more cells than the global cell key can hold")
    return (g[0] << (2 * _KEY_BITS)) | (g[1] << _KEY_BITS) | g[2]


def cell_moments(
    xyz_int: NDArray[np.int32], voxel_units: int, cell_voxels: int, origin: Sequence[int]
) -> CellMoments:
    """Group integer points into cells; compute their voxel occupancy and moments.

    Args:
        xyz_int: (3, n) int32 LAS coordinates, one contiguous row per axis.
        voxel_units: voxel edge in file units (e.g. 20 = 2 cm at 1 mm scale), integer ≥ 1.
        cell_voxels: cell edge in voxels, a power of two (32 → 64 cm cells of 2 cm voxels).
        origin: (3,) integer anchor of the grid shared by all chunks (see :func:`grid_base`).
    """
    if cell_voxels < 1 or cell_voxels & (cell_voxels - 1):
        raise ValueError(f"cell_voxels must be a power of two, got {cell_voxels}")
    if xyz_int.ndim != 2 or xyz_int.shape[0] != 3:
        raise ValueError(f"xyz_int must be (3, n), got {xyz_int.shape}")
    n = xyz_int.shape[1]
    if n == 0:
        return CellMoments.empty()
    vu = int(voxel_units)
    cu = vu * cell_voxels
    if 3 * cu * cu >= 2**31:
        raise ValueError(f"a cell of {cu} file units is too large for int32 moments")
    sb = (cell_voxels - 1).bit_length()  # bits of the voxel index inside a cell, per axis
    wb = max(1, (vu - 1).bit_length())  # bits of the offset inside a voxel, per axis
    base, first = grid_base(xyz_int, cu, origin)
    rels = [xyz_int[k] - base[k] for k in range(3)]
    cells = [r // cu for r in rels]
    cb = [_bits(int(c.max(initial=0))) for c in cells]
    low = 3 * (sb + wb)  # bits of the in-cell code: voxel x y z, then offset x y z in voxel
    if sum(cb) + low > 63 or sum(cb) > 31:
        return _cell_moments_wide(xyz_int, vu, cell_voxels, base, first)
    # key = [cell x | cell y | cell z | voxel x y z in cell | offset x y z in voxel], built in
    # int32 halves (cell code, in-cell code) and joined once in int64.
    cell_code = cells[0] << (cb[1] + cb[2])
    cell_code |= cells[1] << cb[2]
    cell_code |= cells[2]
    local = np.zeros(n, dtype=np.int32)
    for k in range(3):
        rel = rels[k]
        rel -= cells[k] * cu  # offset inside the cell, 0 .. cu-1
        v = rel // vu
        rel -= v * vu  # offset inside the voxel, 0 .. vu-1
        v <<= low - (k + 1) * sb
        local |= v
        rel <<= 3 * wb - (k + 1) * wb
        local |= rel
    del cells, rels
    key = cell_code.astype(np.int64)
    key <<= low
    key |= local
    del cell_code, local
    key.sort()
    cell_of = key >> low
    cell_start = np.flatnonzero(np.r_[True, cell_of[1:] != cell_of[:-1]])
    code = cell_of[cell_start]
    del cell_of
    keys = _global_keys(
        [code >> (cb[1] + cb[2]), (code >> cb[2]) & ((1 << cb[1]) - 1), code & ((1 << cb[2]) - 1)],
        first,
    )
    vox_of = key >> (3 * wb)
    voxels = np.add.reduceat(np.r_[True, vox_of[1:] != vox_of[:-1]], cell_start, dtype=np.int64)
    del vox_of
    # Doubled offsets to the cell centre, decoded from the key's in-cell code: |d| <= cu.
    local = (key & ((1 << low) - 1)).astype(np.int32)
    del key
    d = np.empty((3, n), dtype=np.int32)
    vmask, wmask = (1 << sb) - 1, (1 << wb) - 1
    for k in range(3):
        v = local >> (low - (k + 1) * sb)
        v &= vmask
        v *= vu
        w = local >> (3 * wb - (k + 1) * wb)
        w &= wmask
        v += w
        v *= 2
        v -= cu
        d[k] = v
    return _moments(d, cu, cell_start, keys, voxels)


def _moments(d: NDArray[np.int32], cu: int, cell_start: I64, keys: I64, voxels: I64) -> CellMoments:
    n = d.shape[1]
    prods = np.empty((6, n), dtype=np.int32)
    for j, k in ((0, 0), (3, 1), (5, 2)):
        np.multiply(d[k], d[k], out=prods[j])
    r2 = prods[0] + prods[3]
    r2 += prods[5]
    inside = r2 < cu * cu
    d *= inside
    for j in (0, 3, 5):
        prods[j] *= inside
    np.multiply(d[0], d[1], out=prods[1])
    np.multiply(d[0], d[2], out=prods[2])
    np.multiply(d[1], d[2], out=prods[4])
    sums = np.stack([np.add.reduceat(d[k], cell_start, dtype=np.int64) for k in range(3)], 1)
    second = np.stack([np.add.reduceat(prods[j], cell_start, dtype=np.int64) for j in range(6)], 1)
    inner = np.add.reduceat(inside, cell_start, dtype=np.int64)
    return CellMoments(keys=keys, points=inner, voxels=voxels, sums=sums, second=second)


def _cell_moments_wide(
    xyz_int: NDArray[np.int32], vu: int, cell_voxels: int, base: list[int], first: list[int]
) -> CellMoments:
    """Slower path for chunks too wide to pack into one int64: lexicographic argsort."""
    cu = vu * cell_voxels
    rel = [xyz_int[k].astype(np.int64) - base[k] for k in range(3)]
    cidx = [r // cu for r in rel]
    vidx = [(r - c * cu) // vu for r, c in zip(rel, cidx, strict=True)]
    order = np.lexsort((vidx[2], vidx[1], vidx[0], cidx[2], cidx[1], cidx[0]))
    cs = np.stack([c[order] for c in cidx])
    vs = np.stack([v[order] for v in vidx])
    n = len(order)
    cell_new = np.r_[True, np.any(cs[:, 1:] != cs[:, :-1], axis=0)]
    cell_start = np.flatnonzero(cell_new)
    vox_new = cell_new | np.r_[True, np.any(vs[:, 1:] != vs[:, :-1], axis=0)]
    voxels = np.add.reduceat(vox_new, cell_start, dtype=np.int64)
    keys = _global_keys([cs[k, cell_start] for k in range(3)], first)
    d = np.empty((3, n), dtype=np.int32)
    for k in range(3):
        d[k] = 2 * (rel[k][order] - cs[k] * cu) - cu
    return _moments(d, cu, cell_start, keys, voxels)


def merge_moments(parts: Sequence[CellMoments]) -> CellMoments:
    """Add the moments of cells with the same key (exact: integer sums)."""
    parts = [p for p in parts if len(p)]
    if not parts:
        return CellMoments.empty()
    if len(parts) == 1:
        return parts[0]
    keys = np.concatenate([p.keys for p in parts])
    order = np.argsort(keys, kind="stable")
    k = keys[order]
    start = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])

    def add(a: I64) -> I64:
        return np.add.reduceat(a[order], start, axis=0)

    return CellMoments(
        keys=k[start],
        points=add(np.concatenate([p.points for p in parts])),
        voxels=add(np.concatenate([p.voxels for p in parts])),
        sums=add(np.concatenate([p.sums for p in parts])),
        second=add(np.concatenate([p.second for p in parts])),
    )


@dataclass(frozen=True)
class PlaneCells:
    """Planar cells: unit normals (c, 3), weights (c,), flatness (c,)."""

    normals: NDArray[np.float64]
    weights: NDArray[np.float64]
    flatness: NDArray[np.float64]


def planar_cells(
    m: CellMoments,
    scale: NDArray[np.float64],
    cell_m: float,
    *,
    min_points: int = 12,
    min_voxels: int = 12,
    max_flatness: float = 0.05,
    min_spread: float = 0.1,
) -> PlaneCells:
    """Covariance per cell (metres², from the exact integer moments) and its plane normal.

    Keeps cells with ≥ ``min_points`` points in the sphere and ≥ ``min_voxels`` occupied
    voxels, λ_min/λ_mid < ``max_flatness`` (planar) and λ_mid/λ_max > ``min_spread`` (a
    surface, not a line).

    Weight of a cell: the area of its planar patch relative to a disc through the centre of
    the cell's sphere (radius R = ``cell_m`` / 2), estimated as 4·sqrt(λ_mid·λ_max)/R² and
    clipped to 1, squared. It does not grow with point density (the density normalisation)
    and a patch that only grazes the sphere counts little: its normal is less precise, and
    range noise along oblique rays tilts it by ~σ²/r², the same for every cell of an
    axis-aligned wall.
    """
    big = (m.points >= min_points) & (m.voxels >= min_voxels)
    n = m.points[big].astype(np.float64)
    if len(n) == 0:
        return PlaneCells(np.empty((0, 3)), np.empty(0), np.empty(0))
    half = np.asarray(scale, dtype=np.float64) * 0.5  # the moments are of doubled offsets
    mean = m.sums[big].astype(np.float64) * half / n[:, None]
    cov = np.empty((len(n), 3, 3))
    for j, (a, b) in enumerate(_MOMENTS):
        c = m.second[big][:, j].astype(np.float64) * (half[a] * half[b]) / n
        c -= mean[:, a] * mean[:, b]
        cov[:, a, b] = c
        cov[:, b, a] = c
    evals, evecs = np.linalg.eigh(cov)
    lam = np.maximum(evals, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        flat = lam[:, 0] / lam[:, 1]
        spread = lam[:, 1] / lam[:, 2]
    keep = (flat < max_flatness) & (spread > min_spread) & np.isfinite(flat) & np.isfinite(spread)
    r2 = (cell_m / 2) ** 2
    area = np.clip(4.0 * np.sqrt(lam[keep, 1] * lam[keep, 2]) / r2, 0.0, 1.0)
    return PlaneCells(normals=evecs[keep, :, 0], weights=area**2, flatness=flat[keep])
