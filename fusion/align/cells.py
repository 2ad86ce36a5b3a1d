"""One sort per chunk: voxel occupancy and exact integer plane moments of grid cells.

Each point gets a packed int64 key ``[cell x | cell y | cell z | voxel-in-cell xyz | index]``
where cells are ``cell_voxels`` voxels wide (a power of two). Sorting the keys once groups the
points by cell and, inside a cell, by voxel. From the sorted keys:

* the number of **occupied voxels** of each cell (density normalisation: a cell's weight is
  its occupied 2 cm voxels, an area proxy that does not grow with point density);
* the cell's **moments** over all its points, computed exactly in int64 from the points'
  integer offsets to the cell's corner (no float round-off however large the georeferenced
  coordinates), from which each cell's covariance and plane normal follow.

Using every point of a cell for its plane (instead of one point per voxel) avoids the bias of
voxel representatives towards the grid axes; the voxel grid still normalises the weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

I64 = NDArray[np.int64]
_MOMENTS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


@dataclass(frozen=True)
class CellMoments:
    """Per-cell statistics of one chunk (cells with at least one point).

    Attributes:
        points: (c,) points per cell.
        voxels: (c,) occupied voxels per cell.
        sums: (c, 3) int64 sums of the points' offsets to the cell corner (file units).
        second: (c, 6) int64 sums of products xx, xy, xz, yy, yz, zz of those offsets.
    """

    points: I64
    voxels: I64
    sums: I64
    second: I64
    half_units: bool = False


def _bits(n: int) -> int:
    return max(1, int(n).bit_length())


def grid_base(xyz_int: NDArray[np.int32], cu: int, origin: NDArray[np.int64] | None) -> list[int]:
    """Per axis, the integer coordinate where cell 0 starts for this chunk.

    The grid is anchored at ``origin`` (the file's minimum, the same for every chunk, so that
    chunks see the same cells) minus half a cell — a plane at the data's minimum (a floor, an
    outer wall of an axis-aligned building) then crosses cells through their centres — and
    moved by whole cells to just below this chunk's minimum, which keeps the keys short.
    Without an origin (or when the data lies below it) the chunk's own minimum anchors it.
    """
    base = []
    for k in range(3):
        lo = int(xyz_int[k].min())
        anchor = lo if origin is None or lo < int(origin[k]) else int(origin[k])
        start = anchor - cu // 2
        base.append(start + ((lo - start) // cu) * cu)
    return base


def cell_moments(
    xyz_int: NDArray[np.int32],
    voxel_units: int,
    cell_voxels: int,
    origin: NDArray[np.int64] | None = None,
) -> CellMoments:
    """Group integer points into cells and compute their occupancy and moments.

    Moments are taken over the points inside each cell's inscribed sphere (radius half the
    cell edge): an isotropic neighbourhood, so the plane fit has no bias towards the grid axes
    (a cubic cell cuts a noisy tilted wall asymmetrically and tilts its normal by ~0.02°).

    Args:
        xyz_int: (3, n) int32 LAS coordinates, one contiguous row per axis.
        voxel_units: voxel edge in file units (e.g. 20 = 2 cm at 1 mm scale), integer ≥ 1.
        cell_voxels: cell edge in voxels, a power of two (16 → 32 cm cells of 2 cm voxels).
        origin: (3,) integer anchor of the grid shared by all chunks (see :func:`grid_base`).
    """
    if cell_voxels < 1 or cell_voxels & (cell_voxels - 1):
        raise ValueError(f"cell_voxels must be a power of two, got {cell_voxels}")
    if xyz_int.ndim != 2 or xyz_int.shape[0] != 3:
        raise ValueError(f"xyz_int must be (3, n), got {xyz_int.shape}")
    n = xyz_int.shape[1]
    vu = int(voxel_units)
    cu = vu * cell_voxels
    if 3 * cu * cu >= 2**31:
        raise ValueError(f"a cell of {cu} file units is too large for int32 moments")
    sb = (cell_voxels - 1).bit_length()  # bits of the voxel index inside a cell, per axis
    wb = max(1, (vu - 1).bit_length())  # bits of the offset inside a voxel, per axis
    base = grid_base(xyz_int, cu, origin)
    rels = [xyz_int[k] - base[k] for k in range(3)]
    cells = [r // cu for r in rels]
    cb = [_bits(int(c.max(initial=0))) for c in cells]
    low = 3 * (sb + wb)  # bits of the in-cell code: voxel x y z, then offset x y z in voxel
    if sum(cb) + low > 63 or sum(cb) > 31:
        return _cell_moments_wide(xyz_int, vu, cell_voxels, base)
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
    del cell_of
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
    return _moments(d, cu, cell_start, voxels)


def _moments(d: NDArray[np.int32], cu: int, cell_start: I64, voxels: I64) -> CellMoments:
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
    return CellMoments(points=inner, voxels=voxels, sums=sums, second=second, half_units=True)


def _cell_moments_wide(
    xyz_int: NDArray[np.int32], vu: int, cell_voxels: int, base: list[int] | None = None
) -> CellMoments:
    """Slower path for chunks too wide to pack into one int64: lexicographic argsort."""
    cu = vu * cell_voxels
    base = base if base is not None else grid_base(xyz_int, cu, None)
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
    d = np.empty((3, n), dtype=np.int32)
    for k in range(3):
        d[k] = 2 * (rel[k][order] - cs[k] * cu) - cu
    return _moments(d, cu, cell_start, voxels)


@dataclass(frozen=True)
class PlaneCells:
    """Planar cells: unit normals (c, 3), weights (c,) = occupied voxels, flatness (c,)."""

    normals: NDArray[np.float64]
    weights: I64
    flatness: NDArray[np.float64]


def planar_cells(
    m: CellMoments,
    scale: NDArray[np.float64],
    *,
    min_points: int = 12,
    max_flatness: float = 0.05,
    min_spread: float = 0.1,
) -> PlaneCells:
    """Covariance per cell (metres², from the exact integer moments) and its plane normal.

    Keeps cells with ≥ ``min_points`` points, λ_min/λ_mid < ``max_flatness`` (planar) and
    λ_mid/λ_max > ``min_spread`` (a surface, not a line).
    """
    big = m.points >= min_points
    n = m.points[big].astype(np.float64)
    if len(n) == 0:
        return PlaneCells(np.empty((0, 3)), np.empty(0, np.int64), np.empty(0))
    scale = scale * 0.5 if m.half_units else scale
    s = m.sums[big].astype(np.float64) * scale
    mean = s / n[:, None]
    cov = np.empty((len(n), 3, 3))
    for j, (a, b) in enumerate(_MOMENTS):
        c = m.second[big][:, j].astype(np.float64) * (scale[a] * scale[b]) / n
        c -= mean[:, a] * mean[:, b]
        cov[:, a, b] = c
        cov[:, b, a] = c
    evals, evecs = np.linalg.eigh(cov)
    lam = np.maximum(evals, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        flat = lam[:, 0] / lam[:, 1]
        spread = lam[:, 1] / lam[:, 2]
    keep = (flat < max_flatness) & (spread > min_spread) & np.isfinite(flat) & np.isfinite(spread)
    return PlaneCells(normals=evecs[keep, :, 0], weights=m.voxels[big][keep], flatness=flat[keep])
