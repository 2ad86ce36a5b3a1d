"""kNN distance statistics of clouds too large for one KD-tree: tiles with margins, in parallel.

The footprint is cut into tiles of at most ``tile_points`` points (from a 2D histogram of one
streamed pass). Each tile is one task: the worker streams the file's x/y/z (memory-mapped for
LAS), keeps the points of its tile plus a margin, builds a KD-tree of those and queries the
tile's own points, so memory is bounded by the tile size. A point's neighbours are exact when
its k-th distance is below its distance to the tile's edge plus the margin; the points for
which that cannot be guaranteed are counted (``uncertain``). Per-tile results are sums and a
log-binned histogram, merged here: mean, std and percentiles of the per-point mean kNN
distance, and the mean nearest-neighbour distance.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from fusion.errors import InputError
from fusion.io.las import chunk_ranges, las_info, read_xyz_range
from fusion.metrics.knn import PERCENTILES, KnnStats
from fusion.parallel import DaskExecutor, LocalExecutor
from fusion.progress import track

_BINS = np.logspace(-6, 4, 4001)  # metres: 0.25 % wide bins for the percentiles


@dataclass(frozen=True)
class TileTask:
    """One tile: its box (x0, x1, y0, y1) in metres, the margin, and how to read the file."""

    path: str
    box: tuple[float, float, float, float]
    margin_m: float
    k: int
    chunk_points: int


@dataclass
class TileResult:
    """Sums over a tile's points of the mean kNN distance and its square, and more."""

    points: int
    sum_mean: float
    sum_sq: float
    sum_nn: float
    hist: NDArray[np.int64]
    uncertain: int


def _xyz_m(path: Path, start: int, count: int) -> NDArray[np.float64]:
    info = las_info(path)
    ints = read_xyz_range(path, start, count)
    return (ints.T.astype(np.float64) * info.scale) + info.offset


def run_tile(task: TileTask) -> TileResult:
    """Worker: gather the tile's points and its margin, query the kNN of the tile's points.

    The file is streamed as integer coordinates and filtered in integer units; only the kept
    points are converted to metres.
    """
    p = Path(task.path)
    info = las_info(p)
    sc, off = info.scale, info.offset
    x0, x1, y0, y1 = task.box
    m = task.margin_m
    # Integer bounds: x >= x0  <=>  X >= ceil((x0 - ox) / sx) for integer X.
    ix0, ix1 = math.ceil((x0 - off[0]) / sc[0]), math.ceil((x1 - off[0]) / sc[0])
    iy0, iy1 = math.ceil((y0 - off[1]) / sc[1]), math.ceil((y1 - off[1]) / sc[1])
    mx, my = math.ceil(m / sc[0]), math.ceil(m / sc[1])
    own, near = [], []
    for s, c in chunk_ranges(info.point_count, task.chunk_points):
        ints = read_xyz_range(p, s, c)
        X, Y = ints[0], ints[1]
        wide = (ix0 - mx <= X) & (ix1 + mx > X) & (iy0 - my <= Y) & (iy1 + my > Y)
        sel = ints[:, wide]
        inside = (sel[0] >= ix0) & (sel[0] < ix1) & (sel[1] >= iy0) & (sel[1] < iy1)
        xyz = sel.T.astype(np.float64) * sc + off
        own.append(xyz[inside])
        near.append(xyz[~inside])
    pts = np.concatenate(own)
    hist = np.zeros(len(_BINS) - 1, np.int64)
    if len(pts) == 0:
        return TileResult(0, 0.0, 0.0, 0.0, hist, 0)
    allp = np.concatenate([pts, *near])
    k = min(task.k, len(allp) - 1)
    if k < 1:
        return TileResult(0, 0.0, 0.0, 0.0, hist, len(pts))
    tree = cKDTree(allp)
    res = TileResult(len(pts), 0.0, 0.0, 0.0, hist, 0)
    # Query in slices: the (points x k) distance and index arrays stay near 100 MB.
    step = max(1, 1_000_000 // (k + 1))
    for s in range(0, len(pts), step):
        q = pts[s : s + step]
        d, _ = tree.query(q, k=k + 1, workers=1)
        mean = d[:, 1:].mean(axis=1)
        edge = np.minimum.reduce([q[:, 0] - x0, x1 - q[:, 0], q[:, 1] - y0, y1 - q[:, 1]])
        res.uncertain += int(np.sum(d[:, -1] > edge + m))
        res.hist += np.histogram(mean, _BINS)[0]
        res.sum_mean += float(mean.sum())
        res.sum_sq += float((mean * mean).sum())
        res.sum_nn += float(d[:, 1].sum())
    return res


def plan_tiles(path: Path, tile_points: int, chunk_points: int) -> list[tuple[float, ...]]:
    """Boxes (x0, x1, y0, y1) covering the footprint, each with at most ~``tile_points``
    points: strips along x, each cut along y, from a 1 m histogram of one streamed pass."""
    info = las_info(path)
    lo, hi = info.mins[:2], info.maxs[:2]
    cell = 1.0
    nx = max(1, math.ceil((hi[0] - lo[0]) / cell) + 1)
    ny = max(1, math.ceil((hi[1] - lo[1]) / cell) + 1)
    counts = np.zeros((nx, ny), np.int64)
    sc, off = info.scale, info.offset
    for s, c in chunk_ranges(info.point_count, chunk_points):
        ints = read_xyz_range(path, s, c)
        fx = (ints[0] * sc[0] + (off[0] - lo[0])) / cell
        fy = (ints[1] * sc[1] + (off[1] - lo[1])) / cell
        ix = np.clip(fx.astype(np.int64), 0, nx - 1)
        iy = np.clip(fy.astype(np.int64), 0, ny - 1)
        counts += np.bincount(ix * ny + iy, minlength=nx * ny).reshape(nx, ny)
    boxes: list[tuple[float, ...]] = []
    n_strips = max(1, math.ceil(math.sqrt(info.point_count / tile_points)))
    col = counts.sum(axis=1).cumsum()
    edges_x = np.searchsorted(col, np.linspace(0, col[-1], n_strips + 1)[1:-1])
    xs = [0, *sorted(set(int(e) + 1 for e in edges_x)), nx]
    for a, b in itertools.pairwise(xs):
        if b <= a:
            continue
        strip = counts[a:b].sum(axis=0).cumsum()
        pieces = max(1, math.ceil(strip[-1] / tile_points))
        edges_y = np.searchsorted(strip, np.linspace(0, strip[-1], pieces + 1)[1:-1])
        ys = [0, *sorted(set(int(e) + 1 for e in edges_y)), ny]
        for c0, c1 in itertools.pairwise(ys):
            if c1 > c0:
                boxes.append(
                    (
                        lo[0] + a * cell - (1e-6 if a == 0 else 0),
                        lo[0] + b * cell,
                        lo[1] + c0 * cell - (1e-6 if c0 == 0 else 0),
                        lo[1] + c1 * cell,
                    )
                )
    return boxes


def knn_stats_tiled(
    path: str | Path,
    executor: LocalExecutor | DaskExecutor,
    *,
    k: int = 50,
    tile_points: int = 2_000_000,
    margin_m: float | None = None,
    chunk_points: int = 2_000_000,
) -> tuple[KnnStats, dict[str, float]]:
    """kNN statistics of every point of a LAS/LAZ file in bounded memory.

    ``margin_m`` defaults to 3 × the 99th percentile of the k-th neighbour distance of a
    random sample. Returns the statistics and counts (tiles, points, uncertain points).

    Raises:
        InputError: not LAS/LAZ, or fewer than k + 1 points.
    """
    p = Path(path)
    if p.suffix.lower() not in (".las", ".laz"):
        raise InputError(p, "tiled metrics read LAS/LAZ files", field="format")
    info = las_info(p)
    if info.point_count <= k:
        raise InputError(p, f"{info.point_count} points: too few for k={k}", field="points")
    if margin_m is None:
        margin_m = _margin(p, k, info.point_count)
    tasks = [
        TileTask(str(p), tuple(b), margin_m, k, chunk_points)  # type: ignore[arg-type]
        for b in plan_tiles(p, tile_points, chunk_points)
    ]
    total = TileResult(0, 0.0, 0.0, 0.0, np.zeros(len(_BINS) - 1, np.int64), 0)
    for r in track(
        executor.map(run_tile, tasks, describe=lambda t: f"tile {t.box}"),
        desc="metrics: kNN tiles",
        total=len(tasks),
        unit="tile",
    ):
        total.points += r.points
        total.sum_mean += r.sum_mean
        total.sum_sq += r.sum_sq
        total.sum_nn += r.sum_nn
        total.hist += r.hist
        total.uncertain += r.uncertain
    n = total.points
    mean = total.sum_mean / n
    std = math.sqrt(max(total.sum_sq / n - mean * mean, 0.0))
    cdf = np.cumsum(total.hist) / n
    centres = np.sqrt(_BINS[:-1] * _BINS[1:])
    pct = {
        q: float(centres[min(int(np.searchsorted(cdf, q / 100)), len(centres) - 1)])
        for q in PERCENTILES
    }
    stats = KnnStats(
        k=k,
        mean=mean,
        std=std,
        percentiles=pct,
        nn_mean=total.sum_nn / n,
        density_mean=float("nan"),
        points=n,
    )
    counts: dict[str, float] = {
        "tiles": len(tasks),
        "points": n,
        "uncertain": total.uncertain,
        "margin_m": margin_m,
    }
    return stats, counts


def _margin(path: Path, k: int, n: int) -> float:
    rng = np.random.default_rng(0)
    start = int(rng.integers(0, max(1, n - 200_000)))
    sample = _xyz_m(path, start, min(n - start, 200_000))
    d, _ = cKDTree(sample).query(sample[:: max(1, len(sample) // 20_000)], k=k + 1)
    return float(3.0 * np.percentile(d[:, -1], 99))
