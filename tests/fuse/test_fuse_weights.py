"""Per-point weights of fuse_files (``value``, ``inverse_square``, ``range``) against
centroids computed by hand, streamed in small chunks from LAS and read whole from PLY."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fusion.errors import InputError
from fusion.fuse import PointWeight, Source, fuse_files
from fusion.io import read_cloud, write_cloud
from fusion.types import Cloud

_OFFSET = np.array([500_000.0, 5_400_000.0, 100.0])


def _points(n: int, seed: int) -> np.ndarray:
    """(n, 3) points inside the voxel [0, 1)³ (+ a UTM-like offset), on the 1 mm LAS grid."""
    rng = np.random.default_rng(seed)
    return np.round(rng.uniform(0.05, 0.95, (n, 3)), 3) + _OFFSET


def _expected(xyz: np.ndarray, w: np.ndarray) -> np.ndarray:
    return (w[:, None] * xyz).sum(axis=0) / w.sum()


def _fuse_one(path: Path, pw: PointWeight, weight: float = 2.0) -> tuple[np.ndarray, float]:
    res = fuse_files([Source(path, "lidar", weight, pw)], 1.0, chunk_points=7)
    assert len(res.voxels) == 1
    return res.voxels.xyz[0], float(res.voxels.weight[0])


def test_value_weights_from_a_las_attribute(tmp_path: Path) -> None:
    xyz = _points(50, 0)
    intensity = np.random.default_rng(1).integers(0, 1000, 50).astype(np.uint16)
    intensity[:3] = 0  # zero weight: these points do not move the centroid
    write_cloud(tmp_path / "a.las", Cloud(xyz=xyz, attributes={"intensity": intensity}))
    xyz = read_cloud(tmp_path / "a.las").xyz
    got, w = _fuse_one(tmp_path / "a.las", PointWeight("value", "intensity"))
    w_pt = intensity.astype(np.float64)
    np.testing.assert_allclose(got, _expected(xyz, w_pt), atol=1e-9)
    assert w == pytest.approx(2.0 * w_pt.sum())
    # Unweighted, the centroid is the plain mean: the weights made a difference.
    assert np.abs(got - xyz.mean(axis=0)).max() > 1e-3


def test_value_weights_clip_negative_values_to_zero(tmp_path: Path) -> None:
    xyz = _points(40, 2)
    conf = np.linspace(-1.0, 1.0, 40).astype(np.float32)
    write_cloud(tmp_path / "a.ply", Cloud(xyz=xyz, attributes={"confidence": conf}))
    got, w = _fuse_one(tmp_path / "a.ply", PointWeight("value", "confidence"), weight=1.0)
    w_pt = np.clip(conf.astype(np.float64), 0, None)
    np.testing.assert_allclose(got, _expected(xyz, w_pt), atol=1e-9)
    assert w == pytest.approx(w_pt.sum(), rel=1e-6)


def test_inverse_square_weights_halve_at_the_scale(tmp_path: Path) -> None:
    xyz = _points(60, 3)
    err = np.random.default_rng(4).uniform(0.0, 6.0, 60).astype(np.float32)
    write_cloud(tmp_path / "p.ply", Cloud(xyz=xyz, attributes={"reprojection_error": err}))
    pw = PointWeight("inverse_square", "reprojection_error", scale=1.5)
    got, w = _fuse_one(tmp_path / "p.ply", pw, weight=0.5)
    w_pt = 1.0 / (1.0 + (err.astype(np.float64) / 1.5) ** 2)
    np.testing.assert_allclose(got, _expected(xyz, w_pt), atol=1e-9)
    assert w == pytest.approx(0.5 * w_pt.sum(), rel=1e-6)
    one = pw(np.zeros((1, 3)), {"reprojection_error": np.array([1.5])}, "x")
    assert one[0] == pytest.approx(0.5)


def test_range_weights_favour_points_near_the_station(tmp_path: Path) -> None:
    xyz = _points(80, 5)
    write_cloud(tmp_path / "a.las", Cloud(xyz=xyz))
    xyz = read_cloud(tmp_path / "a.las").xyz
    station = tuple(_OFFSET + [-0.5, 0.5, 0.5])
    pw = PointWeight("range", scale=0.8, origin=station)  # type: ignore[arg-type]
    got, w = _fuse_one(tmp_path / "a.las", pw)
    r = np.linalg.norm(xyz - np.asarray(station), axis=1)
    w_pt = 1.0 / (1.0 + (r / 0.8) ** 2)
    np.testing.assert_allclose(got, _expected(xyz, w_pt), atol=1e-9)
    assert w == pytest.approx(2.0 * w_pt.sum())
    assert got[0] < xyz[:, 0].mean()  # pulled towards the station (x = −0.5)


def test_range_weights_default_to_the_frame_origin() -> None:
    xyz = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]])
    w = PointWeight("range", scale=5.0)(xyz, {}, "x")
    np.testing.assert_allclose(w, [0.5, 1.0 / (1.0 + 0.04)])


def test_a_missing_weight_attribute_names_the_file_and_the_choices(tmp_path: Path) -> None:
    write_cloud(tmp_path / "a.ply", Cloud(xyz=_points(10, 6), attributes={"quality": np.ones(10)}))
    with pytest.raises(InputError, match=r"a\.ply.*'reprojection_error'.*quality"):
        fuse_files(
            [Source(tmp_path / "a.ply", "photo", 1.0, PointWeight("value", "reprojection_error"))],
            1.0,
        )
