from __future__ import annotations

import numpy as np
import pytest
from align_data import room_points

from fusion.align.axes import analyse_cloud
from fusion.align.cells import (
    _cell_moments_wide,
    cell_moments,
    grid_base,
    merge_moments,
    planar_cells,
)
from fusion.align.chunk import YawParams, voxel_units

ORIGIN = (0, 0, 0)


def _ints(xyz_m: np.ndarray) -> np.ndarray:
    q = np.round((xyz_m - xyz_m.min(axis=0)) / 0.001)
    return np.ascontiguousarray(q.astype(np.int32).T)


def _assert_same(a, b) -> None:
    for name in ("keys", "points", "voxels", "sums", "second"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_packed_path_equals_the_wide_fallback() -> None:
    xyz = _ints(room_points(200_000, 31.0, seed=2))
    base, first = grid_base(xyz, 20 * 32, ORIGIN)
    _assert_same(cell_moments(xyz, 20, 32, ORIGIN), _cell_moments_wide(xyz, 20, 32, base, first))


def test_moments_of_chunks_add_up_to_the_single_batch() -> None:
    xyz = _ints(room_points(300_000, 12.0, seed=3))
    whole = cell_moments(xyz, 20, 32, ORIGIN)
    # Chunks in scan order and interleaved (every cell split over many chunks): exact sums.
    for parts in (
        np.array_split(np.arange(xyz.shape[1]), 7),
        [np.arange(k, xyz.shape[1], 5) for k in range(5)],
    ):
        chunks = [cell_moments(np.ascontiguousarray(xyz[:, i]), 20, 32, ORIGIN) for i in parts]
        merged = merge_moments(chunks)
        for name in ("keys", "points", "sums", "second"):
            np.testing.assert_array_equal(getattr(merged, name), getattr(whole, name))
        assert (merged.voxels >= whole.voxels).all()  # occupancy is summed, not united


def test_very_wide_cloud_uses_the_fallback_and_still_works() -> None:
    xyz_m = room_points(100_000, 20.0, seed=4)
    xyz_m[:10] += [1.5e5, 1.5e5, 900.0]  # 150 km away: the packed key would not fit
    est = analyse_cloud(xyz_m, YawParams())
    assert abs(est.yaw_deg - 20.0) < 0.05


def test_voxel_occupancy_counts_distinct_voxels() -> None:
    # Eight points: four in one 2 cm voxel, four in four other voxels of the same cell.
    pts = np.array(
        [
            [1, 1, 1],
            [2, 2, 2],
            [3, 3, 3],
            [19, 19, 19],
            [21, 1, 1],
            [1, 21, 1],
            [1, 1, 21],
            [41, 41, 41],
        ],
        dtype=np.int32,
    ).T
    m = cell_moments(np.ascontiguousarray(pts), 20, 16, ORIGIN)
    assert m.voxels.tolist() == [5]


def test_plane_normal_and_weight_of_a_flat_patch() -> None:
    rng = np.random.default_rng(0)
    n = 20_000
    pts = np.c_[rng.uniform(0, 2, n), rng.uniform(0, 2, n), np.full(n, 0.0)]
    m = cell_moments(_ints(pts), 20, 32, ORIGIN)
    planes = planar_cells(m, np.full(3, 0.001), 0.64)
    assert len(planes.normals) >= 4
    np.testing.assert_allclose(np.abs(planes.normals[:, 2]), 1.0, atol=1e-9)
    # Interior cells: the plane passes through their centres, a full disc, weight ≈ 1; cells
    # at the patch's edge hold part of a disc and weigh less.
    assert (planes.weights > 0.95).sum() >= 4
    assert planes.weights.min() < 0.5
    denser = cell_moments(_ints(np.r_[pts, pts + 1e-4]), 20, 32, ORIGIN)
    np.testing.assert_allclose(
        np.sort(planar_cells(denser, np.full(3, 0.001), 0.64).weights),
        np.sort(planes.weights),
        rtol=0.05,
    )


@pytest.mark.parametrize("yaw", [0.0, 0.005, 23.0, 45.0, 67.3, 89.9, 89.995])
def test_yaw_error_within_0_02_deg(yaw: float) -> None:
    est = analyse_cloud(room_points(1_500_000, yaw, seed=int(yaw * 7)), YawParams())
    err = (est.yaw_deg - yaw + 45) % 90 - 45
    assert abs(err) <= 0.02, (yaw, est.peak)
    assert est.floor_weight > 0


def test_voxel_units_rejects_scales_that_do_not_divide() -> None:
    assert voxel_units(np.full(3, 0.001), 0.02) == 20
    assert voxel_units(np.full(3, 0.01), 0.02) == 2
    with pytest.raises(ValueError, match="whole multiple"):
        voxel_units(np.full(3, 0.003), 0.02)
    with pytest.raises(ValueError, match="equal"):
        voxel_units(np.array([0.001, 0.001, 0.01]), 0.02)
