"""MVS scores against a mesh: accuracy, completeness, F, and what a camera can see."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.metrics.mvs import (
    Mesh,
    f_score,
    nearest_distance,
    sample_surface,
    score,
    surface_distance,
    visible_mask,
)
from fusion.types import CameraView


def _square(z: float, size: float = 1.0) -> Mesh:
    v = np.array([[0, 0, z], [size, 0, z], [size, size, z], [0, size, z]], dtype=np.float64)
    return Mesh(v, np.array([[0, 1, 2], [0, 2, 3]]))


def test_accuracy_completeness_f() -> None:
    plane = _square(0.0)
    rng = np.random.default_rng(0)
    n = 20_000
    pts = np.column_stack([rng.uniform(0, 0.5, n), rng.uniform(0, 1, n), np.zeros(n)])
    pts[: n // 10, 2] = 0.05  # 10 % of the points 5 cm off the surface
    d_pts = surface_distance(pts, [plane])
    assert np.allclose(d_pts[: n // 10], 0.05, atol=1e-5) and np.all(d_pts[n // 10 :] < 1e-5)
    samples = sample_surface(plane, 0.01)
    assert len(samples) == pytest.approx(10_000, rel=0.01)
    d_smp = nearest_distance(samples, pts)
    (s,) = score(d_pts, d_smp, [0.02])
    assert s.accuracy == pytest.approx(0.9)
    assert s.completeness == pytest.approx(np.mean(samples[:, 0] < 0.52), abs=0.02)
    assert s.f_score == pytest.approx(f_score(s.accuracy, s.completeness))
    assert f_score(0.0, 0.0) == 0.0


def test_face_resting_on_the_floor_is_not_visible() -> None:
    floor = Mesh(
        np.array([[-5, -5, 0], [5, -5, 0], [5, 5, 0], [-5, 5, 0]], dtype=np.float64),
        np.array([[0, 1, 2], [0, 2, 3]]),
    )
    top, bottom = _square(0.5), _square(0.0)  # bottom lies on the floor, seen from below only
    # A camera 3 m above the square's centre looking straight down (x right, y down, z forward).
    R = np.diag([1.0, -1.0, -1.0])
    centre = np.array([0.5, 0.5, 3.0])
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    cam = CameraView("c", K, 640, 480, R, -R @ centre)
    occluders = [floor, top]
    top_samples = sample_surface(top, 0.05) + [0, 0, 1e-4]
    under = sample_surface(bottom, 0.05) + [0, 0, 1e-4]
    assert visible_mask(top_samples, [cam], occluders, tol=1e-3).all()
    assert not visible_mask(under, [cam], occluders, tol=1e-3).any()
