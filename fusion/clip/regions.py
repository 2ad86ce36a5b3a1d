"""The built-in clippers: ``convex_hull``, ``camera_hull`` and ``camera_plane``.

Every region tests points in fixed-size blocks (memory per call is bounded whatever the chunk
size) after a cheap axis-aligned bounding-box test, so clipping tens of millions of points
streamed in chunks costs a few seconds per core.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError, cKDTree

from fusion.clip.base import ClipInputs, ClipperConfig, register_clipper
from fusion.errors import InputError
from fusion.types import F64, CameraView

_BLOCK = 262_144
B = NDArray[np.bool_]


# --------------------------------------------------------------------------- configs


class ConvexHullConfig(ClipperConfig):
    """Keep points inside the 3D convex hull of the reference cloud, grown by a margin."""

    type: Literal["convex_hull"] = "convex_hull"
    margin_m: float = Field(default=0.0, ge=0)
    """Grow the hull by this distance (each face moved outwards), in cloud units (m). The
    default 0 keeps the hull itself: on the synthetic example scene (clip_fuse.yaml) it keeps
    100 % of the object and removes 91.1 % of the backdrop (0.05 m: 89.8 %); grow it when the
    reference is sparser than the cloud being clipped."""
    outlier_k: int = Field(default=8, ge=0)
    """Before building the hull, drop reference points whose mean distance to their
    `outlier_k` nearest neighbours is an outlier (0 keeps every point)."""
    outlier_sigma: float = Field(default=3.0, gt=0)
    """Outlier threshold: median + this many robust standard deviations (1.4826 MAD) of the
    mean neighbour distance."""


class CameraHullConfig(ClipperConfig):
    """Keep points inside the 2D convex hull of the camera centres on the ground plane (x, y),
    grown by a margin, between a floor and a ceiling height (z)."""

    type: Literal["camera_hull"] = "camera_hull"
    margin_m: float = Field(default=0.5, ge=0)
    """Grow the 2D hull by this distance, m."""
    floor_z_m: float | None = None
    """Lowest kept z, m; unset: the lowest camera centre + `floor_offset_m`."""
    ceiling_z_m: float | None = None
    """Highest kept z, m; unset: the highest camera centre + `ceiling_offset_m`."""
    floor_offset_m: float = -2.0
    """Floor relative to the lowest camera centre when `floor_z_m` is unset, m."""
    ceiling_offset_m: float = 1.0
    """Ceiling relative to the highest camera centre when `ceiling_z_m` is unset, m."""


class CameraPlaneConfig(ClipperConfig):
    """The baseline: keep points in front of at least one camera and inside its image frustum."""

    type: Literal["camera_plane"] = "camera_plane"
    near_m: float = Field(default=0.05, ge=0)
    """Points closer than this to a camera's image plane do not count as in front of it, m."""
    far_m: float | None = Field(default=None, gt=0)
    """Points farther than this (depth along the optical axis) are not kept, m; unset: any."""
    border_px: float = 0.0
    """Widen (positive) or shrink (negative) each image frame by this many pixels."""


# --------------------------------------------------------------------------- helpers


def _blocks(n: int) -> list[slice]:
    return [slice(s, min(n, s + _BLOCK)) for s in range(0, n, _BLOCK)]


def _rank(points: F64, tol: float) -> int:
    if len(points) == 0:
        return 0
    centred = points - points.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    return int(np.sum(sv > tol * max(1.0, float(sv[0]) if len(sv) else 1.0)))


def remove_outliers(xyz: F64, k: int, sigma: float) -> B:
    """(N,) bool mask of the points kept by a statistical outlier filter.

    A point is an outlier when the mean distance to its ``k`` nearest neighbours exceeds the
    median of that distance by more than ``sigma`` robust standard deviations (1.4826 × MAD).
    """
    n = len(xyz)
    if k <= 0 or n <= k + 1:
        return np.ones(n, dtype=bool)
    d, _ = cKDTree(xyz).query(xyz, k=k + 1, workers=-1)
    mean_d = d[:, 1:].mean(axis=1)
    med = float(np.median(mean_d))
    mad = 1.4826 * float(np.median(np.abs(mean_d - med)))
    return np.asarray(mean_d <= med + sigma * max(mad, 1e-12), dtype=bool)


@dataclass
class _Box:
    lo: F64
    hi: F64

    def inside(self, xyz: F64) -> B:
        return np.asarray(np.all((xyz >= self.lo) & (xyz <= self.hi), axis=1), dtype=bool)


# --------------------------------------------------------------------------- convex hull


@dataclass
class ConvexHullRegion:
    """Inside a 3D convex polytope (the hull grown by its margin), tested exactly by its facet
    half-spaces.

    A point is inside when ``n·(x − centre) + d ≤ tol`` for every facet (unit outward normal
    ``n``; ``d`` already includes the margin). Points in the largest ball about the centre, or in
    the bounding box shrunk about it, that the facets allow are inside at once; the others meet
    the facets a group at a time, largest rejectors first, so an outside point costs a few
    facets. Coordinates are centred so that large (UTM) coordinates do not lose precision.
    (Point location in a Delaunay triangulation of the vertices, used before, missed inside
    points when growing the hull made near-degenerate tetrahedra.)

    Attributes:
        vertices: (V, 3) float64 polytope vertices (cloud frame).
        box: its bounding box (a fast pre-test).
        diagnostics: reference points, outliers removed, facets, volume.
        equations: (F, 4) float64 facet planes ``[n, d]`` relative to ``centre`` (grown).
        centre: (3,) float64 the point the equations are relative to (cloud frame).
    """

    vertices: F64
    box: _Box
    diagnostics: dict[str, Any]
    equations: F64
    centre: F64

    def contains(self, xyz: F64) -> B:
        """(N,) bool: points (N, 3) inside the grown hull (boundary included)."""
        out = np.zeros(len(xyz), dtype=bool)
        normals = np.ascontiguousarray(self.equations[:, :3])
        offsets = self.equations[:, 3:4]
        # Inside for sure: the largest ball about the centre, and the bounding box shrunk about
        # the centre by the largest factor, that the facets allow.
        r = max(0.0, float(-offsets.max()) - 1e-9)
        lo, hi = self.box.lo - self.centre, self.box.hi - self.centre
        reach = np.maximum(normals * lo, normals * hi).sum(axis=1)  # max of n·corner per facet
        t = float(np.min(-offsets[:, 0] / np.maximum(reach, 1e-300))) * (1 - 1e-9)
        ilo, ihi = lo * max(0.0, min(t, 1.0)), hi * max(0.0, min(t, 1.0))
        for sl in _blocks(len(xyz)):
            cols = np.ascontiguousarray(xyz[sl].T)  # (3, b): rows contiguous
            cols -= self.centre[:, None]
            inb = (cols[0] >= lo[0]) & (cols[0] <= hi[0])
            for a in (1, 2):
                inb &= (cols[a] >= lo[a]) & (cols[a] <= hi[a])
            cand = np.flatnonzero(inb)
            pts = cols[:, cand]
            far = np.einsum("ij,ij->j", pts, pts) > r * r
            inner = (pts[0] >= ilo[0]) & (pts[0] <= ihi[0])
            for a in (1, 2):
                inner &= (pts[a] >= ilo[a]) & (pts[a] <= ihi[a])
            far &= ~inner
            out[sl][cand[~far]] = True
            cand, pts = cand[far], pts[:, far]
            for g in range(0, len(offsets), _FACET_GROUP):
                if not len(cand):
                    break
                d = normals[g : g + _FACET_GROUP] @ pts  # (group, m)
                d += offsets[g : g + _FACET_GROUP]
                ok = np.all(d <= _HULL_TOL, axis=0)
                cand, pts = cand[ok], pts[:, ok]
            out[sl][cand] = True
        return out

    def describe(self) -> dict[str, Any]:
        """Type, vertex count, bounds and the hull's diagnostics."""
        return {
            "type": "convex_hull",
            "vertices": len(self.vertices),
            "bounds_min": self.box.lo.tolist(),
            "bounds_max": self.box.hi.tolist(),
            **self.diagnostics,
        }


_FACET_GROUP = 16
_HULL_TOL = 1e-9


def _facet_planes(points: F64, hull: ConvexHull, margin: float) -> tuple[F64, F64]:
    """(F, 4) distinct facet planes ``[n, d]`` of ``hull`` (of (M, 3) ``points``) grown by
    ``margin`` (m) and made relative to the returned (3,) centre, ordered so that the facets
    rejecting the most of a spread of probe points come first."""
    centre = points[hull.vertices].mean(axis=0)
    eq = hull.equations.copy()
    eq[:, 3] += eq[:, :3] @ centre - margin
    eq = np.unique(np.round(eq, 12), axis=0)  # coplanar triangles share one plane
    lo, hi = points.min(axis=0) - centre, points.max(axis=0) - centre
    span = hi - lo
    probe = np.random.default_rng(0).uniform(lo - span, hi + span, (4096, 3))
    rejected = ((probe @ eq[:, :3].T + eq[:, 3]) > _HULL_TOL).sum(axis=0)
    return eq[np.argsort(-rejected, kind="stable")], centre


def _hull(points: F64, name: str | None, what: str, dims: int) -> ConvexHull:
    need = dims + 1
    if len(points) < need:
        raise InputError(
            name,
            f"degenerate hull: {len(points)} {what} (after outlier removal)",
            expected=f"at least {need} points not all on one {'line' if dims == 2 else 'plane'}",
        )
    if _rank(points, 1e-9) < dims:
        shape = "collinear" if dims == 2 or _rank(points, 1e-9) <= 1 else "coplanar"
        raise InputError(
            name,
            f"degenerate hull: the {len(points)} {what} are {shape}",
            expected=f"points spanning {dims} dimensions",
        )
    try:
        return ConvexHull(points)
    except QhullError as exc:
        raise InputError(name, f"degenerate hull: {str(exc).splitlines()[0]}") from exc


def grown_hull_vertices(points: F64, margin: float, name: str | None, what: str) -> F64:
    """(V, D) vertices of the convex hull of (M, D) ``points`` with every face moved outwards by
    ``margin`` (D = 2 or 3).

    Raises:
        InputError: too few, collinear or coplanar points (a degenerate hull).
    """
    dims = points.shape[1]
    hull = _hull(points, name, what, dims)
    if margin <= 0:
        return np.asarray(points[hull.vertices], dtype=np.float64)
    eq = hull.equations.copy()  # normal · x + offset <= 0 inside, unit normals
    eq[:, -1] -= margin
    interior = points[hull.vertices].mean(axis=0)
    try:
        hs = HalfspaceIntersection(eq, interior)
    except QhullError as exc:
        raise InputError(name, f"degenerate hull: {str(exc).splitlines()[0]}") from exc
    return np.asarray(hs.intersections, dtype=np.float64)


def _build_convex_hull(cfg: ConvexHullConfig, inputs: ClipInputs) -> ConvexHullRegion:
    ref = inputs.reference
    if ref is None:
        raise InputError(None, "convex_hull needs a reference cloud", field="reference")
    keep = remove_outliers(ref, cfg.outlier_k, cfg.outlier_sigma)
    pts = ref[keep]
    verts = grown_hull_vertices(pts, cfg.margin_m, inputs.reference_name, "reference points")
    equations, centre = _facet_planes(pts, _hull(pts, None, "reference points", 3), cfg.margin_m)
    inputs.diagnostics["reference_inliers"] = keep
    return ConvexHullRegion(
        vertices=verts,
        box=_Box(verts.min(axis=0) - _HULL_TOL, verts.max(axis=0) + _HULL_TOL),
        diagnostics={
            "reference_points": len(ref),
            "reference_outliers_removed": int((~keep).sum()),
            "facets": len(equations),
            "volume_m3": float(ConvexHull(verts).volume),
            "margin_m": cfg.margin_m,
        },
        equations=equations,
        centre=centre,
    )


# --------------------------------------------------------------------------- camera hull


@dataclass
class CameraHullRegion:
    """A vertical prism: a 2D convex polygon (x, y) between two heights (z).

    Attributes:
        equations: (F, 3) edge lines ``a x + b y + c <= 0`` inside (unit normals, grown).
        z_range: (floor, ceiling) heights, m.
        box: the prism's bounding box.
    """

    equations: F64
    z_range: tuple[float, float]
    box: _Box

    def contains(self, xyz: F64) -> B:
        """(N,) bool: points (N, 3) inside the prism."""
        out = np.zeros(len(xyz), dtype=bool)
        A, c = self.equations[:, :2], self.equations[:, 2]
        for sl in _blocks(len(xyz)):
            block = xyz[sl]
            cand = np.flatnonzero(self.box.inside(block))
            if len(cand):
                d = block[cand, :2] @ A.T + c
                out[sl][cand] = np.all(d <= 1e-9, axis=1)
        return out

    def describe(self) -> dict[str, Any]:
        """Type, edges, heights and bounds."""
        return {
            "type": "camera_hull",
            "edges": len(self.equations),
            "floor_z_m": self.z_range[0],
            "ceiling_z_m": self.z_range[1],
            "bounds_min": self.box.lo.tolist(),
            "bounds_max": self.box.hi.tolist(),
        }


def _need_cameras(inputs: ClipInputs, what: str) -> list[CameraView]:
    if not inputs.cameras:
        raise InputError(inputs.cameras_name, f"{what} needs cameras", field="cameras")
    return inputs.cameras


def _build_camera_hull(cfg: CameraHullConfig, inputs: ClipInputs) -> CameraHullRegion:
    cams = _need_cameras(inputs, "camera_hull")
    centres = np.array([c.centre_world for c in cams])
    verts = grown_hull_vertices(centres[:, :2], cfg.margin_m, inputs.cameras_name, "camera centres")
    eq = ConvexHull(verts).equations
    floor = cfg.floor_z_m if cfg.floor_z_m is not None else centres[:, 2].min() + cfg.floor_offset_m
    ceil = (
        cfg.ceiling_z_m
        if cfg.ceiling_z_m is not None
        else centres[:, 2].max() + cfg.ceiling_offset_m
    )
    if ceil <= floor:
        raise InputError(
            inputs.cameras_name,
            f"camera_hull ceiling {ceil:.3f} m is not above its floor {floor:.3f} m",
            expected="ceiling_z_m > floor_z_m",
        )
    lo = np.array([*verts.min(axis=0), floor])
    hi = np.array([*verts.max(axis=0), ceil])
    return CameraHullRegion(eq, (float(floor), float(ceil)), _Box(lo, hi))


# --------------------------------------------------------------------------- camera plane


@dataclass
class CameraPlaneRegion:
    """The union of the cameras' viewing frustums (in front of the camera, inside the frame).

    Attributes:
        cameras: the views (cloud frame, metric depths).
        near_m: least depth, m.
        far_m: greatest depth, m (inf: unbounded).
        border_px: frame widening in pixels.
    """

    cameras: list[CameraView]
    near_m: float
    far_m: float
    border_px: float

    def contains(self, xyz: F64) -> B:
        """(N,) bool: points (N, 3) inside at least one camera's frustum."""
        out = np.zeros(len(xyz), dtype=bool)
        b = self.border_px
        for sl in _blocks(len(xyz)):
            block = xyz[sl]
            hit = np.zeros(len(block), dtype=bool)
            for cam in self.cameras:
                uv, z = cam.project(block)
                ok = (z > self.near_m) & (z < self.far_m)
                ok &= (uv[:, 0] >= -0.5 - b) & (uv[:, 0] <= cam.width - 0.5 + b)
                ok &= (uv[:, 1] >= -0.5 - b) & (uv[:, 1] <= cam.height - 0.5 + b)
                hit |= ok
            out[sl] = hit
        return out

    def describe(self) -> dict[str, Any]:
        """Type, camera count and depth limits."""
        return {
            "type": "camera_plane",
            "cameras": len(self.cameras),
            "near_m": self.near_m,
            "far_m": None if not np.isfinite(self.far_m) else self.far_m,
        }


def _build_camera_plane(cfg: CameraPlaneConfig, inputs: ClipInputs) -> CameraPlaneRegion:
    cams = _need_cameras(inputs, "camera_plane")
    far = np.inf if cfg.far_m is None else cfg.far_m
    return CameraPlaneRegion(list(cams), cfg.near_m, float(far), cfg.border_px)


register_clipper(
    "convex_hull",
    ConvexHullConfig,
    _build_convex_hull,
    "inside the 3D convex hull of the reference cloud (outliers removed), grown by a margin",
)
register_clipper(
    "camera_hull",
    CameraHullConfig,
    _build_camera_hull,
    "inside the 2D hull of the camera centres (grown), between floor and ceiling heights",
)
register_clipper(
    "camera_plane",
    CameraPlaneConfig,
    _build_camera_plane,
    "in front of the cameras and inside their image frustums (the baseline)",
)
