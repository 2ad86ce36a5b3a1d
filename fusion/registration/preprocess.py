"""Preprocessing that adapts to each cloud's own scale: validation, spacing, voxels, outliers,
normals and FPFH features.

Every size is relative to the cloud itself (its median point spacing or its robust radius),
so the same settings work for a metric LiDAR scan and a photogrammetry cloud in arbitrary units.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial import cKDTree

from fusion.errors import InputError
from fusion.types import F64

if TYPE_CHECKING:
    import open3d as o3d


def query_workers(n_queries: int) -> int:
    """Threads for a KD-tree query of ``n_queries`` points: starting threads costs more than
    it saves below some 10k queries (and on a busy machine), so small queries run on one."""
    return -1 if n_queries >= 10_000 else 1


def check_points(xyz: Any, name: str, *, min_points: int = 10) -> F64:
    """(N, 3) float64 points, or an :class:`InputError` naming ``name``.

    Raises:
        InputError: not (N, 3), fewer than ``min_points`` points, or non-finite coordinates.
    """
    p = np.asarray(xyz, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(name, f"points must be (N, 3), got shape {p.shape}", field="xyz")
    if len(p) < min_points:
        raise InputError(
            name, f"{len(p)} points", field="xyz", expected=f"at least {min_points} points"
        )
    # One sum is finite when every coordinate is (or overflows: then look point by point).
    if not np.isfinite(p.sum()) and (bad := ~np.isfinite(p).all(axis=1)).any():
        raise InputError(
            name,
            f"{int(bad.sum())} of {len(p)} points have NaN or infinite coordinates",
            field="xyz",
            expected="finite coordinates",
        )
    return p


def median_spacing(
    xyz: F64, *, sample: int = 2000, max_tree_points: int = 100_000, seed: int = 0
) -> float:
    """Median nearest-neighbour distance of (N, 3) points, in their units (sampled).

    Beyond ``max_tree_points`` the neighbours are searched in a random share ``f`` of the
    points and the spacing is scaled by ``sqrt(f)`` (points on surfaces: spacing goes as one
    over the square root of the density)."""
    rng = np.random.default_rng(seed)
    correction = 1.0
    if len(xyz) > max_tree_points:
        correction = float(np.sqrt(max_tree_points / len(xyz)))
        xyz = xyz[rng.choice(len(xyz), max_tree_points, replace=False)]
    pick = xyz if len(xyz) <= sample else xyz[rng.choice(len(xyz), sample, replace=False)]
    tree = cKDTree(xyz, balanced_tree=False, compact_nodes=False)  # faster to build
    d, _ = tree.query(pick, k=2, workers=query_workers(len(pick)))
    spacing = float(np.median(d[:, 1])) * correction
    if spacing <= 0:  # many duplicate points
        positive = d[:, 1][d[:, 1] > 0]
        spacing = float(np.median(positive)) if len(positive) else 1.0
    return spacing


def robust_radius(xyz: F64, centre: F64) -> float:
    """RMS distance of (N, 3) points from ``centre`` (3,), with the farthest 5 % left out."""
    r = np.linalg.norm(xyz - centre, axis=1)
    keep = r <= np.quantile(r, 0.95)
    return float(np.sqrt(np.mean(r[keep] ** 2))) or 1.0


def voxel_downsample(xyz: F64, voxel: float, *, sparse_ratio: float = 0.0) -> F64:
    """One point per occupied voxel of edge ``voxel`` (the centroid of its points), (K, 3).

    With ``sparse_ratio`` > 0, voxels holding fewer than ``sparse_ratio`` × the median count
    are dropped: voxelising a dense cloud turns each scattered outlier into a voxel of its
    own, as heavy as a voxel of surface (1 % outliers in a photogrammetry cloud can become a
    quarter of its voxels), while a sparse scan (median 1–3 points per voxel) loses nothing.
    """
    if voxel <= 0 or len(xyz) == 0:
        return xyz
    lo = np.array([xyz[:, j].min() for j in range(3)])  # per column: faster than min(axis=0)
    q = xyz - lo
    q /= voxel
    np.floor(q, out=q)
    cells = q.astype(np.int64)
    dims = cells.max(axis=0) + 1
    key = cells[:, 0] * dims[1]
    key += cells[:, 1]
    key *= dims[2]
    key += cells[:, 2]
    n_cells = int(np.prod(dims, dtype=np.float64))
    if n_cells <= max(8 * len(xyz), 1 << 20):
        # Few enough cells to count them all (linear time, no sort).
        per_cell = np.bincount(key, minlength=n_cells)
        occupied = np.flatnonzero(per_cell)
        remap = np.empty(n_cells, np.int64)
        remap[occupied] = np.arange(len(occupied))
        inverse = remap[key]
        counts = per_cell[occupied]
    else:
        _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    # Either way the voxels come in the order of their keys.
    out = np.empty((len(counts), 3))
    for j in range(3):
        out[:, j] = np.bincount(inverse, weights=xyz[:, j], minlength=len(counts))
    out /= counts[:, None]
    if sparse_ratio > 0:
        keep = counts >= sparse_ratio * float(np.median(counts))
        out = out[keep]
    return out


def subsample(xyz: F64, max_points: int, seed: int = 0) -> F64:
    """At most ``max_points`` of the (N, 3) points, drawn without replacement (fixed seed)."""
    if len(xyz) <= max_points:
        return xyz
    rng = np.random.default_rng(seed)
    return xyz[np.sort(rng.choice(len(xyz), max_points, replace=False))]


def remove_outliers(xyz: F64, *, neighbours: int = 16, std_ratio: float = 3.0) -> F64:
    """Statistical outlier removal: drop points whose mean distance to their ``neighbours``
    nearest neighbours exceeds the cloud's mean by more than ``std_ratio`` standard deviations.
    """
    if len(xyz) <= neighbours + 1 or std_ratio <= 0:
        return xyz
    try:
        import open3d as o3d
    except ImportError:  # the same test in numpy (slower)
        d, _ = cKDTree(xyz).query(xyz, k=neighbours + 1, workers=query_workers(len(xyz) * 4))
        mean_d = d[:, 1:].mean(axis=1)
        keep = mean_d <= mean_d.mean() + std_ratio * mean_d.std()
        return xyz[keep]
    # Open3D averages over the point itself too (a constant factor: the same points go).
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    _, kept = pcd.remove_statistical_outlier(neighbours + 1, std_ratio)
    return xyz[np.asarray(kept, dtype=np.int64)]


@dataclass(frozen=True)
class Features:
    """An Open3D cloud with normals and its FPFH features (for RANSAC / FGR).

    Attributes:
        pcd: the points with normals (None when there were too few points for features).
        fpfh: their FPFH features (33 × N), or None.
        voxel: the voxel edge they were computed at, the points' units.
        xyz: (N, 3) the points.
    """

    pcd: o3d.geometry.PointCloud | None
    fpfh: o3d.pipelines.registration.Feature | None
    voxel: float
    xyz: F64

    def scaled(self, s: float) -> Features:
        """The same features on the points scaled by ``s`` about the origin (FPFH is a
        histogram of angles: computed at radii scaled by ``s`` it does not change)."""
        if s == 1.0 or self.pcd is None:
            return self if s == 1.0 else Features(None, None, self.voxel * s, self.xyz * s)
        import open3d as o3d

        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.xyz * s))
        pcd.normals = self.pcd.normals
        return Features(pcd=pcd, fpfh=self.fpfh, voxel=self.voxel * s, xyz=self.xyz * s)


def fpfh_features(
    xyz: F64, voxel: float, *, normal_factor: float, feature_factor: float, max_nn: int = 100
) -> Features:
    """Normals (radius ``normal_factor × voxel``) and FPFH (radius ``feature_factor × voxel``)
    of (N, 3) points already downsampled at ``voxel`` (their units)."""
    import open3d as o3d

    from fusion.o3d import to_open3d
    from fusion.types import Cloud

    pcd = to_open3d(Cloud(xyz=xyz))
    pcd.estimate_normals(
        o3d.geometry.KDTreeSearchParamHybrid(radius=normal_factor * voxel, max_nn=30)
    )
    fpfh = o3d.pipelines.registration.compute_fpfh_feature(  # type: ignore[call-arg]
        pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=feature_factor * voxel, max_nn=max_nn)
    )
    return Features(pcd=pcd, fpfh=fpfh, voxel=voxel, xyz=xyz)


def estimate_normals(xyz: F64, radius: float, max_nn: int = 30) -> np.ndarray:
    """(N, 3) unit normals of (N, 3) points from PCA of neighbours within ``radius`` (Open3D)."""
    import open3d as o3d

    from fusion.o3d import to_open3d
    from fusion.types import Cloud

    pcd = to_open3d(Cloud(xyz=xyz))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn))
    return np.asarray(pcd.normals)


def nn_distances(source_in_target: F64, target_tree: cKDTree, max_distance: float) -> F64:
    """(N,) distance of each point to its nearest target point (inf beyond ``max_distance``)."""
    d, _ = target_tree.query(
        source_in_target,
        k=1,
        distance_upper_bound=max_distance,
        workers=query_workers(len(source_in_target)),
    )
    return np.asarray(d, dtype=np.float64)


def fitness_rmse(
    source_in_target: F64, target_tree: cKDTree, inlier_distance: float
) -> tuple[float, float]:
    """Share of source points (already in the target frame) with a target point within
    ``inlier_distance``, and the RMS distance of those inliers (target units)."""
    d = nn_distances(source_in_target, target_tree, inlier_distance)
    inl = np.isfinite(d)
    fitness = float(inl.mean()) if len(d) else 0.0
    rmse = float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else float("inf")
    return fitness, rmse
