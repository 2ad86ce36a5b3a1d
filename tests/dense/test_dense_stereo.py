"""Depth maps of scenes with an analytically known depth."""

from __future__ import annotations

import numpy as np
from dense_scenes import plane_views

from fusion.dense.stereo import StereoParams, depth_normals, estimate_depth
from fusion.dense.views import inverse_depths


def _interior(shape: tuple[int, int], margin: int) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[margin:-margin, margin:-margin] = True
    return m


def test_two_view_plane_depth_within_0_2_percent() -> None:
    views, truth, _, _ = plane_views(2, size=(160, 120), baseline=1.2)
    families = [
        (np.array([0.0, 0.0, 1.0]), inverse_depths(truth.min() * 0.7, truth.max() * 1.3, 48))
    ]
    dm = estimate_depth(views[0], views[1:], families, StereoParams(levels=1, best_k=1))
    # Pixels whose point the source sees (the source is to the right: the left 40 columns of
    # the reference are outside it) and away from the image border.
    m = _interior(truth.shape, 10)
    m[:, -40:] = False
    rel = np.abs(dm.depth[m] - truth[m]) / truth[m]
    assert np.mean(dm.depth[m] > 0) > 0.97
    assert np.median(rel) <= 0.002
    assert np.percentile(rel, 90) <= 0.005


def test_sweep_alone_is_coarser_than_refinement() -> None:
    views, truth, _, _ = plane_views(2, size=(160, 120), baseline=1.2)
    families = [
        (np.array([0.0, 0.0, 1.0]), inverse_depths(truth.min() * 0.7, truth.max() * 1.3, 24))
    ]
    m = _interior(truth.shape, 10)
    m[:, -40:] = False
    errs = []
    for passes in (1, 3):
        p = StereoParams(levels=0, best_k=1, refine_passes=passes, refine_steps=2)
        dm = estimate_depth(views[0], views[1:], families, p)
        errs.append(np.median(np.abs(dm.depth[m] - truth[m]) / truth[m]))
    assert errs[1] < errs[0]


def test_normals_of_a_plane_depth_map() -> None:
    views, truth, normal, offset = plane_views(2, size=(160, 120))
    n = depth_normals(truth.astype(np.float32), views[0].K)
    n_world = n[20:-20, 20:-20].reshape(-1, 3) @ views[0].R_cam_world
    # The true normal, facing the reference camera.
    centre = -views[0].R_cam_world.T @ views[0].t_cam_world
    expected = normal if normal @ centre - offset > 0 else -normal
    cos = n_world @ expected
    assert np.min(cos) > 0.999
