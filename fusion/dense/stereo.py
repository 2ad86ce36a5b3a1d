"""Depth maps by multi-view stereo: a plane sweep at a coarse level, then surface-following
refinement at finer levels, with a multi-view NCC cost.

Cost of a hypothesis at a pixel: for each source view, the normalised cross-correlation (NCC)
of the reference window and the source image warped onto the hypothesis, as ``1 − NCC`` (0 best,
2 worst; windows that leave a source image cost 2); the pixel's cost is the mean over its best
``best_k`` source views, so a view that is occluded there does not spoil the match.

* Plane sweep (at ``2**levels`` times coarser resolution): families of parallel planes, each
  image warped by the plane-induced homography (``cv2.warpPerspective``), NCC by box filters
  of products, winner-take-all with a parabola through the neighbouring planes' costs.
* Refinement (each finer level): the coarser depth map is upsampled, and each pixel searches a
  few offsets in inverse depth around it. Every pixel of a window is warped by its own
  upsampled depth plus the same offset, so the window follows the surface's slant: slanted
  surfaces (a floor at grazing angles) match as well as fronto-parallel ones.

All arrays are per image, vectorised over pixels; memory is a few images' worth per view.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from fusion.types import F64

F32 = np.ndarray
_INVALID = 2.0
_EPS = 1e-4


@dataclass
class StereoView:
    """One view as stereo needs it: a grey float32 image and its pinhole camera.

    Attributes:
        grey: (H, W) float32 intensities (0..1), undistorted.
        K: (3, 3) intrinsics in pixels of ``grey`` (pixel centres at integers).
        R_cam_world: (3, 3) rotation world → camera.
        t_cam_world: (3,) translation world → camera (SfM units).
    """

    grey: F32
    K: F64
    R_cam_world: F64
    t_cam_world: F64

    def __post_init__(self) -> None:
        self.grey = np.ascontiguousarray(self.grey, dtype=np.float32)
        self.grey_valid = np.dstack([self.grey, np.ones_like(self.grey)])

    def scaled(self, level: int) -> StereoView:
        """The view ``2**level`` times smaller (image by area averaging, intrinsics to match)."""
        if level == 0:
            return self
        img = self.grey
        for _ in range(level):
            img = cv2.pyrDown(img)
        h0, w0 = self.grey.shape
        h, w = img.shape
        S = np.diag([w / w0, h / h0, 1.0])
        K = S @ self.K
        K[0, 2] = (self.K[0, 2] + 0.5) * w / w0 - 0.5
        K[1, 2] = (self.K[1, 2] + 0.5) * h / h0 - 0.5
        return StereoView(img, K, self.R_cam_world, self.t_cam_world)


@dataclass(frozen=True)
class StereoParams:
    """Plain parameters of :func:`estimate_depth` (see :class:`~fusion.dense.DenseOptions`)."""

    num_depths: int = 96
    window_px: int = 7
    best_k: int = 3
    levels: int = 1
    refine_steps: int = 4
    refine_passes: int = 2
    max_cost: float = 0.5


@dataclass
class DepthMap:
    """A reference image's depth estimate.

    Attributes:
        depth: (H, W) float32 depth along the camera's z axis (SfM units), 0 where unknown.
        cost: (H, W) float32 matching cost 1 − NCC (0..2) of the depth.
    """

    depth: F32
    cost: F32


def relative_pose(ref: StereoView, src: StereoView) -> tuple[F64, F64]:
    """(R_src_ref, t_src_ref): ``x_src = R @ x_ref + t`` between the two camera frames."""
    R = src.R_cam_world @ ref.R_cam_world.T
    return R, src.t_cam_world - R @ ref.t_cam_world


class _NccRef:
    """The reference image's window statistics, shared by every hypothesis."""

    def __init__(self, grey: F32, window_px: int) -> None:
        self.ksize = (window_px, window_px)
        self.grey = grey
        self.mean = cv2.boxFilter(grey, -1, self.ksize)
        var = cv2.boxFilter(grey * grey, -1, self.ksize) - self.mean * self.mean
        self.std = np.sqrt(np.maximum(var, 0.0)) + np.float32(_EPS)

    def cost(self, warped: F32) -> F32:
        """1 − NCC of each pixel's window with ``warped`` (H, W, 2): the warped source and
        its coverage (1 inside the source image, 0 outside); windows not wholly inside cost 2.

        A zero border and a coverage channel, not NaN: OpenCV's box filter keeps running sums,
        so a NaN would spread along the whole row."""
        k = self.ksize
        means = cv2.boxFilter(warped, -1, k)
        grey = np.ascontiguousarray(warped[..., 0])
        mean = means[..., 0]
        var = cv2.boxFilter(grey * grey, -1, k) - mean * mean
        cov = cv2.boxFilter(grey * self.grey, -1, k) - mean * self.mean
        ncc = cov / (self.std * (np.sqrt(np.maximum(var, 0.0)) + np.float32(_EPS)))
        cost = 1.0 - ncc
        cost[means[..., 1] < 0.999] = _INVALID
        return cost.astype(np.float32, copy=False)


class _BestK:
    """Running mean of the ``k`` smallest of a stream of per-pixel costs."""

    def __init__(self, shape: tuple[int, ...], k: int) -> None:
        self.slots = [np.full(shape, _INVALID, np.float32) for _ in range(k)]

    def add(self, cost: F32) -> None:
        c = cost
        for i, s in enumerate(self.slots):
            lo = np.minimum(s, c)
            c = np.maximum(s, c)
            self.slots[i] = lo

    def mean(self) -> F32:
        out = self.slots[0].copy()
        for s in self.slots[1:]:
            out += s
        return out / np.float32(len(self.slots))


class _Argmin:
    """Winner-take-all over a stream of cost maps, keeping the neighbours' costs of the winner
    for a parabola (sub-step interpolation)."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.best = np.full(shape, np.inf, np.float32)
        self.index = np.zeros(shape, np.int32)
        self.before = np.full(shape, np.inf, np.float32)
        self.after = np.full(shape, np.inf, np.float32)
        self._last: F32 | None = None
        self._j = 0

    def add(self, cost: F32) -> None:
        j = self._j
        if j > 0:
            follows = self.index == j - 1
            self.after[follows] = cost[follows]
        better = cost < self.best
        self.best[better] = cost[better]
        self.index[better] = j
        self.before[better] = np.inf if self._last is None else self._last[better]
        self.after[better] = np.inf
        self._last = cost
        self._j = j + 1

    def offset(self) -> F32:
        """Sub-step offset of the minimum in −0.5..0.5 (0 where a neighbour is missing)."""
        a, b, c = self.before, self.best, self.after
        ok = np.isfinite(a) & np.isfinite(c)
        den = np.where(ok, a - 2 * b + c, 1.0)
        off = np.where(ok & (den > 1e-6), 0.5 * (a - c) / np.maximum(den, 1e-6), 0.0)
        return np.clip(off, -0.5, 0.5).astype(np.float32)


def _plane_homography(ref: StereoView, src: StereoView, n_ref: F64, c: float) -> F64:
    """Homography ref pixel → src pixel induced by the plane ``n_ref · x_ref = c``."""
    R, t = relative_pose(ref, src)
    return src.K @ (R + np.outer(t, n_ref) / c) @ np.linalg.inv(ref.K)


def _pixel_rays(view: StereoView) -> F64:
    """(H, W, 3) rays K⁻¹ (u, v, 1) of every pixel (z component 1)."""
    h, w = view.grey.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    Ki = np.linalg.inv(view.K)
    return np.stack([Ki[i, 0] * u + Ki[i, 1] * v + Ki[i, 2] for i in range(3)], axis=-1)


def sweep_family(
    ref: StereoView,
    sources: Sequence[StereoView],
    n_ref: F64,
    offsets: F64,
    params: StereoParams,
) -> tuple[F32, F32]:
    """Plane sweep over the planes ``n_ref · x_ref = c`` for ``c`` in ``offsets`` (ascending).

    Returns:
        (depth, cost): (H, W) float32 depth of the best plane (interpolated between planes;
        0 where the pixel's ray does not meet the planes in front) and its cost.
    """
    ncc = _NccRef(ref.grey, params.window_px)
    shape = ref.grey.shape
    h, w = shape
    wta = _Argmin(shape)
    k = min(params.best_k, len(sources))
    for c in offsets:
        agg = _BestK(shape, k)
        for src in sources:
            H = _plane_homography(ref, src, n_ref, float(c))
            warped = cv2.warpPerspective(
                src.grey_valid,
                H,
                (w, h),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0.0,
            )
            agg.add(ncc.cost(warped))
        wta.add(agg.mean())
    step = np.diff(offsets).mean() if len(offsets) > 1 else 0.0
    c_best = offsets[wta.index] + wta.offset() * step
    rays = _pixel_rays(ref)
    denom = rays[..., 0] * n_ref[0] + rays[..., 1] * n_ref[1] + rays[..., 2] * n_ref[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(denom > 1e-6, c_best / denom, 0.0)
    depth = np.where(depth > 0, depth, 0.0).astype(np.float32)
    cost = np.where(depth > 0, wta.best, _INVALID).astype(np.float32)
    return depth, cost


@dataclass
class _DepthWarp:
    """The source pixel of each reference pixel's point at depth d is
    ``(A[0] d + b[0], A[1] d + b[1]) / (A[2] d + b[2])``: A (3, H, W), b (3,)."""

    src: StereoView
    A: list[F32]
    b: F64

    @staticmethod
    def of(ref: StereoView, src: StereoView, rays: F64) -> _DepthWarp:
        R, t = relative_pose(ref, src)
        M = src.K @ R
        A = [
            (rays[..., 0] * M[i, 0] + rays[..., 1] * M[i, 1] + rays[..., 2] * M[i, 2]).astype(
                np.float32
            )
            for i in range(3)
        ]
        return _DepthWarp(src, A, src.K @ t)

    def warp(self, depth: F32) -> F32:
        """Source intensities and coverage (H, W, 2) at each reference pixel's point."""
        A, b = self.A, self.b.astype(np.float32)
        z = A[2] * depth + b[2]
        front = z > 1e-9
        inv = np.where(front, 1.0 / np.where(front, z, 1.0), 0.0).astype(np.float32)
        mx = np.where(front, (A[0] * depth + b[0]) * inv, -1e4).astype(np.float32)
        my = np.where(front, (A[1] * depth + b[1]) * inv, -1e4).astype(np.float32)
        return cv2.remap(
            self.src.grey_valid,
            mx,
            my,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0.0,
        )


def refine_depth(
    ref: StereoView,
    sources: Sequence[StereoView],
    depth: F32,
    step_inv: float,
    params: StereoParams,
) -> tuple[F32, F32]:
    """Search ``±refine_steps`` offsets of ``step_inv`` in inverse depth around ``depth``
    (pixels with depth 0 stay 0); returns the refined (depth, cost)."""
    ncc = _NccRef(ref.grey, params.window_px)
    rays = _pixel_rays(ref)
    warps = [_DepthWarp.of(ref, src, rays) for src in sources]
    valid = depth > 0
    inv0 = np.where(valid, 1.0 / np.where(valid, depth, 1.0), 0.0).astype(np.float32)
    shape = depth.shape
    wta = _Argmin(shape)
    k = min(params.best_k, len(sources))
    n = params.refine_steps
    for j in range(-n, n + 1):
        inv = np.maximum(inv0 + np.float32(j * step_inv), np.float32(1e-9))
        hyp = np.where(valid, 1.0 / inv, 0.0).astype(np.float32)
        agg = _BestK(shape, k)
        for wp in warps:
            agg.add(ncc.cost(wp.warp(hyp)))
        wta.add(agg.mean())
    inv = inv0 + ((wta.index - n) + wta.offset()) * np.float32(step_inv)
    ok = valid & (inv > 0)
    out = np.where(ok, 1.0 / np.where(ok, inv, 1.0), 0.0).astype(np.float32)
    return out, np.where(ok, wta.best, _INVALID).astype(np.float32)


def smooth_depth(depth: F32, sigma_px: float = 1.0) -> F32:
    """The depth map smoothed in inverse depth (5×5 median, then a Gaussian of ``sigma_px``
    normalised by the valid pixels), so that refinement windows follow a smooth surface rather
    than the previous estimate's noise; pixels with few valid neighbours get depth 0."""
    valid = (depth > 0).astype(np.float32)
    inv = np.where(depth > 0, 1.0 / np.where(depth > 0, depth, 1.0), 0.0).astype(np.float32)
    med = cv2.medianBlur(inv, 5)
    num = cv2.GaussianBlur(med * valid, (0, 0), sigma_px)
    den = cv2.GaussianBlur(valid, (0, 0), sigma_px)
    ok = (den > 0.5) & (num > 0) & (depth > 0)
    return np.where(ok, den / np.where(ok, num, 1.0), 0.0).astype(np.float32)


def _upsample(depth: F32, shape: tuple[int, int]) -> F32:
    """Nearest-valid upsampling of a depth map (bilinear in inverse depth where all 4 are set)."""
    valid = (depth > 0).astype(np.float32)
    inv = np.where(depth > 0, 1.0 / np.where(depth > 0, depth, 1.0), 0.0).astype(np.float32)
    size = (shape[1], shape[0])
    inv_up = cv2.resize(inv, size, interpolation=cv2.INTER_LINEAR)
    w_up = cv2.resize(valid, size, interpolation=cv2.INTER_LINEAR)
    near = cv2.resize(inv, size, interpolation=cv2.INTER_NEAREST)
    mixed = np.where(w_up > 0.999, inv_up, near)
    return np.where(mixed > 0, 1.0 / np.where(mixed > 0, mixed, 1.0), 0.0).astype(np.float32)


def estimate_depth(
    ref: StereoView,
    sources: Sequence[StereoView],
    families: Sequence[tuple[F64, F64]],
    params: StereoParams,
) -> DepthMap:
    """Depth map of ``ref`` from ``sources``.

    Args:
        ref: the reference view (full dense resolution).
        sources: its source views.
        families: plane families as (unit normal in the reference camera frame (3,),
            ascending plane offsets c (D,)) for the planes ``n · x_ref = c``.
        params: stereo parameters.

    Returns:
        The depth map at ``ref``'s resolution; pixels whose cost stays above
        ``params.max_cost`` get depth 0.
    """
    level = params.levels
    ref_l = ref.scaled(level)
    srcs_l = [s.scaled(level) for s in sources]
    depth: F32 | None = None
    cost: F32 | None = None
    for n_ref, offsets in families:
        d, c = sweep_family(ref_l, srcs_l, n_ref, offsets, params)
        if depth is None or cost is None:
            depth, cost = d, c
        else:
            better = c < cost
            depth = np.where(better, d, depth)
            cost = np.where(better, c, cost)
    assert depth is not None and cost is not None
    step = _inverse_step(families[0][1])
    for lvl in range(level, -1, -1):
        ref_i = ref.scaled(lvl)
        srcs_i = srcs_l if lvl == level else [s.scaled(lvl) for s in sources]
        if depth.shape != ref_i.grey.shape:
            depth = _upsample(depth, ref_i.grey.shape)
        for _ in range(params.refine_passes if lvl < level or level == 0 else 1):
            step /= 2.0
            depth, cost = refine_depth(ref_i, srcs_i, smooth_depth(depth), step, params)
    keep = (cost <= params.max_cost) & (cost < _INVALID)
    return DepthMap(np.where(keep, depth, 0.0).astype(np.float32), cost.astype(np.float32))


def _inverse_step(depths: F64) -> float:
    """The mean spacing in inverse depth of a fronto-parallel family's plane depths."""
    inv = 1.0 / np.asarray(depths, dtype=np.float64)
    return float(np.abs(np.diff(inv)).mean()) if len(inv) > 1 else 1e-3


def depth_normals(depth: F32, K: F64) -> F32:
    """(H, W, 3) float32 unit normals in the camera frame from a depth map (central
    differences of the back-projected points, facing the camera; 0 where undefined)."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    x = (u - K[0, 2]) / K[0, 0] * depth
    y = (v - K[1, 2]) / K[1, 1] * depth
    P = np.stack([x, y, depth], axis=-1)
    du = np.zeros_like(P)
    dv = np.zeros_like(P)
    du[:, 1:-1] = P[:, 2:] - P[:, :-2]
    dv[1:-1] = P[2:] - P[:-2]
    n = np.cross(dv, du)
    ok = depth > 0
    ok[:, 1:-1] &= (depth[:, 2:] > 0) & (depth[:, :-2] > 0)
    ok[1:-1] &= (depth[2:] > 0) & (depth[:-2] > 0)
    ok[[0, -1], :] = False
    ok[:, [0, -1]] = False
    norm = np.linalg.norm(n, axis=-1)
    ok &= norm > 0
    n = n / np.where(ok, norm, 1.0)[..., None]
    flip = np.sum(n * P, axis=-1) > 0
    n[flip] *= -1
    n[~ok] = 0
    return n.astype(np.float32)
