"""Metrics against values computed by hand on tiny clouds."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.geometry import random_rotation
from fusion.metrics import (
    cloud_to_cloud,
    eigen_features,
    knn_stats,
    oriented_box,
    precision_recall_f,
    size_errors,
    transform_error,
)
from fusion.types import Sim3


def _grid(n: int, spacing: float) -> np.ndarray:
    g = np.arange(n) * spacing
    x, y = np.meshgrid(g, g)
    return np.c_[x.ravel(), y.ravel(), np.zeros(n * n)]


def test_knn_distance_of_a_grid_is_its_spacing() -> None:
    stats = knn_stats(_grid(30, 0.05), k=4)
    # Interior points have 4 neighbours at exactly the spacing; edge and corner points have
    # diagonal or second neighbours farther away.
    assert stats.percentiles[50] == pytest.approx(0.05, abs=1e-12)
    assert stats.nn_mean == pytest.approx(0.05, abs=1e-12)
    assert stats.mean > 0.05


def test_two_points() -> None:
    stats = knn_stats(np.array([[0.0, 0, 0], [3.0, 4.0, 0]]), k=1)
    assert stats.mean == pytest.approx(5.0) and stats.std == pytest.approx(0.0)


def test_plane_with_noise_is_planar_and_a_line_is_linear() -> None:
    rng = np.random.default_rng(0)
    plane = _grid(60, 0.01)
    plane[:, 2] = rng.normal(0, 1e-4, len(plane))
    f = eigen_features(plane, k=9)  # a 3 × 3 patch of the grid: isotropic in the plane
    assert np.median(f["planarity"]) == pytest.approx(1.0, abs=0.01)
    assert np.median(f["surface_variation"]) < 1e-3
    line = np.c_[rng.uniform(0, 1, 2000), rng.normal(0, 1e-4, (2000, 2))]
    assert np.median(eigen_features(line, k=30)["linearity"]) > 0.99
    ball = rng.normal(size=(3000, 3))
    assert np.median(eigen_features(ball, k=50)["sphericity"]) > 0.3


def test_fscore_at_tau_is_exact() -> None:
    ref = _grid(10, 1.0)  # 100 points
    ev = ref.copy()
    ev[:20, 2] = 0.5  # 20 points moved 0.5 off the reference
    ev = np.r_[ev, [[100.0, 100.0, 0.0]]]  # one far outlier
    r = cloud_to_cloud(ev, ref, tau=0.25)
    assert r.precision == pytest.approx(80 / 101)
    # Reference points: the 20 whose partner moved still have neighbours at distance 0.5 →
    # not within 0.25 (the grid spacing is 1), the other 80 are matched exactly.
    assert r.recall == pytest.approx(80 / 100)
    p, q = 80 / 101, 0.8
    assert r.fscore == pytest.approx(2 * p * q / (p + q))
    assert r.hausdorff == pytest.approx(np.hypot(91.0, 91.0))
    assert r.to_reference["median"] == pytest.approx(0.0)
    assert precision_recall_f(np.zeros(3), np.ones(3), 0.5) == (1.0, 0.0, 0.0)


def test_transform_error() -> None:
    rng = np.random.default_rng(1)
    T = Sim3(2.0, random_rotation(rng), rng.normal(size=3))
    Rz = Sim3.from_yaw(np.radians(0.5))
    e = transform_error(Sim3(2.02, T.R @ Rz.R, T.t + [0.1, 0, 0]), T)
    assert e.rotation_deg == pytest.approx(0.5, abs=1e-9)
    assert e.translation == pytest.approx(0.1, abs=1e-9)
    assert e.scale_rel == pytest.approx(0.01)


def test_oriented_box_of_a_rotated_bench() -> None:
    rng = np.random.default_rng(2)
    box = rng.uniform([-1.0, -0.225, 0], [1.0, 0.225, 0.45], (20_000, 3))
    R = Sim3.from_yaw(np.radians(37.0), (0, 0, 0))
    obb = oriented_box(R.apply(box) + [5.0, 3.0, 1.0])
    np.testing.assert_allclose(obb.extents, [2.0, 0.45, 0.45], atol=0.01)
    assert obb.yaw_deg == pytest.approx(37.0, abs=0.3)
    np.testing.assert_allclose(obb.centre, [5.0, 3.0, 1.225], atol=0.01)
    rows = size_errors(obb.extents, [2.0, 0.45, 0.45])
    assert abs(rows[0]["pct_diff"]) < 0.5


def test_standing_object_on_a_floor_is_measured_from_the_floor() -> None:
    from fusion.metrics.sizes import standing_object

    rng = np.random.default_rng(4)
    floor = np.column_stack(
        [rng.uniform(-1.5, 1.5, 60_000), rng.uniform(-1.5, 1.5, 60_000), np.zeros(60_000)]
    )
    floor[:, 2] = 0.5 + rng.normal(0, 0.001, len(floor))
    box = _box_surface(rng, np.array([0.8, 0.6, 1.2]), 40_000)  # centred at the origin
    a = np.radians(30.0)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    box = box @ R.T + np.array([0.0, 0.0, 0.5 + 0.6])
    box = box[box[:, 2] > 0.5 + 1e-3]  # the bottom face is hidden in the floor
    clutter = rng.uniform(-0.05, 0.05, (300, 3)) + np.array([1.3, 1.3, 0.6])  # a small thing
    seg = standing_object(np.vstack([floor, box, clutter]))
    assert abs(seg.floor_z - 0.5) < 0.002
    np.testing.assert_allclose(seg.box.extents, [0.8, 0.6, 1.2], rtol=0.01)
    assert abs(seg.box.yaw_deg - 30.0) < 1.0
    assert not seg.mask[-300:].any()  # the clutter is another component


def _box_surface(rng: np.random.Generator, size: np.ndarray, n: int) -> np.ndarray:
    """``n`` points uniformly on the surface of a box of ``size`` centred at the origin."""
    half = size / 2
    areas = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]] * 2)
    face = rng.choice(6, n, p=areas / areas.sum())
    p = rng.uniform(-1, 1, (n, 3))
    p[np.arange(n), face % 3] = np.where(face < 3, 1.0, -1.0)
    return p * half
