"""Geometric consistency and fusion of depth maps."""

from __future__ import annotations

import numpy as np
from dense_scenes import plane_views

from fusion.dense.fuse import ConsistencyParams, FusionView, fuse_depth_maps
from fusion.dense.stereo import depth_normals


def _true_views(n: int) -> tuple[list[FusionView], np.ndarray, float]:
    stereo, _, normal, offset = plane_views(n, size=(120, 90), baseline=0.5)
    views = []
    for s in stereo:
        h, w = s.grey.shape
        u, v = np.meshgrid(np.arange(w), np.arange(h))
        rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(s.K).T
        centre = -s.R_cam_world.T @ s.t_cam_world
        rays_w = rays @ s.R_cam_world
        depth = ((offset - normal @ centre) / (rays_w @ normal)).astype(np.float32)
        grey = (s.grey * 255).astype(np.uint8)
        views.append(
            FusionView(
                s.K,
                s.R_cam_world,
                s.t_cam_world,
                depth,
                depth_normals(depth, s.K),
                np.zeros_like(depth),
                np.dstack([grey, grey, grey]),
            )
        )
    return views, normal, offset


def _all_neighbours(n: int) -> list[list[int]]:
    return [[j for j in range(n) if j != i] for i in range(n)]


def test_point_seen_in_three_views_kept_floating_outlier_dropped() -> None:
    views, normal, offset = _true_views(3)
    ref = views[0]
    true_depth = ref.depth[40, 60]
    ref.depth[38:43, 58:63] *= 0.8  # floats in front of the plane: only view 0 has it
    cloud = fuse_depth_maps(views, _all_neighbours(3), ConsistencyParams())
    dist = np.abs(cloud.xyz @ normal - offset)
    assert len(cloud) > 1000
    assert dist.max() < 1e-3 * true_depth  # nothing off the plane: the outlier was dropped
    ray = np.linalg.inv(ref.K) @ np.array([60.0, 40.0, 1.0])
    X_out = (ray * 0.8 * true_depth - ref.t_cam_world) @ ref.R_cam_world
    assert np.linalg.norm(cloud.xyz - X_out, axis=1).min() > 0.1
    # The points kept are each agreed on by all three views.
    assert set(np.unique(cloud.attributes["n_views"])) == {3}
    assert np.all((cloud.attributes["confidence"] > 0) & (cloud.attributes["confidence"] <= 1))


def test_too_few_agreeing_views_drop_everything() -> None:
    views, _, _ = _true_views(3)
    cloud = fuse_depth_maps(views, _all_neighbours(3), ConsistencyParams(min_consistent_views=3))
    assert len(cloud) == 0


def test_each_surface_pixel_becomes_one_point() -> None:
    views, _, _ = _true_views(3)
    cloud = fuse_depth_maps(views, _all_neighbours(3), ConsistencyParams())
    # Points merge the agreeing pixels of the other views: far fewer points than valid pixels.
    valid = sum(int((v.depth > 0).sum()) for v in views)
    assert len(cloud) < 0.5 * valid
    assert cloud.normals is not None and cloud.rgb is not None


def _float_patch_into(view: FusionView, X: np.ndarray) -> None:
    """Writes world points ``X`` (M, 3) into ``view``'s depth map, as if its matching had put
    them there too (the normals of the patch stay the plane's)."""
    P = X @ view.R_cam_world.T + view.t_cam_world
    u = np.rint(view.K[0, 0] * P[:, 0] / P[:, 2] + view.K[0, 2]).astype(int)
    v = np.rint(view.K[1, 1] * P[:, 1] / P[:, 2] + view.K[1, 2]).astype(int)
    h, w = view.depth.shape
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    view.depth[v[inside], u[inside]] = P[inside, 2]


def test_a_patch_that_other_views_see_through_is_dropped() -> None:
    # A patch floating 20 % in front of the plane, put there by the matching of views 0 and 1
    # (as window matching extends a foreground edge onto the background in the views that see
    # it the same way): view 1 agrees with view 0, views 2 and 3 see the plane behind it.
    def with_patch() -> tuple[list[FusionView], np.ndarray]:
        views, _, _ = _true_views(4)
        ref = views[0]
        vi, ui = np.mgrid[36:45, 55:66]
        d = 0.8 * ref.depth[vi, ui].ravel().astype(np.float64)
        rays = np.stack([ui.ravel(), vi.ravel(), np.ones(d.size)], 1) @ np.linalg.inv(ref.K).T
        X = (rays * d[:, None] - ref.t_cam_world) @ ref.R_cam_world
        ref.depth[vi, ui] = d.reshape(vi.shape)
        _float_patch_into(views[1], X)
        return views, X

    def near_patch(cloud_xyz: np.ndarray, X: np.ndarray) -> int:
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(X).query(cloud_xyz)
        return int((dist < 0.01).sum())

    views, X = with_patch()
    kept = fuse_depth_maps(views, _all_neighbours(4), ConsistencyParams(min_consistent_views=1))
    assert near_patch(kept.xyz, X) == 0
    # The plane around it is kept, and the patch survives when seeing through is not checked.
    assert len(kept) > 1000
    views, X = with_patch()
    blind = ConsistencyParams(min_consistent_views=1, max_seen_through=4)
    assert near_patch(fuse_depth_maps(views, _all_neighbours(4), blind).xyz, X) > 20
