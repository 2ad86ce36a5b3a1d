"""What each reference image is matched with, and over which depths: source views from the
sparse model, depth ranges from the sparse points it sees, and the dominant scene plane."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from fusion.dense.inputs import SfmScene
from fusion.types import F64

log = logging.getLogger(__name__)

_MIN_SHARED_POINTS = 8
_PRIOR_ANGLE_DEG = 6.0
"""Triangulation angles at or above this weigh fully in a source view's score."""


@dataclass(frozen=True)
class SourceChoice:
    """The source views of one reference image.

    Attributes:
        ref: the reference view's index.
        sources: source view indices, best first.
        scores: their scores (sum over shared points of an angle and a scale weight).
        median_angles_deg: their median triangulation angle with the reference.
    """

    ref: int
    sources: tuple[int, ...]
    scores: tuple[float, ...]
    median_angles_deg: tuple[float, ...]


def select_sources(
    scene: SfmScene, ref: int, count: int, min_angle_deg: float = 3.0
) -> SourceChoice:
    """Rank the other views by their shared sparse points with ``ref``.

    Each shared point weighs ``min(angle / 6°, 1)² × min(d_ref / d_src, d_src / d_ref)``, with
    ``angle`` the triangulation angle between the two rays to it and ``d`` its distances to the
    two centres (similar scale matches best); views sharing fewer than 8 points or with a median
    angle below ``min_angle_deg`` are not used.
    """
    centres = np.stack([v.centre_world for v in scene.views])
    own = scene.observations[ref]
    ranked: list[tuple[float, int, float]] = []
    for j in range(len(scene.views)):
        if j == ref:
            continue
        shared = np.intersect1d(own, scene.observations[j], assume_unique=True)
        if len(shared) < _MIN_SHARED_POINTS:
            continue
        X = scene.points[shared]
        a = X - centres[ref]
        b = X - centres[j]
        da = np.linalg.norm(a, axis=1)
        db = np.linalg.norm(b, axis=1)
        cosang = np.einsum("ij,ij->i", a, b) / np.maximum(da * db, 1e-12)
        angle = np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))
        median_angle = float(np.median(angle))
        if median_angle < min_angle_deg:
            continue
        w_angle = np.minimum(angle / _PRIOR_ANGLE_DEG, 1.0) ** 2
        w_scale = np.minimum(da, db) / np.maximum(np.maximum(da, db), 1e-12)
        ranked.append((float(np.sum(w_angle * w_scale)), j, median_angle))
    ranked.sort(key=lambda r: (-r[0], r[1]))
    best = ranked[:count]
    return SourceChoice(
        ref,
        tuple(r[1] for r in best),
        tuple(r[0] for r in best),
        tuple(r[2] for r in best),
    )


def _points_in_camera(scene: SfmScene, ref: int) -> F64:
    view = scene.views[ref]
    X = scene.points[scene.observations[ref]]
    return X @ view.R_cam_world.T + view.t_cam_world


def _frustum_depths(scene: SfmScene, ref: int) -> F64:
    """Depths in ``ref`` of every sparse point in front of it that projects into its image,
    whether ``ref`` observed it or not."""
    view = scene.views[ref]
    Xc = scene.points @ view.R_cam_world.T + view.t_cam_world
    z = Xc[:, 2]
    front = z > 1e-9
    u = view.K[0, 0] * Xc[front, 0] / z[front] + view.K[0, 2]
    v = view.K[1, 1] * Xc[front, 1] / z[front] + view.K[1, 2]
    inside = (u >= -0.5) & (u < view.width - 0.5) & (v >= -0.5) & (v < view.height - 0.5)
    return z[front][inside]


def depth_range(scene: SfmScene, ref: int, margin: float) -> tuple[float, float] | None:
    """(near, far) depths of ``ref``: the 1st..99th depth percentiles of its sparse points
    widened by ``margin`` × their extent on each side (near kept ≥ half the nearest point's
    depth); None when it sees fewer than 8 points in front.

    Its points are those it observes and, as well, every sparse point in its view frustum: a
    weakly textured foreground (an object, the floor before it) gives few points of its own in
    an image, and a range from the observed points alone can start behind it."""
    z_obs = _points_in_camera(scene, ref)[:, 2]
    z_obs = z_obs[z_obs > 0]
    if len(z_obs) < _MIN_SHARED_POINTS:
        return None
    lo, hi = np.percentile(z_obs, [1.0, 99.0])
    z_all = _frustum_depths(scene, ref)
    if len(z_all) >= _MIN_SHARED_POINTS:
        lo_all, hi_all = np.percentile(z_all, [1.0, 99.0])
        lo, hi = min(lo, lo_all), max(hi, hi_all)
    z_min = min(float(z_obs.min()), float(z_all.min()) if len(z_all) else np.inf)
    ext = max(hi - lo, 1e-3 * hi)
    near = max(lo - margin * ext, 0.5 * z_min)
    return float(near), float(hi + margin * ext)


def inverse_depths(near: float, far: float, count: int) -> F64:
    """``count`` depths from near to far, uniform in inverse depth (ascending)."""
    return np.sort(1.0 / np.linspace(1.0 / near, 1.0 / far, count))


def dominant_plane(
    points: F64, *, min_share: float = 0.25, iterations: int = 400, seed: int = 0
) -> tuple[F64, float] | None:
    """The plane ``n · x = c`` (world frame, unit ``n``) that most sparse points lie on (RANSAC,
    threshold 0.5 % of the cloud's extent, refined by least squares on its inliers); None when
    it holds fewer than ``min_share`` of the points."""
    if len(points) < 50:
        return None
    lo, hi = np.percentile(points, [2.0, 98.0], axis=0)
    tol = 0.005 * float(np.linalg.norm(hi - lo))
    rng = np.random.default_rng(seed)
    best = np.zeros(len(points), bool)
    for _ in range(iterations):
        p = points[rng.choice(len(points), 3, replace=False)]
        n = np.cross(p[1] - p[0], p[2] - p[0])
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            continue
        n /= norm
        inl = np.abs(points @ n - n @ p[0]) < tol
        if inl.sum() > best.sum():
            best = inl
    if best.sum() < min_share * len(points):
        return None
    P = points[best]
    mu = P.mean(axis=0)
    n = np.linalg.svd(P - mu, full_matrices=False)[2][2]
    return n, float(n @ mu)


def plane_families(
    scene: SfmScene,
    ref: int,
    near_far: tuple[float, float],
    count: int,
    margin: float,
    plane: tuple[F64, float] | None,
    plane_count: int | None = None,
) -> list[tuple[F64, F64]]:
    """The plane families swept for ``ref``: ``count`` fronto-parallel depths first, then
    (when ``plane`` is given) ``plane_count`` (default ``count``) planes parallel to it, in the
    reference camera frame, each as (normal (3,), ascending offsets (D,)) of the planes
    ``n · x_ref = c``."""
    families = [(np.array([0.0, 0.0, 1.0]), inverse_depths(*near_far, count))]
    if plane is None:
        return families
    view = scene.views[ref]
    n_ref = view.R_cam_world @ plane[0]
    c_pts = _points_in_camera(scene, ref) @ n_ref
    if np.median(c_pts) < 0:
        n_ref, c_pts = -n_ref, -c_pts
    lo, hi = np.percentile(c_pts, [1.0, 99.0])
    ext = max(hi - lo, 1e-3 * abs(hi))
    lo, hi = max(lo - margin * ext, 1e-3 * ext), hi + margin * ext
    if hi <= lo:
        return families
    families.append((n_ref, np.linspace(lo, hi, count if plane_count is None else plane_count)))
    return families
