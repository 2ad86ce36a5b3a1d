"""Weighted voxel fusion with mergeable per-chunk partial sums.

Points are binned into a grid of cubic voxels (edge ``voxel_size_m``) whose integer indices,
relative to the grid origin, are packed into one int64 key (21 bits per axis). A chunk is
reduced to :class:`VoxelSums` — per occupied voxel the sums of ``w``, ``w·x`` (relative to the
origin), ``w·rgb`` and ``w`` over coloured points, and the point count of each source — by one
``np.sort`` of int64 values that pack a dense chunk-local voxel number above the point's index
(so the sort yields both the groups and the permutation, without the far slower ``argsort``)
and ``np.bincount``; there is no Python loop per voxel or point. Sums of different chunks merge
by key (one sort of the keys, ``searchsorted`` per part), so a file of any size is fused in
chunks on several workers with bounded memory, and the result does not depend on the chunking
(up to float round-off).

The fused point of a voxel is its weighted centroid ``Σ w x / Σ w``; its colour the weighted
mean colour of its coloured points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fusion.errors import InputError
from fusion.types import F64

_BITS = 21
_MAX_INDEX = (1 << _BITS) - 1
I64 = NDArray[np.int64]


@dataclass(frozen=True)
class VoxelGrid:
    """A voxel grid: origin (3,) in the cloud frame (m) and voxel edge in metres.

    Voxel ``(i, j, k)`` covers ``origin + voxel_size_m * [i, i+1) × [j, j+1) × [k, k+1)``.
    """

    origin: F64
    voxel_size_m: float

    @staticmethod
    def covering(lo: F64, hi: F64, voxel_size_m: float, name: str | None = None) -> VoxelGrid:
        """A grid whose keys cover the box ``[lo, hi]`` (each (3,), m).

        Raises:
            InputError: the box spans more than 2^21 voxels along an axis (voxel too small).
        """
        if not voxel_size_m > 0:
            raise ValueError(f"voxel_size_m must be positive, got {voxel_size_m}")
        origin = np.floor(np.asarray(lo, dtype=np.float64) / voxel_size_m) * voxel_size_m
        span = (np.asarray(hi) - origin) / voxel_size_m
        if np.any(span >= _MAX_INDEX - 1):
            raise InputError(
                name,
                f"the clouds span {np.round(np.asarray(hi) - origin, 1).tolist()} m: more than "
                f"{_MAX_INDEX} voxels of {voxel_size_m} m along an axis",
                field="voxel_size_m",
                expected="a larger voxel size or clouds in the same frame",
            )
        return VoxelGrid(origin.astype(np.float64), float(voxel_size_m))

    def keys(self, local: F64) -> I64:
        """(N,) int64 packed voxel keys of (N, 3) points given relative to ``origin`` (m)."""
        q = np.floor(local * (1.0 / self.voxel_size_m)).astype(np.int64)
        np.clip(q, 0, _MAX_INDEX, out=q)
        return (q[:, 0] << (2 * _BITS)) | (q[:, 1] << _BITS) | q[:, 2]


def unpack_keys(keys: I64) -> I64:
    """(V, 3) int64 voxel indices of packed keys."""
    mask = np.int64(_MAX_INDEX)
    return np.stack([(keys >> (2 * _BITS)) & mask, (keys >> _BITS) & mask, keys & mask], axis=1)


def pack_indices(ijk: I64) -> I64:
    """(V,) packed keys of (V, 3) non-negative voxel indices."""
    return (ijk[:, 0] << (2 * _BITS)) | (ijk[:, 1] << _BITS) | ijk[:, 2]


@dataclass
class VoxelSums:
    """Mergeable per-voxel sums (V voxels, S sources), keys sorted and unique.

    Attributes:
        keys: (V,) int64 packed voxel keys.
        counts: (V, S) int64 points per source.
        w: (V,) float64 total weight.
        wxyz: (V, 3) float64 Σ w·(x − origin), m.
        wrgb: (V, 3) float64 Σ w·rgb over coloured points (rgb 0..255).
        wc: (V,) float64 Σ w over coloured points.
    """

    keys: I64
    counts: NDArray[np.int64]
    w: F64
    wxyz: F64
    wrgb: F64
    wc: F64

    def __len__(self) -> int:
        return int(self.keys.shape[0])

    def __getstate__(self) -> dict[str, Any]:
        # Sums travel between processes: leave the colour sums out when nothing is coloured
        # (a LiDAR chunk), which shrinks what is pickled by 40 %.
        state = dict(self.__dict__)
        if not self.wc.any():
            state["wrgb"] = state["wc"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        if state["wc"] is None:
            v = len(state["keys"])
            state["wrgb"], state["wc"] = np.zeros((v, 3)), np.zeros(v)
        self.__dict__.update(state)

    @staticmethod
    def empty(n_sources: int) -> VoxelSums:
        """No voxels."""
        return VoxelSums(
            np.empty(0, np.int64),
            np.empty((0, n_sources), np.int64),
            np.empty(0),
            np.empty((0, 3)),
            np.empty((0, 3)),
            np.empty(0),
        )


def _group(keys: I64, *, runs: bool = False) -> tuple[I64, I64, int]:
    """Unique sorted keys, the inverse index of each input key and the number of unique keys.

    ``runs``: the keys are a concatenation of sorted runs (partial sums being merged); a stable
    sort (timsort) then merges the runs in near-linear time.
    """
    order = np.argsort(keys, kind="stable" if runs else None)
    sk = keys[order]
    new = np.empty(len(sk), dtype=bool)
    if len(sk):
        new[0] = True
        np.not_equal(sk[1:], sk[:-1], out=new[1:])
    run = np.cumsum(new) - 1
    inv = np.empty(len(keys), dtype=np.int64)
    inv[order] = run
    return sk[new], inv, int(new.sum())


def _voxel_index(col: F64, inv_size: float) -> tuple[F64, int, int]:
    """(N,) float64 voxel index ``floor(col · inv_size)`` along one axis, clipped to the key
    range (exact integers stored as floats), and its least and greatest value; ``col`` in m
    relative to the grid origin (N ≥ 1)."""
    q = col * inv_size
    np.floor(q, out=q)
    lo, hi = float(q.min()), float(q.max())
    if lo < 0 or hi > _MAX_INDEX:
        np.clip(q, 0, _MAX_INDEX, out=q)
        lo, hi = min(max(lo, 0.0), _MAX_INDEX), min(max(hi, 0.0), _MAX_INDEX)
    return q, int(lo), int(hi)


_ARANGE: list[I64] = [np.arange(0, dtype=np.int64)]


def _arange(n: int) -> I64:
    """``np.arange(n)`` as int64, from a per-process cache (read-only view)."""
    if len(_ARANGE[0]) < n:
        a = np.arange(n, dtype=np.int64)
        a.setflags(write=False)
        _ARANGE[0] = a
    return _ARANGE[0][:n]


def _group_indices(axes: list[tuple[F64, int, int]]) -> tuple[I64, I64, int]:
    """Group points by voxel: (unique sorted packed keys, (N,) inverse index, V).

    ``axes``: per axis, the (N,) float64 voxel indices of :func:`_voxel_index` (overwritten)
    with their least and greatest value.

    Fast path: the chunk's bounding box of voxels is numbered densely (``lin``) and each point's
    index packed below ``lin`` into one int64, so a plain ``np.sort`` (no index array to
    carry, cheaper than ``argsort``) yields both the order and the groups. The dense numbering
    preserves the order of the packed keys. Chunks whose box is too large fall back to ``argsort``.
    """
    q = [a[0] for a in axes]
    n = len(q[0])
    lo = [a[1] for a in axes]
    span = [a[2] - a[1] + 1 for a in axes]
    volume = span[0] * span[1] * span[2]
    idx_bits = max(1, (n - 1).bit_length())
    if volume.bit_length() > 52 or volume.bit_length() + idx_bits > 63:
        ijk = np.stack([a.astype(np.int64) for a in q], axis=1)
        return _group(pack_indices(ijk))
    lin = q[0]
    if (lo[0] + span[0]) * span[1] * span[2] < 1 << 52:
        # ((q0 − lo0)·s1 + q1 − lo1)·s2 + q2 − lo2 with the offsets folded into one constant;
        # every intermediate is an integer below 2**52, so exact in float64.
        lin *= span[1]
        lin += q[1]
        lin *= span[2]
        lin += q[2]
        lin -= (lo[0] * span[1] + lo[1]) * span[2] + lo[2]
    else:
        lin -= lo[0]
        lin *= span[1]
        lin += q[1]
        lin -= lo[1]
        lin *= span[2]
        lin += q[2]
        lin -= lo[2]
    comb = lin.astype(np.int64)
    del lin
    comb <<= idx_bits
    comb |= _arange(n)
    comb.sort()
    order = comb & ((1 << idx_bits) - 1)
    comb >>= idx_bits
    new = np.empty(n, dtype=bool)
    new[0] = True
    np.not_equal(comb[1:], comb[:-1], out=new[1:])
    run = np.cumsum(new)
    run -= 1
    inv = np.empty(n, dtype=np.int64)
    inv[order] = run
    del order, run
    ulin = comb[new]
    k = ulin % span[2] + lo[2]
    ulin //= span[2]
    j = ulin % span[1] + lo[1]
    i = ulin // span[1] + lo[0]
    keys = (i << (2 * _BITS)) | (j << _BITS) | k
    return keys, inv, len(keys)


def accumulate(
    grid: VoxelGrid,
    local: F64,
    weights: F64 | float,
    source: int,
    n_sources: int,
    rgb: NDArray[np.uint8] | None = None,
) -> VoxelSums:
    """Sums of one chunk of one source.

    Args:
        grid: the voxel grid.
        local: (N, 3) float64 points relative to ``grid.origin`` (m).
        weights: (N,) float64 per-point weights (source weight × per-point weight), ≥ 0, or one
            weight for every point.
        source: index of the source of these points (0..S−1).
        n_sources: S.
        rgb: optional (N, 3) uint8 colours.
    """
    cols = np.ascontiguousarray(np.asarray(local, dtype=np.float64).T)
    return accumulate_columns(grid, cols, weights, source, n_sources, rgb)


def accumulate_columns(
    grid: VoxelGrid,
    cols: F64,
    weights: F64 | float,
    source: int,
    n_sources: int,
    rgb: NDArray[np.uint8] | None = None,
) -> VoxelSums:
    """:func:`accumulate` of points given as (3, N) float64 rows (x, y, z relative to
    ``grid.origin``, m) — the layout the kernel works in, so no transpose is needed.

    Constant weights (a scalar, or an array whose values are all equal) take a shortcut: the
    sums are the weight times unweighted sums, so streamed and in-memory fusion agree.
    """
    n = cols.shape[1]
    if n == 0:
        return VoxelSums.empty(n_sources)
    wa: F64 = np.asarray(weights, dtype=np.float64)
    w_const: float | None = None
    if wa.ndim == 0:
        w_const = float(wa)
    else:
        lo, hi = float(wa.min()), float(wa.max())
        w_const = lo if lo == hi else None
    inv_size = 1.0 / grid.voxel_size_m
    keys, inv, v = _group_indices([_voxel_index(cols[a], inv_size) for a in range(3)])
    counts = np.zeros((v, n_sources), dtype=np.int64)
    counts[:, source] = np.bincount(inv, minlength=v)
    wxyz = np.empty((v, 3))
    wrgb = np.zeros((v, 3))
    if w_const is not None:
        w: F64 = counts[:, source].astype(np.float64) * w_const
        for a in range(3):
            wxyz[:, a] = np.bincount(inv, weights=cols[a], minlength=v)
        wxyz *= w_const
        if rgb is not None:
            for c in range(3):
                wrgb[:, c] = np.bincount(inv, weights=rgb[:, c], minlength=v)
            wrgb *= w_const
    else:
        w = np.bincount(inv, weights=wa, minlength=v).astype(np.float64, copy=False)
        for a in range(3):
            wxyz[:, a] = np.bincount(inv, weights=wa * cols[a], minlength=v)
        if rgb is not None:
            for c in range(3):
                wrgb[:, c] = np.bincount(inv, weights=wa * rgb[:, c], minlength=v)
    wc: F64 = w.copy() if rgb is not None else np.zeros(v)
    return VoxelSums(keys, counts, w, wxyz, wrgb, wc)


def merge(parts: list[VoxelSums]) -> VoxelSums:
    """Merge partial sums by key (sums add up exactly as if all points were in one chunk).

    Each part's keys are sorted and unique (as :func:`accumulate` and :func:`merge` make them):
    the union of the keys is found by one sort, each part is located in it by ``searchsorted``
    and added row-wise (no index repeats within a part), in part order — so the result does not
    depend on how the parts were computed, only (by round-off) on how points were chunked.
    """
    parts = [p for p in parts if len(p)]
    if not parts:
        raise ValueError("merge() needs at least one non-empty VoxelSums")
    if len(parts) == 1:
        return parts[0]
    keys = np.concatenate([p.keys for p in parts])
    keys.sort()
    new = np.empty(len(keys), dtype=bool)
    new[0] = True
    np.not_equal(keys[1:], keys[:-1], out=new[1:])
    keys = keys[new]
    v, n_src = len(keys), parts[0].counts.shape[1]
    out = VoxelSums(
        keys,
        np.zeros((v, n_src), np.int64),
        np.zeros(v),
        np.zeros((v, 3)),
        np.zeros((v, 3)),
        np.zeros(v),
    )
    for p in parts:
        idx = np.searchsorted(keys, p.keys)
        out.counts[idx] += p.counts
        out.w[idx] += p.w
        out.wxyz[idx] += p.wxyz
        if p.wc.any():
            out.wrgb[idx] += p.wrgb
            out.wc[idx] += p.wc
    return out


def _concat(parts: list[VoxelSums]) -> VoxelSums:
    return VoxelSums(
        np.concatenate([p.keys for p in parts]),
        np.concatenate([p.counts for p in parts]),
        np.concatenate([p.w for p in parts]),
        np.concatenate([p.wxyz for p in parts]),
        np.concatenate([p.wrgb for p in parts]),
        np.concatenate([p.wc for p in parts]),
    )


def reduce_sums(s: VoxelSums) -> VoxelSums:
    """Sum the rows of ``s`` that share a key; the result's keys are sorted and unique."""
    keys, inv, v = _group(s.keys, runs=True)

    def add(values: np.ndarray) -> np.ndarray:
        if values.ndim == 1:
            return np.bincount(inv, weights=values, minlength=v)
        return np.stack(
            [np.bincount(inv, weights=values[:, j], minlength=v) for j in range(values.shape[1])],
            axis=1,
        )

    counts = add(s.counts).round().astype(np.int64)
    return VoxelSums(keys, counts, add(s.w), add(s.wxyz), add(s.wrgb), add(s.wc))


def coarsen(sums: VoxelSums, factor: int, dense_min_points: int) -> tuple[VoxelSums, I64]:
    """Density-adaptive voxel size: merge fine voxels into coarse cells where every source is
    dense, keep the fine voxels elsewhere.

    A coarse cell is ``factor`` fine voxels along each axis. It is *dense* when each source has
    at least ``dense_min_points`` points in it; its fine voxels are then replaced by one voxel
    (the weighted centroid of all of them). Cells where a source is sparse or absent keep their
    fine voxels, so detail that only one source resolves is not averaged away.

    Returns:
        The adaptive sums (a coarse voxel's key is that of its corner fine voxel) and the
        (V,) int64 size of each voxel in fine voxels (1: fine, ``factor``: coarse).
    """
    if factor <= 1 or len(sums) == 0:
        return sums, np.ones(len(sums), dtype=np.int64)
    coarse = pack_indices((unpack_keys(sums.keys) // factor) * factor)
    _, inv, v = _group(coarse)
    n_src = sums.counts.shape[1]
    per_source = np.stack(
        [np.bincount(inv, weights=sums.counts[:, s], minlength=v) for s in range(n_src)], axis=1
    )
    dense_voxel = np.all(per_source >= dense_min_points, axis=1)[inv]
    fine = _select(sums, np.flatnonzero(~dense_voxel))
    sub = _select(sums, np.flatnonzero(dense_voxel))
    sub.keys = coarse[dense_voxel]
    grouped = reduce_sums(sub) if len(sub) else sub
    both = _concat([fine, grouped])
    level = np.concatenate([np.ones(len(fine), np.int64), np.full(len(grouped), factor, np.int64)])
    order = np.argsort(both.keys)
    return _select(both, order), level[order]


def _select(s: VoxelSums, idx: I64) -> VoxelSums:
    return VoxelSums(s.keys[idx], s.counts[idx], s.w[idx], s.wxyz[idx], s.wrgb[idx], s.wc[idx])


@dataclass
class FusedVoxels:
    """The fused cloud, one point per occupied voxel.

    Attributes:
        xyz: (V, 3) float64 weighted centroids in the cloud frame, m.
        rgb: (V, 3) uint8 weighted mean colour (0 where no coloured point fell).
        coloured: (V,) bool whether ``rgb`` came from coloured points.
        counts: (V, S) int64 points per source.
        weight: (V,) float64 total weight.
        voxel_size_m: (V,) float64 edge of each voxel (adaptive size).
    """

    xyz: F64
    rgb: NDArray[np.uint8]
    coloured: NDArray[np.bool_]
    counts: NDArray[np.int64]
    weight: F64
    voxel_size_m: F64

    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def source_mask(self) -> NDArray[np.uint8]:
        """(V,) uint8 bit s set when source s has points in the voxel."""
        bits = (self.counts > 0).astype(np.uint8) << np.arange(self.counts.shape[1], dtype=np.uint8)
        return np.bitwise_or.reduce(bits, axis=1).astype(np.uint8)


def finalise(sums: VoxelSums, grid: VoxelGrid, level: I64 | None = None) -> FusedVoxels:
    """Centroids and mean colours of merged sums (voxels of zero total weight are dropped)."""
    ok = sums.w > 0
    s = sums if ok.all() else _select(sums, np.flatnonzero(ok))
    xyz = s.wxyz / s.w[:, None] + grid.origin
    coloured = s.wc > 0
    rgb = np.zeros((len(s), 3), dtype=np.uint8)
    rgb[coloured] = np.clip(np.round(s.wrgb[coloured] / s.wc[coloured, None]), 0, 255)
    lv = np.ones(len(s)) if level is None else level[ok].astype(np.float64)
    return FusedVoxels(xyz, rgb, coloured, s.counts, s.w, lv * grid.voxel_size_m)


def fuse_arrays(
    clouds: list[tuple[F64, F64, NDArray[np.uint8] | None]],
    voxel_size_m: float,
    *,
    coarse_factor: int = 1,
    dense_min_points: int = 8,
    chunk_points: int = 2_000_000,
) -> FusedVoxels:
    """Fuse in-memory clouds: each item is ((N, 3) xyz m, (N,) weights, optional (N, 3) rgb).

    Points are reduced ``chunk_points`` at a time (the same kernel as :func:`fuse_files`, so
    memory stays a few chunks above the input) and the partial sums merged.

    Raises:
        InputError: every cloud empty.
    """
    nonempty = [c[0] for c in clouds if len(c[0])]
    if not nonempty:
        raise InputError(None, "every cloud to fuse is empty", expected="points")
    # Per column: a reduction along axis 0 of an (N, 3) array is several times slower.
    lo = np.array([min(float(c[:, a].min()) for c in nonempty) for a in range(3)])
    hi = np.array([max(float(c[:, a].max()) for c in nonempty) for a in range(3)])
    grid = VoxelGrid.covering(lo, hi, voxel_size_m)
    parts = []
    for i, (xyz, w, rgb) in enumerate(clouds):
        wa = np.asarray(w, np.float64)
        for s in range(0, len(xyz), chunk_points):
            sl = slice(s, s + chunk_points)
            cols = np.empty((3, len(xyz[sl])))
            np.subtract(xyz[sl].T, grid.origin[:, None], out=cols)
            c_rgb = None if rgb is None else rgb[sl]
            parts.append(accumulate_columns(grid, cols, wa[sl], i, len(clouds), c_rgb))
    sums = merge(parts)
    sums, level = coarsen(sums, coarse_factor, dense_min_points)
    return finalise(sums, grid, level)


def redundant_voxels(voxels: FusedVoxels, distance_m: float, primary: int = 0) -> NDArray[np.bool_]:
    """(V,) True for voxels without points of source ``primary`` (the LiDAR) that lie within
    ``distance_m`` of a voxel with such points: where the LiDAR saw the surface its geometry
    stands, and the other sources' points there are redundant (and less accurate); they stay
    where they fill the LiDAR's gaps."""
    from scipy.spatial import cKDTree

    has_primary = voxels.counts[:, primary] > 0
    others = np.flatnonzero(~has_primary)
    out = np.zeros(len(voxels), dtype=bool)
    if len(others) == 0 or not has_primary.any():
        return out
    d, _ = cKDTree(voxels.xyz[has_primary]).query(
        voxels.xyz[others], k=1, distance_upper_bound=distance_m, workers=-1
    )
    out[others[np.isfinite(d)]] = True
    return out


def select_voxels(voxels: FusedVoxels, keep: NDArray[np.bool_]) -> FusedVoxels:
    """The voxels where ``keep`` (V,) is True."""
    return FusedVoxels(
        voxels.xyz[keep],
        voxels.rgb[keep],
        voxels.coloured[keep],
        voxels.counts[keep],
        voxels.weight[keep],
        voxels.voxel_size_m[keep],
    )
