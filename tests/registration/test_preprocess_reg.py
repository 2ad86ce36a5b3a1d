"""Preprocessing pieces of the registration: sparse-voxel filtering, spacing estimates."""

from __future__ import annotations

import numpy as np

from fusion.registration.preprocess import median_spacing, voxel_downsample


def _dense_plane(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(0, 1, n), rng.uniform(0, 1, n), np.zeros(n)])


def test_sparse_voxels_drop_scattered_outliers_of_a_dense_cloud() -> None:
    rng = np.random.default_rng(0)
    plane = _dense_plane(rng, 200_000)
    outliers = rng.uniform(-0.5, 1.5, (2_000, 3))  # 1 % of the points
    cloud = np.vstack([plane, outliers])
    plain = voxel_downsample(cloud, 0.02)
    filtered = voxel_downsample(cloud, 0.02, sparse_ratio=0.2)
    off_plane = lambda x: np.mean(np.abs(x[:, 2]) > 0.01)  # noqa: E731
    assert off_plane(plain) > 0.3  # voxels turn 1 % outliers into a third of the points
    assert off_plane(filtered) < 0.01
    assert len(filtered) > 0.95 * np.sum(np.abs(plain[:, 2]) <= 0.01)


def test_sparse_voxels_keep_a_sparse_scan() -> None:
    rng = np.random.default_rng(1)
    sparse = _dense_plane(rng, 3_000)  # about one point per 2 cm voxel
    assert len(voxel_downsample(sparse, 0.02, sparse_ratio=0.2)) == len(
        voxel_downsample(sparse, 0.02)
    )


def test_median_spacing_of_a_large_cloud_matches_the_full_search() -> None:
    rng = np.random.default_rng(2)
    cloud = _dense_plane(rng, 600_000)
    full = median_spacing(cloud, max_tree_points=10**9)
    fast = median_spacing(cloud, max_tree_points=100_000)
    assert abs(fast / full - 1) < 0.1, (fast, full)
