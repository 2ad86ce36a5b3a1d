"""Geometric consistency between depth maps and their fusion into one cloud.

A reference pixel's point is projected into each of its source views; the source's depth there
is back-projected and reprojected into the reference. The source agrees when the reprojection
error, the relative depth difference and the normals' angle are within their bounds. A pixel
agreed on by at least ``min_consistent_views`` sources becomes one point: the mean of its own
and the agreeing sources' points, colours and normals. The agreeing source pixels are marked
used, so a surface seen by many views still gives one point per reference pixel, not one per
view.

A source that sees farther than the point along the ray through it (more than
``free_space_margin`` of the point's depth beyond it) sees through it: nothing opaque can be
there. Window matching extends a foreground surface a few pixels past its silhouette onto the
background behind ("fattening"), and those points, floating beside the object's edge, are
agreed on by the views that fattened the same way; the views that see past the edge refute
them. A point seen through by more than ``max_seen_through`` sources is dropped.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fusion.types import F64, Cloud


@dataclass
class FusionView:
    """One view's depth estimate, as fusion needs it.

    Attributes:
        K: (3, 3) intrinsics at the depth map's resolution.
        R_cam_world: (3, 3) world → camera rotation.
        t_cam_world: (3,) world → camera translation.
        depth: (H, W) float32 depth (0 = none).
        normal: (H, W, 3) float32 unit normals in the camera frame (0 = none).
        cost: (H, W) float32 matching cost 1 − NCC.
        rgb: (H, W, 3) uint8 colours.
    """

    K: F64
    R_cam_world: F64
    t_cam_world: F64
    depth: np.ndarray
    normal: np.ndarray
    cost: np.ndarray
    rgb: np.ndarray


@dataclass(frozen=True)
class ConsistencyParams:
    """Bounds of the geometric consistency check (see :class:`~fusion.dense.DenseOptions`)."""

    min_consistent_views: int = 2
    max_reprojection_error_px: float = 1.0
    max_relative_depth_error: float = 0.01
    max_normal_angle_deg: float = 30.0
    free_space_margin: float = 0.05
    max_seen_through: int = 1


def _backproject(view: FusionView, u: np.ndarray, v: np.ndarray, d: np.ndarray) -> F64:
    """(3, M) world points of pixels (u, v) at depths d (rows x, y, z: each contiguous)."""
    K, t = view.K, view.t_cam_world
    cam = np.empty((3, len(d)))
    np.multiply(u - K[0, 2], d / K[0, 0], out=cam[0])
    np.multiply(v - K[1, 2], d / K[1, 1], out=cam[1])
    cam[2] = d
    cam -= t[:, None]
    return _rotate(view.R_cam_world.T, cam)  # x_world = R^T (x_cam - t)


def _rotate(M: F64, X: F64) -> F64:
    """``M @ X`` for a (3, 3) matrix and (3, M) rows, written out per row (numpy's matmul
    is several times slower for this shape)."""
    out = np.empty((3, X.shape[1]))
    for i in range(3):
        np.multiply(X[0], M[i, 0], out=out[i])
        out[i] += M[i, 1] * X[1]
        out[i] += M[i, 2] * X[2]
    return out


def _project(view: FusionView, X: F64) -> tuple[F64, F64, F64]:
    """(u, v, z) of (3, M) world points in ``view``."""
    P = _rotate(view.R_cam_world, X)
    P += view.t_cam_world[:, None]
    z = P[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / z
        u = view.K[0, 0] * P[0] * inv + view.K[0, 2]
        v = view.K[1, 1] * P[1] * inv + view.K[1, 2]
    return u, v, z


def _world_normals(view: FusionView, flat: np.ndarray) -> F64:
    """(3, M) world normals of the view's pixels at flat indices ``flat``."""
    n = np.take(view.normal.reshape(-1, 3), flat, axis=0).T.astype(np.float64)
    return _rotate(view.R_cam_world.T, n)


class _Accumulator:
    """Sums over the views agreeing with a reference pixel's point ((3, M) rows)."""

    def __init__(self, X: F64, rgb: np.ndarray, normal: F64, ncc: F64) -> None:
        self.xyz = X.copy()
        self.rgb = rgb.T.astype(np.float64)
        self.normal = normal.copy()
        self.ncc = ncc.copy()
        self.count = np.zeros(X.shape[1], np.int32)

    def add(self, ok: np.ndarray, X: F64, rgb: np.ndarray, normal: F64, ncc: F64) -> None:
        """Add the (3, M) / (M,) values of every pixel, where ``ok``: multiplying by the mask
        costs less than gathering and scattering the agreeing subset."""
        w = ok.astype(np.float64)
        self.xyz += X * w
        self.rgb += rgb.T * w
        self.normal += normal * w
        self.ncc += ncc * w
        self.count += ok


@dataclass
class _SourceCheck:
    """A source view's verdict on the reference pixels: ``ok`` (M,) where it agrees,
    ``through`` (M,) where it sees through the point, the flat index of its pixel, and that
    pixel's (3, M) world point and normal."""

    ok: np.ndarray
    through: np.ndarray
    flat: np.ndarray
    X: F64
    normal: F64


def _check_source(
    ref: FusionView,
    src: FusionView,
    used: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    X: F64,
    n_world: F64,
    params: ConsistencyParams,
) -> _SourceCheck:
    """Which of the ref pixels (u, v) with (3, M) world points X the source agrees with."""
    us, vs, z = _project(src, X)
    h, w = src.depth.shape
    ok = (z > 0) & (us > -0.5) & (us < w - 0.5) & (vs > -0.5) & (vs < h - 0.5)
    ui = np.where(ok, np.rint(us), 0).astype(np.int64)
    vi = np.where(ok, np.rint(vs), 0).astype(np.int64)
    flat = vi * w + ui
    ds = np.take(src.depth.ravel(), flat).astype(np.float64)
    ok &= ds > 0
    # Whether the source's pixel was used by an earlier reference does not matter here: its
    # depth still says what the source sees along that ray.
    through = ok & (ds > z * (1.0 + params.free_space_margin))
    ok &= ~np.take(used.ravel(), flat)
    Xs = _backproject(src, ui.astype(np.float64), vi.astype(np.float64), ds)
    ur, vr, _ = _project(ref, Xs)
    err2 = (ur - u) ** 2 + (vr - v) ** 2
    ok &= err2 <= params.max_reprojection_error_px**2
    ok &= np.abs(z - ds) <= params.max_relative_depth_error * ds
    ns = _world_normals(src, flat)
    cos = ns[0] * n_world[0] + ns[1] * n_world[1] + ns[2] * n_world[2]
    ok &= cos >= np.cos(np.radians(params.max_normal_angle_deg))
    return _SourceCheck(ok, through, flat, Xs, ns)


def fuse_depth_maps(
    views: Sequence[FusionView | None],
    neighbours: Sequence[Sequence[int]],
    params: ConsistencyParams,
) -> Cloud:
    """Fuse the views' depth maps into one cloud in the world (SfM) frame.

    Args:
        views: per view its depth estimate, or None where it has none.
        neighbours: per view the views its pixels are checked against.
        params: consistency bounds.

    Returns:
        A Cloud with ``xyz``, ``rgb``, unit ``normals`` and attributes ``n_views`` (int32,
        the reference plus its agreeing views) and ``confidence`` (float32, 0..1: the mean
        NCC of the contributing pixels, clipped at 0, times the share of checked views that
        agreed).
    """
    used = [np.zeros(v.depth.shape, bool) if v is not None else None for v in views]
    parts: list[dict[str, np.ndarray]] = []
    for r, ref in enumerate(views):
        used_r = used[r]
        if ref is None or used_r is None:
            continue
        sources = [s for s in neighbours[r] if views[s] is not None]
        part = _fuse_reference(ref, r, sources, views, used, params)
        used_r[:] = True
        if part is not None:
            parts.append(part)
    if not parts:
        return Cloud(np.zeros((0, 3)), rgb=np.zeros((0, 3), np.uint8))
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return Cloud(
        cat["xyz"],
        rgb=cat["rgb"],
        normals=cat["normals"],
        attributes={"n_views": cat["n_views"], "confidence": cat["confidence"]},
        meta={"frame": "sfm"},
    )


def _fuse_reference(
    ref: FusionView,
    r: int,
    sources: Sequence[int],
    views: Sequence[FusionView | None],
    used: Sequence[np.ndarray | None],
    params: ConsistencyParams,
) -> dict[str, np.ndarray] | None:
    """The points of reference ``r``'s pixels that enough sources agree on; marks the agreeing
    source pixels used."""
    used_r = used[r]
    assert used_r is not None
    vi, ui = np.nonzero((ref.depth > 0) & ~used_r & np.any(ref.normal != 0, axis=-1))
    if len(vi) == 0 or len(sources) < params.min_consistent_views:
        return None
    u = ui.astype(np.float64)
    v = vi.astype(np.float64)
    X = _backproject(ref, u, v, ref.depth[vi, ui].astype(np.float64))
    flat_r = vi * ref.depth.shape[1] + ui
    n_world = _world_normals(ref, flat_r)
    ncc = np.clip(1.0 - ref.cost[vi, ui].astype(np.float64), 0.0, 1.0)
    acc = _Accumulator(X, ref.rgb[vi, ui], n_world, ncc)
    hits = []
    seen_through = np.zeros(len(vi), np.int32)
    for s in sources:
        src = views[s]
        used_s = used[s]
        assert src is not None and used_s is not None
        c = _check_source(ref, src, used_s, u, v, X, n_world, params)
        nccs = np.clip(1.0 - np.take(src.cost.ravel(), c.flat).astype(np.float64), 0.0, 1.0)
        acc.add(c.ok, c.X, np.take(src.rgb.reshape(-1, 3), c.flat, axis=0), c.normal, nccs)
        hits.append((s, c.ok, c.flat))
        seen_through += c.through
    keep = (acc.count >= params.min_consistent_views) & (seen_through <= params.max_seen_through)
    for s, ok, flat in hits:
        used_s = used[s]
        assert used_s is not None
        used_s.ravel()[flat[ok & keep]] = True
    if not keep.any():
        return None
    n = (acc.count[keep] + 1).astype(np.float64)
    normals = acc.normal[:, keep].T
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    conf = acc.ncc[keep] / n * (acc.count[keep] / len(sources))
    return {
        "xyz": acc.xyz[:, keep].T / n[:, None],
        "rgb": np.clip(np.round(acc.rgb[:, keep].T / n[:, None]), 0, 255).astype(np.uint8),
        "normals": normals.astype(np.float32),
        "n_views": (acc.count[keep] + 1).astype(np.int32),
        "confidence": conf.astype(np.float32),
    }
