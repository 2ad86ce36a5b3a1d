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
        # Warped with the image, bilinearly: 255 where every tap that carries weight lies
        # inside the image (a uint8 mask warps several times faster than a second float
        # channel of the image would).
        self.coverage = np.full(self.grey.shape, 255, np.uint8)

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
        self.kernel = np.ones(self.ksize, np.uint8)
        self.grey = grey
        self.mean = cv2.boxFilter(grey, -1, self.ksize)
        var = cv2.boxFilter(grey * grey, -1, self.ksize) - self.mean * self.mean
        self.inv_std = (1.0 / (np.sqrt(np.maximum(var, 0.0)) + np.float32(_EPS))).astype(np.float32)
        self._buf = [np.empty(grey.shape, np.float32) for _ in range(4)]
        self._mask = np.empty(grey.shape, np.uint8)

    def cost(self, warped: F32, inside: np.ndarray) -> F32:
        """1 − NCC of each pixel's window with the warped source ``warped`` (H, W); windows
        not wholly ``inside`` (H, W) uint8, non-zero where the warped pixel lies inside the
        source image) cost 2.

        This runs once per hypothesis and source view: it works in place in buffers of its
        own (allocating and faulting in fresh arrays would cost as much as the arithmetic),
        so the array returned is overwritten by the next call."""
        k = self.ksize
        mean, sq, cov, t = self._buf
        cv2.boxFilter(warped, -1, k, dst=mean)
        cv2.multiply(warped, warped, dst=t)
        cv2.boxFilter(t, -1, k, dst=sq)
        cv2.multiply(warped, self.grey, dst=t)
        cv2.boxFilter(t, -1, k, dst=cov)
        np.multiply(mean, mean, out=t)
        np.subtract(sq, t, out=sq)  # the window's variance
        np.maximum(sq, 0.0, out=sq)
        np.sqrt(sq, out=sq)
        np.add(sq, np.float32(_EPS), out=sq)
        np.multiply(mean, self.mean, out=t)
        np.subtract(cov, t, out=cov)
        np.multiply(cov, self.inv_std, out=cov)
        np.divide(cov, sq, out=cov)  # NCC
        np.subtract(np.float32(1.0), cov, out=cov)
        # OpenCV's box filter keeps running sums, so samples outside the source are masked
        # here rather than set to NaN (a NaN would spread along the whole row).
        cv2.erode(inside, self.kernel, dst=self._mask)
        cov[self._mask == 0] = _INVALID
        return cov


class _BestK:
    """Running mean of the ``k`` smallest of a stream of per-pixel costs."""

    def __init__(self, shape: tuple[int, ...], k: int) -> None:
        self.slots = [np.full(shape, _INVALID, np.float32) for _ in range(k)]
        self._spare = np.empty(shape, np.float32)

    def add(self, cost: F32) -> None:
        """Merge ``cost`` into the sorted slots (``cost`` is overwritten)."""
        c = cost
        for i, s in enumerate(self.slots):
            lo = np.minimum(s, c, out=self._spare)
            np.maximum(s, c, out=c)
            self.slots[i], self._spare = lo, s

    def mean(self) -> F32:
        out = self.slots[0].copy()
        for s in self.slots[1:]:
            out += s
        out *= np.float32(1.0 / len(self.slots))
        return out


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
            np.copyto(self.after, cost, where=self.index == j - 1)
        better = cost < self.best
        np.copyto(self.best, cost, where=better)
        np.copyto(self.index, j, where=better)
        np.copyto(self.before, np.inf if self._last is None else self._last, where=better)
        np.copyto(self.after, np.inf, where=better)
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


def _warp_plane(src: StereoView, H: F64, size: tuple[int, int]) -> tuple[F32, np.ndarray]:
    """The source image and its coverage (255: wholly inside) warped into the reference by
    the homography ``H`` (reference pixel → source pixel)."""
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    warped = cv2.warpPerspective(src.grey, H, size, flags=flags, borderValue=0.0)
    cover = cv2.warpPerspective(src.coverage, H, size, flags=flags, borderValue=0)
    return warped, (cover == 255).view(np.uint8)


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
            agg.add(ncc.cost(*_warp_plane(src, H, (w, h))))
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
    """The source pixel of each reference pixel's point at inverse depth ρ is
    ``(A[0] + b[0] ρ, A[1] + b[1] ρ) / (A[2] + b[2] ρ)``: A (3, H, W) float32, b (3,).

    Written in inverse depth, a hypothesis costs one multiply-add per coordinate. Pixels
    without a depth have A = 0 and are given ρ = 1: they sample the epipole, as depth 0 did."""

    src: StereoView
    A: list[F32]
    b: list[float]

    @staticmethod
    def of(ref: StereoView, src: StereoView, valid: np.ndarray) -> _DepthWarp:
        R, t = relative_pose(ref, src)
        # A = K_src R K_ref⁻¹ (u, v, 1): affine in the pixel coordinates.
        M = (src.K @ R @ np.linalg.inv(ref.K)).astype(np.float32)
        h, w = ref.grey.shape
        u = np.arange(w, dtype=np.float32)
        v = np.arange(h, dtype=np.float32)
        A = [
            np.add.outer(np.float32(M[i, 1]) * v + np.float32(M[i, 2]), M[i, 0] * u)
            for i in range(3)
        ]
        if not valid.all():
            for a in A:
                a[~valid] = 0.0
        return _DepthWarp(src, A, [float(x) for x in src.K @ t])

    def warp(self, rho: F32, buf: list[F32]) -> tuple[F32, np.ndarray]:
        """Source intensities (H, W) at each reference pixel's point at inverse depth ``rho``,
        and where that point is in front of the source and inside its image (uint8 0/1).
        Computed in the four (H, W) float32 arrays ``buf`` (the intensities are one)."""
        A, b = self.A, self.b
        den, mx, my, warped = buf
        cv2.scaleAdd(rho, b[2], A[2], dst=den)  # the point's depth in the source, times ρ
        inside = den > 0
        np.maximum(den, np.float32(1e-12), out=den)
        np.reciprocal(den, out=den)
        cv2.scaleAdd(rho, b[0], A[0], dst=mx)
        np.multiply(mx, den, out=mx)
        cv2.scaleAdd(rho, b[1], A[1], dst=my)
        np.multiply(my, den, out=my)
        h, w = self.src.grey.shape
        inside &= (mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)
        cv2.remap(
            self.src.grey,
            mx,
            my,
            cv2.INTER_LINEAR,
            dst=warped,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        return warped, inside.view(np.uint8)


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
    valid = depth > 0
    warps = [_DepthWarp.of(ref, src, valid) for src in sources]
    inv0 = np.where(valid, 1.0 / np.where(valid, depth, 1.0), 1.0).astype(np.float32)
    step = np.where(valid, np.float32(step_inv), 0.0).astype(np.float32)
    shape = depth.shape
    wta = _Argmin(shape)
    k = min(params.best_k, len(sources))
    n = params.refine_steps
    buf = [np.empty(shape, np.float32) for _ in range(4)]
    for j in range(-n, n + 1):
        rho = np.maximum(cv2.scaleAdd(step, float(j), inv0), np.float32(1e-9))
        agg = _BestK(shape, k)
        for wp in warps:
            agg.add(ncc.cost(*wp.warp(rho, buf)))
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
