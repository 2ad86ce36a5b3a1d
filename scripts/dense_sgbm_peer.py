"""The dense benchmark's peer: plain OpenCV StereoSGBM on rectified neighbouring pairs, fused
by fusion's geometric consistency filter (what a competent user would write in an afternoon).

For each image: its neighbouring view (of fusion's chosen source views, the one with the
smallest triangulation angle), both rectified by
``cv2.stereoRectify`` from the SfM cameras, disparities by StereoSGBM (3-way, 5 px blocks,
P1/P2 = 8/32 · block², uniqueness 10, speckle filter, disparity range from the sparse points
the image sees), turned into depth in the image's own (undistorted) grid by z-buffered
splatting; the depth maps are then fused exactly as fusion's are (at least 2 agreeing views).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from fusion.dense.fuse import FusionView, fuse_depth_maps
from fusion.dense.inputs import load_sfm
from fusion.dense.options import DenseOptions
from fusion.dense.run import PreparedView, consistency_params, prepare_images
from fusion.dense.stereo import depth_normals
from fusion.dense.views import depth_range, select_sources
from fusion.io import write_cloud

BLOCK = 5


def _rectified_depth(
    a: PreparedView,
    b: PreparedView,
    img_a: np.ndarray,
    img_b: np.ndarray,
    near_far: tuple[float, float],
) -> np.ndarray:
    """Depth map of view ``a`` (its own grid) from SGBM on the rectified pair (a, b)."""
    h, w = img_a.shape
    R = b.R_cam_world @ a.R_cam_world.T
    t = b.t_cam_world - R @ a.t_cam_world
    zero = np.zeros(5)
    R1, R2, P1, P2, *_ = cv2.stereoRectify(
        a.K, zero, b.K, zero, (w, h), R, t.reshape(3, 1), alpha=-1
    )
    m1 = cv2.initUndistortRectifyMap(a.K, zero, R1, P1, (w, h), cv2.CV_32FC1)
    m2 = cv2.initUndistortRectifyMap(b.K, zero, R2, P2, (w, h), cv2.CV_32FC1)
    ra = cv2.remap(img_a, *m1, cv2.INTER_LINEAR)
    rb = cv2.remap(img_b, *m2, cv2.INTER_LINEAR)
    fTx = P2[0, 3]  # disparity d = x_a - x_b = -fTx / Z
    vertical = abs(P2[1, 3]) > abs(fTx)
    if vertical:  # rectified vertically: transpose so that epipolar lines are rows
        ra, rb, fTx = ra.T.copy(), rb.T.copy(), P2[1, 3]
    sign = 1.0 if fTx < 0 else -1.0
    if sign < 0:  # b lies to the left: mirror so that disparities are positive
        ra, rb = ra[:, ::-1].copy(), rb[:, ::-1].copy()
    d_lo = abs(fTx) / near_far[1]
    d_hi = abs(fTx) / near_far[0]
    min_d = int(np.floor(d_lo))
    num = int(np.ceil((d_hi - min_d + 1) / 16.0)) * 16
    sgbm = cv2.StereoSGBM_create(
        minDisparity=min_d,
        numDisparities=max(16, min(num, 16 * 24, (ra.shape[1] - max(min_d, 0) - 16) // 16 * 16)),
        blockSize=BLOCK,
        P1=8 * BLOCK * BLOCK,
        P2=32 * BLOCK * BLOCK,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    disp = sgbm.compute(ra, rb).astype(np.float32) / 16.0
    if sign < 0:
        disp = disp[:, ::-1]
    if vertical:
        disp = disp.T
    ok = disp > min_d
    Z = np.where(ok, abs(fTx) / np.where(ok, disp, 1.0), 0.0)
    ys, xs = np.nonzero(ok)
    z = Z[ys, xs]
    # Rectified camera a: x_rect = P1[:, :3] X_rect; back to a's frame by R1ᵀ.
    Kr = P1[:, :3]
    X = np.stack([(xs - Kr[0, 2]) / Kr[0, 0] * z, (ys - Kr[1, 2]) / Kr[1, 1] * z, z], 1) @ R1
    uv = X[:, :2] / X[:, 2:] * np.diag(a.K)[:2] + a.K[:2, 2]
    u, v = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
    keep = (u >= 0) & (u < w) & (v >= 0) & (v < h) & (X[:, 2] > 0)
    depth = np.full((h, w), np.inf, np.float32)
    np.minimum.at(depth, (v[keep], u[keep]), X[keep, 2].astype(np.float32))
    depth[~np.isfinite(depth)] = 0.0
    return depth


def run_sgbm(sfm_dir: str, out_dir: str) -> dict[str, Any]:
    """Run the peer on an SfM folder; returns points, time and the cloud's path."""
    t0 = time.perf_counter()
    opts = DenseOptions()
    scene = load_sfm(sfm_dir)
    out = Path(out_dir)
    prepared = prepare_images(scene, opts, out / "images", progress=False)
    greys = [cv2.imread(str(p.image), cv2.IMREAD_GRAYSCALE) for p in prepared]
    views: list[FusionView | None] = []
    neighbours = []
    for i, p in enumerate(prepared):
        choice = select_sources(scene, i, opts.num_source_views, opts.min_triangulation_angle_deg)
        near_far = depth_range(scene, i, opts.depth_margin)
        neighbours.append(list(choice.sources))
        if not choice.sources or near_far is None:
            views.append(None)
            continue
        # The neighbouring view: the smallest triangulation angle among the chosen sources.
        j = choice.sources[int(np.argmin(choice.median_angles_deg))]
        depth = _rectified_depth(p, prepared[j], greys[i], greys[j], near_far)
        rgb = cv2.imread(str(p.image))[:, :, ::-1].copy()
        normal = depth_normals(depth, p.K)
        views.append(
            FusionView(p.K, p.R_cam_world, p.t_cam_world, depth, normal, np.zeros_like(depth), rgb)
        )
    cloud = fuse_depth_maps(views, neighbours, consistency_params(opts))
    path = write_cloud(out / "sgbm_cloud.ply", cloud)
    return {"points": len(cloud), "time_s": time.perf_counter() - t0, "cloud": str(path)}
