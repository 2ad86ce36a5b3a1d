"""Depth maps of scenes with an analytically known depth."""

from __future__ import annotations

import numpy as np
import pytest
from dense_scenes import plane_views, texture

from fusion.dense import stereo
from fusion.dense.stereo import StereoParams, depth_normals, estimate_depth, refine_depth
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


def test_refinement_in_bands_of_rows_is_that_of_the_whole_image(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    views, truth, _, _ = plane_views(3, size=(160, 120), baseline=1.2)
    start = (truth * 1.006).astype(np.float32)  # 0.6 % too far: some 1.5 steps of 1e-3 in ρ
    params = StereoParams(best_k=2)
    whole = refine_depth(views[0], views[1:], start, 1e-3, params)
    # Bands of 7 rows (3 of margin on each side for the 7 px windows), the last one shorter.
    monkeypatch.setattr(stereo, "_BAND_PX", 7 * 160)
    banded = refine_depth(views[0], views[1:], start, 1e-3, params)
    np.testing.assert_array_equal(banded[0], whole[0])
    np.testing.assert_array_equal(banded[1], whole[1])
    inner = _interior(truth.shape, 10)
    inner[:, -40:] = False
    rel = np.abs(whole[0] - truth)[inner] / truth[inner]
    assert np.median(rel) < 0.002


def test_windows_that_leave_the_source_image_cost_2() -> None:
    grey = texture(64)[:48]
    K = np.array([[60.0, 0.0, 31.5], [0.0, 60.0, 23.5], [0.0, 0.0, 1.0]])
    src = stereo.StereoView(grey, K, np.eye(3), np.zeros(3))
    # Reference pixel u samples the source at u − 5.3: columns 0..5 fall (partly) outside it.
    H = np.array([[1.0, 0.0, -5.3], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    warped = stereo._warp_plane(src, H, (64, 48))
    ref = np.where(warped >= 0, warped, 0.5).astype(np.float32)
    cost = stereo._NccRef.of(ref, 7).cost(warped)
    # A 7 px window centred up to 3 columns right of an outside sample holds it.
    assert np.all(cost[:, :9] == 2.0)
    assert np.all(cost[:, 9:] < 0.05)  # the same texture: NCC ≈ 1
