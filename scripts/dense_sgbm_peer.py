"""The dense benchmark's peer: plain OpenCV StereoSGBM on rectified neighbouring pairs, fused
by fusion's geometric consistency filter (what a competent OpenCV user would write).

For each image (the reference): of its source views by fusion's view selection, the two with the
smallest triangulation angles; each pair rectified by ``cv2.stereoRectify`` from the SfM cameras
(rows or, for a mostly vertical baseline, columns as epipolar lines; mirrored when the source
lies on the left, so disparities are positive); StereoSGBM (3-way, 5 px blocks, P1/P2 = 8/32 ·
block², uniqueness 10, speckle filter, left-right check ``disp12MaxDiff = 1``, images padded so
that no column goes unmatched) over the disparities of fusion's depth range of the reference (at
most 384); each reference pixel looks up its disparity in the rectified grid and turns it into
depth along its own ray. The two pairs' depth maps are merged (both valid and within 1 %: their
mean; one valid: it), and the merged maps of all images are fused exactly as fusion's are (each
point agreed on by at least 2 other views).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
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
PAIRS_PER_IMAGE = 2
MAX_DISPARITIES = 384
MERGE_TOLERANCE = 0.01
"""Two pairs' depths of a pixel are merged when they differ by at most this share."""


@dataclass
class _Rectified:
    """One rectified pair, laid out so that SGBM's rows are the epipolar lines and the
    reference's disparities are positive.

    Attributes:
        ref, src: (h, w) uint8 rectified images (transposed and/or mirrored as said).
        R1: (3, 3) rotation reference camera → rectified reference camera.
        P1, P2: (3, 4) projections of the rectified cameras (of points in the rectified
            reference camera's frame).
        baseline_f: |f · baseline| in pixels × SfM units: depth = baseline_f / disparity.
        transposed: the rectified images were transposed (vertical baseline).
        mirrored: then mirrored left-right (the source lay on the left).
    """

    ref: np.ndarray
    src: np.ndarray
    R1: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    baseline_f: float
    transposed: bool
    mirrored: bool


def _rectify(a: PreparedView, b: PreparedView, img_a: np.ndarray, img_b: np.ndarray) -> _Rectified:
    h, w = img_a.shape
    R = b.R_cam_world @ a.R_cam_world.T  # x_b = R x_a + t
    t = b.t_cam_world - R @ a.t_cam_world
    zero = np.zeros(5)
    R1, R2, P1, P2, *_ = cv2.stereoRectify(
        a.K, zero, b.K, zero, (w, h), R, t.reshape(3, 1), alpha=-1
    )
    ma = cv2.initUndistortRectifyMap(a.K, zero, R1, P1, (w, h), cv2.CV_32FC1)
    mb = cv2.initUndistortRectifyMap(b.K, zero, R2, P2, (w, h), cv2.CV_32FC1)
    ra = cv2.remap(img_a, ma[0], ma[1], cv2.INTER_LINEAR)
    rb = cv2.remap(img_b, mb[0], mb[1], cv2.INTER_LINEAR)
    transposed = abs(P2[1, 3]) > abs(P2[0, 3])
    f_tx = P2[1, 3] if transposed else P2[0, 3]  # = f · T along the epipolar axis
    if transposed:
        ra, rb = ra.T, rb.T
    # The source's rectified coordinate is x_a + f·T / Z: with f·T > 0 it lies to the right of
    # the reference's, the disparity x_a − x_b is negative, and mirroring both makes it positive.
    mirrored = f_tx > 0
    if mirrored:
        ra, rb = ra[:, ::-1], rb[:, ::-1]
    return _Rectified(
        np.ascontiguousarray(ra),
        np.ascontiguousarray(rb),
        R1,
        P1,
        P2,
        abs(float(f_tx)),
        transposed,
        mirrored,
    )


def disparity_range(rect: _Rectified, near_far: tuple[float, float]) -> tuple[int, int]:
    """(minDisparity, numDisparities) of the pair over the reference's depth range (fusion's,
    from the sparse points in its view), 5 % wider on each side, at most 384 disparities (the
    nearest depths are dropped first)."""
    lo = rect.baseline_f / near_far[1] * 0.95
    hi = rect.baseline_f / near_far[0] * 1.05
    min_d = int(np.floor(lo))
    num = int(np.ceil((hi - min_d) / 16.0)) * 16
    return min_d, max(16, min(num, MAX_DISPARITIES))


def _sgbm(rect: _Rectified, min_d: int, num: int) -> np.ndarray:
    """(h, w) float32 disparities in the laid-out rectified reference (0: none)."""
    sgbm = cv2.StereoSGBM_create(
        minDisparity=min_d,
        numDisparities=num,
        blockSize=BLOCK,
        P1=8 * BLOCK * BLOCK,
        P2=32 * BLOCK * BLOCK,
        disp12MaxDiff=1,
        preFilterCap=63,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    # SGBM leaves the first minDisparity + numDisparities columns of the left image without a
    # match; pad both images on the left by as many so that every reference column gets one.
    pad = max(min_d, 0) + num
    ref = cv2.copyMakeBorder(rect.ref, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
    src = cv2.copyMakeBorder(rect.src, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
    disp = sgbm.compute(ref, src)[:, pad:].astype(np.float32) / 16.0
    disp[disp < max(min_d, 0) + 0.5] = 0.0  # SGBM marks "none" as minDisparity − 1
    return disp


def _depth_in_reference(
    view: PreparedView, shape: tuple[int, int], rect: _Rectified, disp: np.ndarray
) -> np.ndarray:
    """(H, W) float32 depth of each reference pixel from the disparity its ray meets in the
    rectified grid (nearest sample; 0 where none)."""
    h, w = shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(view.K).T
    r = rays @ rect.R1.T  # the rays in the rectified reference camera
    xr = rect.P1[0, 0] * r[..., 0] / r[..., 2] + rect.P1[0, 2]
    yr = rect.P1[1, 1] * r[..., 1] / r[..., 2] + rect.P1[1, 2]
    col, row = (yr, xr) if rect.transposed else (xr, yr)
    if rect.mirrored:
        col = disp.shape[1] - 1 - col
    d = cv2.remap(
        disp,
        col.astype(np.float32),
        row.astype(np.float32),
        cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0.0,
    )
    ok = (d > 0) & (r[..., 2] > 0)
    # Depth along the rectified z axis is baseline_f / d; along the reference ray (z = 1) the
    # point is (Z_rect / r_z) · ray, so the reference depth is Z_rect / r_z.
    z = np.where(ok, rect.baseline_f / np.where(ok, d, 1.0) / r[..., 2], 0.0)
    return z.astype(np.float32)


def _merge(depths: list[np.ndarray]) -> np.ndarray:
    """One depth map from a reference's pair maps: the mean where both agree within 1 %, the
    one that has a depth where only one has, nothing where they disagree."""
    if len(depths) == 1:
        return depths[0]
    a, b = depths[0], depths[1]
    both = (a > 0) & (b > 0)
    agree = both & (np.abs(a - b) <= MERGE_TOLERANCE * np.maximum(a, b))
    out = np.where(agree, 0.5 * (a + b), 0.0)
    out = np.where((a > 0) & ~both, a, out)
    return np.where((b > 0) & ~both, b, out).astype(np.float32)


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
        # The neighbours with the shortest baselines (smallest triangulation angles): wider
        # ones need more disparities than SGBM can search.
        by_angle = np.argsort(choice.median_angles_deg)[:PAIRS_PER_IMAGE]
        pair_depths = []
        for j in (choice.sources[k] for k in by_angle):
            rect = _rectify(p, prepared[j], greys[i], greys[j])
            disp = _sgbm(rect, *disparity_range(rect, near_far))
            pair_depths.append(_depth_in_reference(p, greys[i].shape, rect, disp))
        depth = _merge(pair_depths)
        rgb = cv2.imread(str(p.image))[:, :, ::-1].copy()
        normal = depth_normals(depth, p.K)
        views.append(
            FusionView(p.K, p.R_cam_world, p.t_cam_world, depth, normal, np.zeros_like(depth), rgb)
        )
    cloud = fuse_depth_maps(views, neighbours, consistency_params(opts))
    path = write_cloud(out / "sgbm_cloud.ply", cloud)
    return {"points": len(cloud), "time_s": time.perf_counter() - t0, "cloud": str(path)}
