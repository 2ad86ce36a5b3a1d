"""Weighted voxel fusion: centroids, weights, counts, chunk equivalence, adaptive size, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fusion.errors import InputError
from fusion.fuse import Source, fuse_arrays, fuse_files, write_fused
from fusion.io import read_cloud, write_cloud
from fusion.types import Cloud


def test_centroid_moves_toward_the_heavier_source() -> None:
    a = np.array([[0.02, 0.05, 0.05]])
    b = np.array([[0.08, 0.05, 0.05]])
    xs = []
    for wb in (0.25, 1.0, 4.0):
        f = fuse_arrays([(a, np.ones(1), None), (b, np.full(1, wb), None)], 0.1)
        assert len(f) == 1
        xs.append(f.xyz[0, 0])
        np.testing.assert_allclose(f.xyz[0, 0], (0.02 + 0.08 * wb) / (1 + wb), atol=1e-12)
        assert f.weight[0] == pytest.approx(1 + wb)
    assert xs[0] < xs[1] < xs[2]


def test_counts_and_weights_add_up() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.uniform(0, 1, (5000, 3)), rng.uniform(0, 1, (3000, 3))
    wa, wb = rng.uniform(0.5, 2, 5000), rng.uniform(0.1, 1, 3000)
    f = fuse_arrays([(a, wa, None), (b, wb, None)], 0.1)
    assert f.counts[:, 0].sum() == 5000 and f.counts[:, 1].sum() == 3000
    assert f.weight.sum() == pytest.approx(wa.sum() + wb.sum())
    assert np.all((f.source_mask >= 1) & (f.source_mask <= 3))


def test_two_identical_clouds_equal_the_voxel_centroids_of_one() -> None:
    rng = np.random.default_rng(1)
    a = rng.uniform(0, 2, (4000, 3))
    rgb = rng.integers(0, 256, (4000, 3)).astype(np.uint8)
    one = fuse_arrays([(a, np.ones(4000), rgb)], 0.2)
    two = fuse_arrays([(a, np.ones(4000), rgb), (a, np.ones(4000), rgb)], 0.2)
    np.testing.assert_allclose(two.xyz, one.xyz, atol=1e-12)
    np.testing.assert_array_equal(two.rgb, one.rgb)
    np.testing.assert_array_equal(two.counts[:, 0], one.counts[:, 0])
    # and the centroids are the plain means of the points per voxel
    ijk = np.floor((a - np.floor(a.min(axis=0) / 0.2) * 0.2) / 0.2).astype(int)
    _, inv = np.unique(ijk, axis=0, return_inverse=True)
    means = np.array([a[inv.ravel() == i].mean(axis=0) for i in range(inv.max() + 1)])
    got = one.xyz[np.lexsort(one.xyz.T[::-1])]
    np.testing.assert_allclose(got, means[np.lexsort(means.T[::-1])], atol=1e-9)


def test_adaptive_voxels_coarse_only_where_both_sources_dense() -> None:
    rng = np.random.default_rng(2)
    dense = rng.uniform(0, 0.4, (4000, 3))  # both sources dense here
    sparse = rng.uniform(0, 0.4, (40, 3)) + [2.0, 0, 0]  # LiDAR only, sparse
    f = fuse_arrays(
        [(np.vstack([dense, sparse]), np.ones(4040), None), (dense + 1e-3, np.ones(4000), None)],
        0.05,
        coarse_factor=4,
        dense_min_points=8,
    )
    coarse = f.voxel_size_m > 0.05 + 1e-9
    assert coarse.any()
    assert np.all(f.xyz[coarse, 0] < 1.0)  # coarse voxels only in the dense region
    assert np.all(f.voxel_size_m[f.xyz[:, 0] > 1.5] == pytest.approx(0.05))
    assert f.counts.sum() == 8040


def test_streamed_file_fusion_equals_in_memory(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    a = rng.uniform(0, 3, (20_000, 3)) + [500_000.0, 5_400_000.0, 100.0]
    b = a[:6000] + rng.normal(0, 0.002, (6000, 3))
    rgb = rng.integers(0, 256, (6000, 3)).astype(np.uint8)
    write_cloud(tmp_path / "a.las", Cloud(xyz=a))
    write_cloud(tmp_path / "b.ply", Cloud(xyz=b, rgb=rgb))
    res = fuse_files(
        [Source(tmp_path / "a.las", "lidar", 1.0), Source(tmp_path / "b.ply", "photo", 0.5)],
        0.1,
        chunk_points=3_000,
    )
    a_q = read_cloud(tmp_path / "a.las").xyz
    ref = fuse_arrays([(a_q, np.ones(20_000), None), (b, np.full(6000, 0.5), rgb)], 0.1)
    np.testing.assert_allclose(res.voxels.xyz, ref.xyz, atol=1e-6)
    np.testing.assert_array_equal(res.voxels.counts, ref.counts)
    out = write_fused(tmp_path / "fused.las", res.voxels, ["lidar", "photo"])
    got = read_cloud(out)
    assert {"source", "weight", "count", "count_lidar", "count_photo"} <= set(got.attributes)
    assert int(got.attributes["count"].sum()) == 26_000


def test_disjoint_frames_and_empty_clouds_are_errors(tmp_path: Path) -> None:
    write_cloud(tmp_path / "a.ply", Cloud(xyz=np.random.default_rng(0).uniform(0, 1, (100, 3))))
    write_cloud(tmp_path / "far.ply", Cloud(xyz=np.random.default_rng(1).uniform(50, 51, (100, 3))))
    write_cloud(tmp_path / "empty.ply", Cloud(xyz=np.empty((0, 3))))
    a = Source(tmp_path / "a.ply", "lidar")
    with pytest.raises(InputError, match="far.ply.*different frames"):
        fuse_files([a, Source(tmp_path / "far.ply", "photo")], 0.1)
    with pytest.raises(InputError, match="empty.ply.*no points"):
        fuse_files([a, Source(tmp_path / "empty.ply", "photo")], 0.1)


def test_photo_voxels_next_to_lidar_are_redundant_and_gaps_stay() -> None:
    from fusion.fuse.voxel import FusedVoxels, redundant_voxels, select_voxels

    xyz = np.array([[0.0, 0, 0], [0.02, 0, 0], [0.5, 0, 0], [0.03, 0.0, 0.0]])
    counts = np.array([[3, 0], [0, 2], [0, 4], [1, 1]])  # lidar, photo per voxel
    v = FusedVoxels(
        xyz, np.zeros((4, 3), np.uint8), np.zeros(4, bool), counts, np.ones(4), np.full(4, 0.01)
    )
    red = redundant_voxels(v, 0.025)
    assert red.tolist() == [False, True, False, False]  # the far photo voxel fills a gap
    kept = select_voxels(v, ~red)
    assert len(kept) == 3 and kept.counts[:, 0].tolist() == [3, 0, 1]
