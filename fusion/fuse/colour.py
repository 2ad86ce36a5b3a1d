"""Colour onto geometry: give uncoloured (LiDAR) points the colour of nearby coloured points, or
of the image pixels they project to in the views that see them.

Projection: for each view the depth points (the LiDAR geometry) are splatted into a z-buffer of
``cell_px``-pixel cells (nearest depth per cell); a query point is visible in the view when it
lies in the image, in front of the camera, and not farther than the z-buffer depth of its cell
plus a tolerance (``depth_tolerance_m + depth_tolerance_rel × depth``). Every point takes the
bilinearly sampled colour of the **nearest** view (camera centre distance) that sees it, so a
near view that is occluded for that point never colours it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from fusion.errors import InputError
from fusion.fuse.voxel import FusedVoxels
from fusion.types import F64, CameraView

U8 = NDArray[np.uint8]
B = NDArray[np.bool_]


def colour_from_nearest(
    xyz: F64, ref_xyz: F64, ref_rgb: U8, *, k: int = 4, max_distance_m: float = 0.05
) -> tuple[U8, B]:
    """Colour (N, 3) points from the inverse-distance weighted colour of their ``k`` nearest
    coloured reference points (M, 3) within ``max_distance_m`` (same frame, m).

    Returns:
        (N, 3) uint8 colours and the (N,) bool mask of points that found a neighbour.
    """
    n = len(xyz)
    rgb = np.zeros((n, 3), dtype=np.uint8)
    if n == 0 or len(ref_xyz) == 0:
        return rgb, np.zeros(n, dtype=bool)
    k = min(k, len(ref_xyz))
    d, idx = cKDTree(ref_xyz).query(xyz, k=k, distance_upper_bound=max_distance_m, workers=1)
    d = d.reshape(n, k)
    idx = idx.reshape(n, k)
    ok = np.isfinite(d)
    w = np.where(ok, 1.0 / np.maximum(d, 1e-6), 0.0)
    found = ok.any(axis=1)
    safe = np.where(ok, idx, 0)
    cols = ref_rgb[safe].astype(np.float64)
    wsum = w.sum(axis=1)
    mean = (w[:, :, None] * cols).sum(axis=1) / np.maximum(wsum, 1e-12)[:, None]
    rgb[found] = np.clip(np.round(mean[found]), 0, 255).astype(np.uint8)
    return rgb, found


@dataclass(frozen=True)
class ProjectionOptions:
    """Options of the projection colouring.

    Attributes:
        cell_px: z-buffer cell edge in pixels (larger fills gaps between sparse depth points).
        depth_tolerance_m: absolute depth slack of the visibility test, m.
        depth_tolerance_rel: relative depth slack (share of the depth).
        near_m: least depth in front of a camera, m.
    """

    cell_px: int = 2
    depth_tolerance_m: float = 0.03
    depth_tolerance_rel: float = 0.02
    near_m: float = 0.05


def zbuffer(view: CameraView, depth_xyz: F64, cell_px: int, near_m: float) -> F64:
    """(Hc, Wc) float64 nearest depth (m) of the (M, 3) depth points per cell of ``cell_px``
    pixels of ``view`` (inf where no point projects)."""
    hc = -(-view.height // cell_px)
    wc = -(-view.width // cell_px)
    buf = np.full(hc * wc, np.inf)
    uv, z = view.project(depth_xyz)
    cu = np.floor((uv[:, 0] + 0.5) / cell_px)
    cv = np.floor((uv[:, 1] + 0.5) / cell_px)
    ok = (z > near_m) & (cu >= 0) & (cu < wc) & (cv >= 0) & (cv < hc)
    idx = cv[ok].astype(np.int64) * wc + cu[ok].astype(np.int64)
    np.minimum.at(buf, idx, z[ok])
    return buf.reshape(hc, wc)


def visible_in_view(
    view: CameraView, xyz: F64, zbuf: F64, opts: ProjectionOptions
) -> tuple[B, F64]:
    """Which (N, 3) points ``view`` sees (inside the image, in front, not occluded by the
    z-buffer), and their (N, 2) pixel coordinates."""
    uv, z = view.project(xyz)
    inside = (
        (z > opts.near_m)
        & (uv[:, 0] >= -0.5)
        & (uv[:, 0] < view.width - 0.5)
        & (uv[:, 1] >= -0.5)
        & (uv[:, 1] < view.height - 0.5)
    )
    vis = np.zeros(len(xyz), dtype=bool)
    i = np.flatnonzero(inside)
    cu = np.floor((uv[i, 0] + 0.5) / opts.cell_px).astype(np.int64)
    cv = np.floor((uv[i, 1] + 0.5) / opts.cell_px).astype(np.int64)
    front = zbuf[cv, cu]
    vis[i] = z[i] <= front + opts.depth_tolerance_m + opts.depth_tolerance_rel * z[i]
    return vis, uv


def sample_bilinear(image: U8, uv: F64) -> F64:
    """(N, 3) float64 colours of an (H, W, 3) image at (N, 2) pixel coordinates (pixel centres at
    integers), clamped at the borders."""
    h, w = image.shape[:2]
    u = np.clip(uv[:, 0], 0, w - 1)
    v = np.clip(uv[:, 1], 0, h - 1)
    u0 = np.minimum(np.floor(u).astype(np.int64), w - 2) if w > 1 else np.zeros(len(u), np.int64)
    v0 = np.minimum(np.floor(v).astype(np.int64), h - 2) if h > 1 else np.zeros(len(v), np.int64)
    fu = (u - u0)[:, None]
    fv = (v - v0)[:, None]
    u1 = np.minimum(u0 + 1, w - 1)
    v1 = np.minimum(v0 + 1, h - 1)
    img = image.astype(np.float64)
    top = img[v0, u0] * (1 - fu) + img[v0, u1] * fu
    bottom = img[v1, u0] * (1 - fu) + img[v1, u1] * fu
    return np.asarray(top * (1 - fv) + bottom * fv)


def load_image(path: Path, view: CameraView) -> U8:
    """The (H, W, 3) uint8 RGB image of ``view``.

    Raises:
        InputError: missing or unreadable image, or one whose size differs from the camera's.
    """
    from PIL import Image, UnidentifiedImageError

    if not path.is_file():
        raise InputError(path, "image does not exist", expected=f"the photo of camera {view.name}")
    try:
        with Image.open(path) as im:
            arr = np.asarray(im.convert("RGB"))
    except (OSError, UnidentifiedImageError) as exc:
        raise InputError(path, f"unreadable image: {exc}") from exc
    if arr.shape[:2] != (view.height, view.width):
        raise InputError(
            path,
            f"image is {arr.shape[1]}×{arr.shape[0]} px",
            expected=f"{view.width}×{view.height} px as its camera says",
        )
    return arr


def colour_from_views(
    xyz: F64,
    views: Sequence[CameraView],
    images: Sequence[U8 | Path],
    depth_xyz: F64,
    opts: ProjectionOptions | None = None,
) -> tuple[U8, B, NDArray[np.int64]]:
    """Colour (N, 3) points from the nearest view that sees each of them.

    Args:
        xyz: (N, 3) points to colour (LiDAR frame, m).
        views: cameras in the same frame (metric depths).
        images: per view its (H, W, 3) uint8 image or image path.
        depth_xyz: (M, 3) points of the occluding geometry (the LiDAR cloud, typically
            including ``xyz``).
        opts: z-buffer and tolerance options.

    Returns:
        (N, 3) uint8 colours, (N,) bool seen by some view, (N,) int64 index of the view used
        (−1 where none).
    """
    opts = opts or ProjectionOptions()
    n = len(xyz)
    rgb = np.zeros((n, 3), dtype=np.uint8)
    best = np.full(n, np.inf)
    used = np.full(n, -1, dtype=np.int64)
    for j, view in enumerate(views):
        zbuf = zbuffer(view, depth_xyz, opts.cell_px, opts.near_m)
        vis, uv = visible_in_view(view, xyz, zbuf, opts)
        dist = np.linalg.norm(xyz - view.centre_world, axis=1)
        better = np.flatnonzero(vis & (dist < best))
        if len(better) == 0:
            continue
        img = images[j]
        image = load_image(img, view) if isinstance(img, Path) else img
        rgb[better] = np.clip(np.round(sample_bilinear(image, uv[better])), 0, 255)
        best[better] = dist[better]
        used[better] = j
    return rgb, used >= 0, used


def colour_voxels(
    voxels: FusedVoxels,
    method: str,
    *,
    views: Sequence[CameraView] | None = None,
    images: Sequence[U8 | Path] | None = None,
    depth_source: int = 0,
    k: int = 4,
    max_distance_m: float = 0.05,
    opts: ProjectionOptions | None = None,
) -> NDArray[np.uint8]:
    """Colour the fused voxels that have no colour of their own, in place.

    Args:
        voxels: the fused cloud; its ``rgb``/``coloured`` are updated.
        method: ``none``, ``nearest`` (from the nearest coloured voxels), ``projection`` (from
            the photos) or ``auto`` (projection where a view sees the voxel, then nearest).
        views, images: cameras (LiDAR frame) and their images, for projection.
        depth_source: index of the source whose voxels form the occluding depth (the LiDAR).
        k, max_distance_m: neighbours and search radius (m) of ``nearest``.
        opts: projection options.

    Returns:
        (V,) uint8 ``colour_source`` per voxel: 0 none, 1 own, 2 nearest, 3 projection.
    """
    from fusion.fuse.output import COLOUR_NEAREST, COLOUR_OWN, COLOUR_PROJECTION

    source = np.where(voxels.coloured, COLOUR_OWN, 0).astype(np.uint8)
    todo = np.flatnonzero(~voxels.coloured)
    if method == "none" or len(todo) == 0:
        return source
    if method in ("projection", "auto"):
        if not views or images is None:
            if method == "projection":
                raise InputError(None, "projection colouring needs cameras and photos")
        else:
            depth = voxels.xyz[voxels.counts[:, depth_source] > 0]
            rgb, seen, _ = colour_from_views(voxels.xyz[todo], views, images, depth, opts)
            hit = todo[seen]
            voxels.rgb[hit] = rgb[seen]
            voxels.coloured[hit] = True
            source[hit] = COLOUR_PROJECTION
            todo = todo[~seen]
    if method in ("nearest", "auto") and len(todo):
        own = np.flatnonzero(source == COLOUR_OWN)
        rgb, found = colour_from_nearest(
            voxels.xyz[todo], voxels.xyz[own], voxels.rgb[own], k=k, max_distance_m=max_distance_m
        )
        hit = todo[found]
        voxels.rgb[hit] = rgb[found]
        voxels.coloured[hit] = True
        source[hit] = COLOUR_NEAREST
    return source
