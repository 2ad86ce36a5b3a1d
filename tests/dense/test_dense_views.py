"""Depth ranges of reference images from the sparse model."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fusion.dense.inputs import SfmScene
from fusion.dense.views import depth_range
from fusion.types import CameraView


def _scene(points: np.ndarray, observed: np.ndarray) -> SfmScene:
    """One camera at the origin looking along +z (100×100 px, f = 100) and the given points."""
    K = np.array([[100.0, 0.0, 49.5], [0.0, 100.0, 49.5], [0.0, 0.0, 1.0]])
    cam = CameraView("a.png", K, 100, 100, np.eye(3), np.zeros(3))
    return SfmScene(Path("."), Path("."), Path("."), [cam], [np.zeros(4)], points, [observed])


def test_depth_range_covers_unobserved_foreground_points_in_the_frustum() -> None:
    rng = np.random.default_rng(0)
    wall = np.column_stack([rng.uniform(-2, 2, (50, 2)), rng.uniform(6.0, 8.0, 50)])
    front = np.column_stack([rng.uniform(-0.5, 0.5, (20, 2)), np.full(20, 3.0)])
    outside = np.array([[5.0, 0.0, 1.0]] * 20)  # in front of the camera, out of its image
    only_wall = depth_range(_scene(wall, np.arange(50)), 0, 0.0)
    assert only_wall is not None and only_wall[0] > 5.9
    scene = _scene(np.vstack([wall, front, outside]), np.arange(50))  # the camera saw the wall
    near, far = depth_range(scene, 0, 0.0) or (0.0, 0.0)
    assert 1.5 <= near <= 3.0 and 7.9 <= far <= 8.0
