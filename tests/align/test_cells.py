from __future__ import annotations

import numpy as np
import pytest
from align_data import room_points

from fusion.align.cells import _cell_moments_wide, cell_moments, planar_cells
from fusion.align.chunk import YawParams, analyse_xyz_int, voxel_units
from fusion.align.histogram import find_peak


def _ints(xyz_m: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.round(xyz_m / 0.001).astype(np.int32).T)


def test_packed_path_equals_the_wide_fallback() -> None:
    xyz = _ints(room_points(200_000, 31.0, seed=2))
    a = cell_moments(xyz, 20, 16)
    b = _cell_moments_wide(xyz, 20, 16)
    for name in ("points", "voxels", "sums", "second"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_very_wide_chunk_uses_the_fallback_and_still_works() -> None:
    xyz_m = room_points(100_000, 20.0, seed=4)
    xyz_m[:10] += [1.5e6, 1.5e6, 900.0]  # 1,500 km away: the packed key would not fit
    stats = analyse_xyz_int(_ints(xyz_m), np.full(3, 0.001), YawParams())
    assert abs(find_peak(stats.hist, 0.01).angle_deg - 20.0) < 0.05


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
    m = cell_moments(np.ascontiguousarray(pts), 20, 16)
    assert m.voxels.tolist() == [5]


def test_plane_normal_of_a_flat_patch() -> None:
    rng = np.random.default_rng(0)
    n = 5000
    pts = np.c_[rng.uniform(0, 0.32, n), rng.uniform(0, 0.32, n), np.full(n, 0.1)]
    m = cell_moments(_ints(pts), 20, 16)
    planes = planar_cells(m, np.full(3, 0.001))
    assert len(planes.normals) >= 1
    np.testing.assert_allclose(np.abs(planes.normals[:, 2]), 1.0, atol=1e-9)


@pytest.mark.parametrize("yaw", [0.0, 0.005, 23.0, 45.0, 67.3, 89.9, 89.995])
def test_chunk_yaw_error_within_0_02_deg(yaw: float) -> None:
    stats = analyse_xyz_int(
        _ints(room_points(1_500_000, yaw, seed=int(yaw * 7))), np.full(3, 0.001), YawParams()
    )
    peak = find_peak(stats.hist, 0.01)
    err = (peak.angle_deg - yaw + 45) % 90 - 45
    assert abs(err) <= 0.02, (yaw, peak)
    assert stats.floor_weight > 0


def test_voxel_units_rejects_scales_that_do_not_divide() -> None:
    assert voxel_units(np.full(3, 0.001), 0.02) == 20
    assert voxel_units(np.full(3, 0.01), 0.02) == 2
    with pytest.raises(ValueError, match="whole multiple"):
        voxel_units(np.full(3, 0.003), 0.02)
    with pytest.raises(ValueError, match="equal"):
        voxel_units(np.array([0.001, 0.001, 0.01]), 0.02)
