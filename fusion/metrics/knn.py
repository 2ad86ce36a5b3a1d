"""k-nearest-neighbour distance statistics and local density, chunked over the queries."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

F64 = NDArray[np.float64]
PERCENTILES = (5, 25, 50, 75, 95)


def query_chunks(
    tree: cKDTree, xyz: F64, k: int, *, chunk_points: int = 200_000, workers: int = -1
) -> Iterator[tuple[slice, F64, NDArray[np.int64]]]:
    """Yield ``(slice, distances (m, k), indices (m, k))`` for the points of ``xyz`` in chunks,
    so that memory stays ``chunk_points × k`` however many points are queried."""
    n = len(xyz)
    for s in range(0, n, chunk_points):
        sl = slice(s, min(n, s + chunk_points))
        d, i = tree.query(xyz[sl], k=k, workers=workers)
        if k == 1:
            d, i = d[:, None], i[:, None]
        yield sl, np.asarray(d, np.float64), np.asarray(i, np.int64)


@dataclass(frozen=True)
class KnnStats:
    """Statistics over points of each point's mean distance to its k nearest neighbours.

    Attributes:
        k: neighbours per point (the point itself excluded).
        mean: mean over points of the per-point mean kNN distance (cloud units).
        std: its standard deviation over points.
        percentiles: {5, 25, 50, 75, 95} → value.
        nn_mean: mean distance to the single nearest neighbour.
        density_mean: mean local density, points per cubic unit (k / volume of the k-th
            neighbour's sphere).
        points: number of points.
    """

    k: int
    mean: float
    std: float
    percentiles: dict[int, float]
    nn_mean: float
    density_mean: float
    points: int

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        return {
            "k": self.k,
            "mean": self.mean,
            "std": self.std,
            "percentiles": {str(p): v for p, v in self.percentiles.items()},
            "nn_mean": self.nn_mean,
            "density_mean": self.density_mean,
            "points": self.points,
        }


def knn_distances(xyz: F64, k: int = 50, *, chunk_points: int = 200_000) -> tuple[F64, F64, F64]:
    """Per point: mean distance to its k nearest neighbours, nearest distance, k-th distance.

    Raises:
        ValueError: fewer than k + 1 points.
    """
    pts = np.asarray(xyz, dtype=np.float64)
    if len(pts) < k + 1:
        raise ValueError(f"need more than k={k} points, got {len(pts)}")
    tree = cKDTree(pts)
    mean = np.empty(len(pts))
    first = np.empty(len(pts))
    kth = np.empty(len(pts))
    for sl, d, _ in query_chunks(tree, pts, k + 1, chunk_points=chunk_points):
        mean[sl] = d[:, 1:].mean(axis=1)
        first[sl] = d[:, 1]
        kth[sl] = d[:, -1]
    return mean, first, kth


def knn_stats(xyz: F64, k: int = 50, *, chunk_points: int = 200_000) -> KnnStats:
    """:class:`KnnStats` of a cloud (k = 50 by default)."""
    mean, first, kth = knn_distances(xyz, k, chunk_points=chunk_points)
    with np.errstate(divide="ignore"):
        density = k / (4.0 / 3.0 * math.pi * kth**3)
    finite = np.isfinite(density)
    return KnnStats(
        k=k,
        mean=float(mean.mean()),
        std=float(mean.std()),
        percentiles={
            p: float(v) for p, v in zip(PERCENTILES, np.percentile(mean, PERCENTILES), strict=True)
        },
        nn_mean=float(first.mean()),
        density_mean=float(density[finite].mean()) if finite.any() else float("inf"),
        points=len(mean),
    )
