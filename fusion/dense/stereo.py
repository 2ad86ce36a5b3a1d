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

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from fusion.types import F64

F32 = np.ndarray
_INVALID = 2.0
_EPS = 1e-4
_OUTSIDE = -float(2**24)
"""The value of warped samples outside the source image. Interpolated with in-range
intensities (0..1) at any weight OpenCV's bilinear taps can take (≥ 1/1024), it stays below
−16,000, so any window up to 127 px wide that holds one has a negative mean (and its squares
stay well inside float32)."""
_FAR_OUT = -1e7
"""A source pixel coordinate far outside any image."""
_BAND_PX = 65536
"""Pixels per band of rows in a refinement pass (see :func:`_band_rows`)."""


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
    full_size_passes: int = 1
    full_size_steps: int = 3
    max_cost: float = 0.5


@dataclass
class DepthMap:
    """A reference image's depth estimate.

    Attributes:
        depth: (H, W) float32 depth along the camera's z axis (SfM units), 0 where unknown.
        cost: (H, W) float32 matching cost 1 − NCC (0..2) of the depth.
        cpu_s: CPU seconds of each step: ``sweep``, then ``refine_L`` per pyramid level L
            (0: full size).
    """

    depth: F32
    cost: F32
    cpu_s: dict[str, float] = field(default_factory=dict)


def relative_pose(ref: StereoView, src: StereoView) -> tuple[F64, F64]:
    """(R_src_ref, t_src_ref): ``x_src = R @ x_ref + t`` between the two camera frames."""
    R = src.R_cam_world @ ref.R_cam_world.T
    return R, src.t_cam_world - R @ ref.t_cam_world


def _box_kernel(window_px: int) -> F32:
    """(window_px, 1) float32 taps of a normalised box filter, for ``cv2.sepFilter2D``."""
    return np.full((window_px, 1), 1.0 / window_px, np.float32)


def _box(img: F32, kernel: F32, dst: F32 | None = None) -> F32:
    """Mean over each pixel's square window (borders reflected, as ``cv2.boxFilter``'s).

    A separable filter rather than ``cv2.boxFilter``: it sums each window directly (so a
    sample far out of range spoils only the windows holding it, not the rest of the row as a
    running sum would) and runs faster on float32."""
    return cv2.sepFilter2D(img, cv2.CV_32F, kernel, kernel, dst=dst)


@dataclass
class _NccRef:
    """The reference image's window statistics, shared by every hypothesis: of the whole
    image (:meth:`of`), or of a band of its rows (:meth:`rows`). All (h, W) float32.

    Attributes:
        kernel: the box filter's taps (:func:`_box_kernel`).
        grey: the reference intensities.
        mean: their window means.
        inv_std: 1 / (their window standard deviation + ε).
    """

    kernel: F32
    grey: F32
    mean: F32
    inv_std: F32

    def __post_init__(self) -> None:
        self._buf = [np.empty(self.grey.shape, np.float32) for _ in range(4)]
        self._invalid = np.full(self.grey.shape, _INVALID, np.float32)

    @staticmethod
    def of(grey: F32, window_px: int) -> _NccRef:
        """The statistics of ``grey`` (H, W) over ``window_px`` square windows."""
        kernel = _box_kernel(window_px)
        mean = _box(grey, kernel)
        var = _box(grey * grey, kernel) - mean * mean
        inv_std = (1.0 / (np.sqrt(np.maximum(var, 0.0)) + np.float32(_EPS))).astype(np.float32)
        return _NccRef(kernel, grey, mean, inv_std)

    def rows(self, lo: int, hi: int) -> _NccRef:
        """The statistics of rows ``lo:hi`` (the windows of their outer rows are the whole
        image's, so costs there are exact wherever the warped band covers their windows)."""
        return _NccRef(self.kernel, self.grey[lo:hi], self.mean[lo:hi], self.inv_std[lo:hi])

    def cost(self, warped: F32) -> F32:
        """1 − NCC of each pixel's window with the warped source ``warped`` (H, W), whose
        samples outside the source image are :data:`_OUTSIDE` (a window holding any costs 2).

        This runs once per hypothesis and source view: it works in place in buffers of its
        own, with OpenCV's element-wise operations (allocating and faulting in fresh arrays, or
        numpy's masked copies, would cost as much as the arithmetic), so the array returned is
        overwritten by the next call."""
        k = self.kernel
        mean, sq, cov, t = self._buf
        _box(warped, k, dst=mean)
        cv2.multiply(warped, warped, dst=t)
        _box(t, k, dst=sq)
        cv2.multiply(warped, self.grey, dst=t)
        _box(t, k, dst=cov)
        # A window holding an outside sample has a negative mean (see _OUTSIDE).
        outside = np.less(mean, 0.0).view(np.uint8)
        cv2.multiply(mean, mean, dst=t)
        cv2.subtract(sq, t, dst=sq)  # the window's variance
        cv2.max(sq, 0.0, dst=sq)
        cv2.sqrt(sq, dst=sq)
        cv2.add(sq, _EPS, dst=sq)
        cv2.multiply(mean, self.mean, dst=t)
        cv2.subtract(cov, t, dst=cov)
        cv2.multiply(cov, self.inv_std, dst=cov)
        cv2.divide(cov, sq, dst=cov)  # NCC
        np.subtract(np.float32(1.0), cov, out=cov)
        cv2.copyTo(self._invalid, outside, cov)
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
            cv2.min(s, c, dst=self._spare)
            cv2.max(s, c, dst=c)
            self.slots[i], self._spare = self._spare, s

    def mean(self, dst: F32) -> F32:
        """The mean of the slots, written into ``dst``."""
        np.copyto(dst, self.slots[0])
        for s in self.slots[1:]:
            cv2.add(dst, s, dst=dst)
        cv2.multiply(dst, 1.0 / len(self.slots), dst=dst)
        return dst


class _Argmin:
    """Winner-take-all over a stream of cost maps, keeping the neighbours' costs of the winner
    for a parabola (sub-step interpolation).

    Masked updates go through ``cv2.copyTo``: numpy's ``copyto(where=)`` of a speckled mask
    costs some 30 times as much."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.best = np.full(shape, np.inf, np.float32)
        self.index = np.zeros(shape, np.float32)
        self.before = np.full(shape, np.inf, np.float32)
        self.after = np.full(shape, np.inf, np.float32)
        self._inf = np.full(shape, np.inf, np.float32)
        self._j_map = np.empty(shape, np.float32)
        self._costs = [np.empty(shape, np.float32) for _ in range(2)]
        self._j = 0

    def slot(self) -> F32:
        """A buffer for the next cost map (the last one added is kept as its ``before``)."""
        return self._costs[self._j % 2]

    def add(self, cost: F32) -> None:
        """Add the cost map of hypothesis ``j`` (0, 1, ...: the number of maps before it)."""
        j = self._j
        if j > 0:
            cv2.copyTo(cost, np.equal(self.index, j - 1).view(np.uint8), self.after)
        better = cv2.compare(cost, self.best, cv2.CMP_LT)
        cv2.copyTo(cost, better, self.best)
        self._j_map.fill(j)
        cv2.copyTo(self._j_map, better, self.index)
        if j > 0:
            cv2.copyTo(self._costs[(j - 1) % 2], better, self.before)
        cv2.copyTo(self._inf, better, self.after)
        if cost is not self._costs[j % 2]:
            np.copyto(self._costs[j % 2], cost)
        self._j = j + 1

    def offset(self) -> F32:
        """Sub-step offset of the minimum in −0.5..0.5 (0 where a neighbour is missing)."""
        a, b, c = self.before, self.best, self.after
        ok = np.isfinite(a) & np.isfinite(c)
        den = np.where(ok, a - 2 * b + c, 1.0)
        off = np.where(ok & (den > 1e-6), 0.5 * (a - c) / np.maximum(den, 1e-6), 0.0)
        return np.clip(off, -0.5, 0.5).astype(np.float32)


def _plane_homographies(ref: StereoView, src: StereoView, n_ref: F64) -> tuple[F64, F64]:
    """(H_inf, E): the homography ref pixel → src pixel induced by the plane
    ``n_ref · x_ref = c`` is ``H_inf + E / c`` (both (3, 3))."""
    R, t = relative_pose(ref, src)
    Ki = np.linalg.inv(ref.K)
    return src.K @ R @ Ki, np.outer(src.K @ t, n_ref @ Ki)


def _pixel_rays(view: StereoView) -> F64:
    """(H, W, 3) rays K⁻¹ (u, v, 1) of every pixel (z component 1)."""
    h, w = view.grey.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    Ki = np.linalg.inv(view.K)
    return np.stack([Ki[i, 0] * u + Ki[i, 1] * v + Ki[i, 2] for i in range(3)], axis=-1)


def _warp_plane(src: StereoView, H: F64, size: tuple[int, int]) -> F32:
    """The source image warped into the reference by the homography ``H`` (reference pixel →
    source pixel); samples outside the source are :data:`_OUTSIDE`."""
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    return cv2.warpPerspective(
        src.grey, H, size, flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=_OUTSIDE
    )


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
    ncc = _NccRef.of(ref.grey, params.window_px)
    shape = ref.grey.shape
    h, w = shape
    wta = _Argmin(shape)
    k = min(params.best_k, len(sources))
    homographies = [_plane_homographies(ref, src, n_ref) for src in sources]
    for c in offsets:
        agg = _BestK(shape, k)
        for src, (H_inf, E) in zip(sources, homographies):
            agg.add(ncc.cost(_warp_plane(src, H_inf + E / c, (w, h))))
        wta.add(agg.mean(wta.slot()))
    step = np.diff(offsets).mean() if len(offsets) > 1 else 0.0
    c_best = offsets[wta.index.astype(np.int32)] + wta.offset() * step
    rays = _pixel_rays(ref)
    denom = rays[..., 0] * n_ref[0] + rays[..., 1] * n_ref[1] + rays[..., 2] * n_ref[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(denom > 1e-6, c_best / denom, 0.0)
    depth = np.where(depth > 0, depth, 0.0).astype(np.float32)
    cost = np.where(depth > 0, wta.best, _INVALID).astype(np.float32)
    return depth, cost


@dataclass
class _DepthWarp:
    """Where each reference pixel's window samples a source at the hypotheses of a refinement
    pass: the source pixel of the point at inverse depth ``ρ0 + j Δ`` (``ρ0`` the pixel's
    start, ``Δ`` its step) is ``(x0 + j gx, y0 + j gy)``.

    That is the first-order expansion of the exact, rational map in ρ about ρ0: its relative
    error grows as ``j Δ / ρ0`` times the source's depth change ratio, under 10⁻³ of the
    displacement over a pass's few steps (each a fraction of the sweep's inverse-depth spacing).
    So each hypothesis costs two multiply-adds and the remap; x0, gx, y0, gy are (H, W) float32.
    Pixels whose start point lies behind the source sample outside it."""

    src: StereoView
    x0: F32
    gx: F32
    y0: F32
    gy: F32

    @staticmethod
    def of(ref: StereoView, src: StereoView, rho0: F32, step: F32) -> _DepthWarp:
        """The maps of ``src`` about inverse depths ``rho0`` with steps ``step`` (H, W)."""
        R, t = relative_pose(ref, src)
        # The point at inverse depth ρ, times ρ, in the source's homogeneous pixels:
        # K_src R K_ref⁻¹ (u, v, 1) + K_src t ρ: affine in the pixel coordinates and in ρ.
        M = (src.K @ R @ np.linalg.inv(ref.K)).astype(np.float32)
        b = [float(x) for x in src.K @ t]
        h, w = ref.grey.shape
        u = np.arange(w, dtype=np.float32)
        v = np.arange(h, dtype=np.float32)
        num = []
        for i in range(3):
            a = np.add.outer(M[i, 1] * v + M[i, 2], M[i, 0] * u)
            num.append(cv2.scaleAdd(rho0, b[i], a, dst=a))
        behind = num[2] <= 0
        inv_den = cv2.divide(1.0, cv2.max(num[2], 1e-12))
        maps = []
        for i in range(2):
            x0 = cv2.multiply(num[i], inv_den, dst=num[i])
            # dx/dρ = (b_i − x0 b_2) / den, times the step.
            g = cv2.multiply(cv2.addWeighted(x0, -b[2], x0, 0.0, b[i]), inv_den)
            cv2.multiply(g, step, dst=g)
            x0[behind] = _FAR_OUT
            g[behind] = 0.0
            maps += [x0, g]
        return _DepthWarp(src, *maps)

    def rows(self, lo: int, hi: int) -> _DepthWarp:
        """The maps of reference rows ``lo:hi``."""
        return _DepthWarp(self.src, self.x0[lo:hi], self.gx[lo:hi], self.y0[lo:hi], self.gy[lo:hi])

    def warp(self, j: int, buf: list[F32]) -> F32:
        """Source intensities (h, W) at each reference pixel's point at hypothesis ``j``
        (:data:`_OUTSIDE` where that lies outside the source image), computed in the three
        (h, W) float32 arrays ``buf`` (the intensities are the last)."""
        mx, my, warped = buf
        cv2.scaleAdd(self.gx, float(j), self.x0, dst=mx)
        cv2.scaleAdd(self.gy, float(j), self.y0, dst=my)
        cv2.remap(
            self.src.grey,
            mx,
            my,
            cv2.INTER_LINEAR,
            dst=warped,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=_OUTSIDE,
        )
        return warped


def _band_rows(height: int, width: int, margin: int) -> list[tuple[int, int, int, int]]:
    """Bands of rows a refinement pass works on one at a time, as (lo, r0, r1, hi): rows
    ``r0:r1`` are computed from the warped rows ``lo:hi`` (``margin`` more on each side, for
    the windows). A band's few dozen arrays fit in the CPU's cache where a whole image's do not,
    which makes each operation on them about twice as fast."""
    step = max(1, _BAND_PX // width)
    return [
        (max(r0 - margin, 0), r0, min(r0 + step, height), min(r0 + step + margin, height))
        for r0 in range(0, height, step)
    ]


def _search(ncc: _NccRef, warps: Sequence[_DepthWarp], k: int, steps: int) -> _Argmin:
    """The best of the hypotheses ``−steps..steps`` of each pixel of one band of rows."""
    shape = ncc.grey.shape
    wta = _Argmin(shape)
    buf = [np.empty(shape, np.float32) for _ in range(3)]
    for j in range(-steps, steps + 1):
        agg = _BestK(shape, k)
        for wp in warps:
            agg.add(ncc.cost(wp.warp(j, buf)))
        wta.add(agg.mean(wta.slot()))
    return wta


def refine_depth(
    ref: StereoView,
    sources: Sequence[StereoView],
    depth: F32,
    step_inv: float,
    params: StereoParams,
    steps: int | None = None,
) -> tuple[F32, F32]:
    """Search ``±steps`` (default ``params.refine_steps``) offsets of ``step_inv`` in inverse
    depth around ``depth`` (pixels with depth 0 stay 0); returns the refined (depth, cost)."""
    ncc = _NccRef.of(ref.grey, params.window_px)
    valid = depth > 0
    # Pixels without a depth sample one point (inverse depth 1) at every hypothesis; their
    # windows still take part in their neighbours' costs.
    inv0 = np.where(valid, 1.0 / np.where(valid, depth, 1.0), 1.0).astype(np.float32)
    step = np.where(valid, np.float32(step_inv), 0.0).astype(np.float32)
    warps = [_DepthWarp.of(ref, src, inv0, step) for src in sources]
    k = min(params.best_k, len(sources))
    n = params.refine_steps if steps is None else steps
    h, w = depth.shape
    offset = np.empty((h, w), np.float32)
    best = np.empty((h, w), np.float32)
    for lo, r0, r1, hi in _band_rows(h, w, params.window_px // 2):
        wta = _search(ncc.rows(lo, hi), [wp.rows(lo, hi) for wp in warps], k, n)
        keep = slice(r0 - lo, r1 - lo)
        offset[r0:r1] = (wta.index[keep] - n) + wta.offset()[keep]
        best[r0:r1] = wta.best[keep]
    inv = inv0 + offset * np.float32(step_inv)
    ok = valid & (inv > 0)
    out = np.where(ok, 1.0 / np.where(ok, inv, 1.0), 0.0).astype(np.float32)
    return out, np.where(ok, best, _INVALID).astype(np.float32)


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
    cpu = {"sweep": -time.process_time()}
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
    cpu["sweep"] += time.process_time()
    step = _inverse_step(families[0][1])
    for lvl, passes, steps in refinement_schedule(params):
        cpu[f"refine_{lvl}"] = -time.process_time()
        ref_i = ref.scaled(lvl)
        srcs_i = srcs_l if lvl == level else [s.scaled(lvl) for s in sources]
        if depth.shape != ref_i.grey.shape:
            depth = _upsample(depth, ref_i.grey.shape)
        for _ in range(passes):
            step /= 2.0
            depth, cost = refine_depth(ref_i, srcs_i, smooth_depth(depth), step, params, steps)
        cpu[f"refine_{lvl}"] += time.process_time()
    keep = (cost <= params.max_cost) & (cost < _INVALID)
    depth = np.where(keep, depth, 0.0).astype(np.float32)
    return DepthMap(depth, cost.astype(np.float32), cpu)


def refinement_schedule(params: StereoParams) -> list[tuple[int, int, int]]:
    """The refinement passes, coarsest first, as (pyramid level, passes, ±steps): one pass at
    the sweep's level, ``refine_passes`` at each level between, and ``full_size_passes`` of
    ``±full_size_steps`` at full size (where a pass costs 4× the level below). Without a
    pyramid, ``refine_passes`` of ``±refine_steps`` at full size."""
    if params.levels == 0:
        return [(0, params.refine_passes, params.refine_steps)]
    between = [
        (lvl, params.refine_passes, params.refine_steps) for lvl in range(params.levels - 1, 0, -1)
    ]
    return [
        (params.levels, 1, params.refine_steps),
        *between,
        (0, params.full_size_passes, params.full_size_steps),
    ]


def _inverse_step(depths: F64) -> float:
    """The mean spacing in inverse depth of a fronto-parallel family's plane depths."""
    inv = 1.0 / np.asarray(depths, dtype=np.float64)
    return float(np.abs(np.diff(inv)).mean()) if len(inv) > 1 else 1e-3


def depth_normals(depth: F32, K: F64) -> F32:
    """(H, W, 3) float32 unit normals in the camera frame from a depth map (central
    differences of the back-projected points, facing the camera; 0 where undefined: at the
    border and next to pixels without depth).

    Written per coordinate on (H−2, W−2) float32 arrays: stacking (H, W, 3) points and
    ``np.cross`` cost several times as much."""
    h, w = depth.shape
    z = depth.astype(np.float32, copy=False)
    x = z * ((np.arange(w) - K[0, 2]) / K[0, 0]).astype(np.float32)
    y = z * ((np.arange(h) - K[1, 2]) / K[1, 1]).astype(np.float32)[:, None]
    du = [a[1:-1, 2:] - a[1:-1, :-2] for a in (x, y, z)]
    dv = [a[2:, 1:-1] - a[:-2, 1:-1] for a in (x, y, z)]
    n = [  # dv × du
        dv[1] * du[2] - dv[2] * du[1],
        dv[2] * du[0] - dv[0] * du[2],
        dv[0] * du[1] - dv[1] * du[0],
    ]
    norm = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    zc = z[1:-1, 1:-1]
    ok = (zc > 0) & (z[1:-1, 2:] > 0) & (z[1:-1, :-2] > 0) & (z[2:, 1:-1] > 0)
    ok &= (z[:-2, 1:-1] > 0) & (norm > 0)
    scale = np.where(ok, 1.0 / np.where(ok, norm, 1.0), 0.0).astype(np.float32)
    away = n[0] * x[1:-1, 1:-1] + n[1] * y[1:-1, 1:-1] + n[2] * zc > 0
    scale[away] *= -1.0
    out = np.zeros((h, w, 3), np.float32)
    for i in range(3):
        out[1:-1, 1:-1, i] = n[i] * scale
    return out
