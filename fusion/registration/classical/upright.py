"""Coarse global registration of two **upright** clouds: FPFH + a 2-point RANSAC over yaw, scale
and translation, over scale hypotheses.

When both clouds are z-up (the LiDAR after ``align_axes``; the photo cloud levelled by the
gravity its cameras give, see :mod:`fusion.sfm.gravity`) the similarity between them has four
degrees of freedom plus the scale: a turn about z, a scale and a translation. Two point
correspondences fix all of them (yaw from their horizontal offsets, scale from their lengths,
translation from either point), where a general similarity needs three, so a sample is right
with probability ``w²`` rather than ``w³`` for an inlier share ``w``; and a sample whose
vertical and horizontal lengths do not scale alike is dropped before it is scored. That is
what makes a small photographed place findable in a whole building's scan with no region
picked: the target's features are computed on the whole voxelised scan (up to
``target_points_ratio × max_points`` voxels, not a thin random subset of them), and the few
right correspondences among many wrong ones still win.

Points inside planes (by their FPFH) are left out of the pairs, and every screened model is
scored by the share of structured source points it puts on the target's surfaces rather
than by its pairs. With the photographed object known (``hints.source_focus``, from the
cameras) the coarse voxel is set by the object's size and one point of each sample lies on
it.

The scale hypotheses, the refinement and the scoring of hypotheses are those of
:mod:`fusion.registration.classical.ransac` (see its docstring); only the matcher differs.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import Field
from scipy.spatial import cKDTree

from fusion.registration.base import register_registrator
from fusion.registration.classical.ransac import (
    _FeatureConfig,
    _FeatureRegistrator,
    robust_radius,
)
from fusion.registration.template import Estimate, Job
from fusion.types import F64, Sim3


class UprightFpfhConfig(_FeatureConfig):
    """FPFH + 2-point upright RANSAC (yaw, scale, translation) over scale hypotheses; both
    clouds must be z-up (the register stage levels the photo cloud by its cameras' gravity)."""

    type: Literal["upright_fpfh"] = "upright_fpfh"
    """`upright_fpfh`."""
    max_iterations: int = Field(default=200_000, gt=0)
    """At most this many two-point samples per scale hypothesis (in batches of 4,000, each
    screened on a share of the pairs); see `samples_per_pair`."""
    samples_per_pair: float = Field(default=20.0, gt=0)
    """Two-point samples drawn per scale hypothesis for each feature-space pair, at least
    20,000 and at most `max_iterations`: the second point of a sample is any pair, so the
    chance that it is a right one falls as the pairs grow in number. On the hard scene's
    dense cloud (a statue 0.1 % of a building's scan, 10,221 pairs) 20,000 samples found the
    right model in none of 8 seeds; 200,000 (with `top_models`) in 5 of 8, for about 3 s
    more per search."""
    max_points: int = Field(default=6000, gt=10)
    """At most this many source points enter the feature matching (random subset): with the
    coarse voxel set by the photographed object (`focus_voxels`) a photo cloud has tens of
    thousands, and the object a few per cent of them."""
    candidates_per_point: int = Field(default=3, ge=1)
    """Each source point is paired with its this-many nearest target points in feature space
    (the right one is often not the first among a building's many similar surfaces)."""
    target_points_ratio: float = Field(default=60.0, gt=0)
    """At most this many times `max_points` target voxels get features: the whole scan at the
    hypothesis's voxel, so the photographed part keeps its full density."""
    extent_ratio_range: tuple[float, float] = (0.05, 1.25)
    """Scale hypotheses span `[lo, hi] × R_target / R_source` (robust radii): the photographed
    place may be a twentieth of the scan's radius (one room of a building)."""
    hypothesis_step: float = Field(default=1.5, gt=1)
    """Ratio between successive scale hypotheses (each sample solves its own scale)."""
    max_scale_drift: float = Field(default=1.3, gt=1)
    """A sample whose scale is more than this factor from its hypothesis's is dropped (a bit
    over √`hypothesis_step`, so that neighbouring hypotheses just overlap): left free, the
    consensus drifts to shrunk copies of the source, which put more points near the target."""
    accept_fitness: float | None = Field(default=None, gt=0, le=1)
    """Stop at the first hypothesis whose coarse fitness reaches this; null: try every
    hypothesis (a scan's floor fits any scale well, so early stops are unsafe here)."""
    max_tilt_deg: float = Field(default=3.0, gt=0)
    """A sample whose vertical offset does not scale like its length within this angle (the
    pair would need a tilt) is dropped."""
    min_sample_spacing: float = Field(default=3.0, gt=0)
    """The two points of a sample are at least this many voxels apart horizontally (shorter
    baselines give a noisy yaw)."""
    mutual_filter: bool = False
    """Keep only mutual nearest neighbours in feature space (fewer, surer pairs)."""
    top_models: int = Field(default=5, ge=1)
    """Each hypothesis keeps this many distinct samples (yaw, scale, position) that put the
    most probe points on the target; each is refined and scored on the coarse clouds, and
    the best fitness stands. The probe count alone favours a building's wrong turns, whose
    floors and walls take as many probe points as the photographed room does: on the hard
    scene's dense cloud the right model was seldom the first but often among the first
    few, and refined it fits best (coarse fitness 0.80-0.84 against 0.6-0.7)."""
    focus_voxels: float | None = Field(default=12.0, gt=0)
    """With the photographed object known: the coarse voxel is its focus radius over this
    (instead of `voxel_fraction` × the source's robust radius, which a far-reaching floor
    makes too coarse to see the object). Null: `voxel_fraction`."""
    focus_reach: float | None = Field(default=1.5, gt=0)
    """With the photographed object known (the cameras' focus, see `hints.source_focus`), the
    first point of every two-point sample is a source point within this many focus radii of
    it (the object and what surrounds it, not the far floor that a hand-held camera sees at
    grazing angles); the second is any. Null: both anywhere."""
    max_flatness: float | None = Field(default=0.9, gt=0, le=1)
    """Points whose FPFH says they lie inside a plane (:func:`flatness` above this) are left
    out of the correspondences, in both clouds (null: keep all). A floor or wall point's
    feature matches any other floor or wall point, so in a photo cloud that is mostly floor
    such pairs drown the few right ones on the photographed object; the planes still count
    in the fine steps and the checks."""


_BATCH = 4000
"""Two-point samples drawn and scored at once."""
_MIN_SAMPLES = 20_000
"""Two-point samples per scale hypothesis however few the pairs (see `samples_per_pair`)."""
_SCREEN_PAIRS = 600
"""Correspondences every sample's model is first scored on (a random share)."""
_SCREEN_KEEP = 40
"""Models of a batch scored on the probe points after the screening."""
_PROBE = 800
"""Structured source points each screened model is scored on (geometry, not pairs)."""


def _features(f: Any) -> F64:
    return np.ascontiguousarray(np.asarray(f.data, dtype=np.float64).T)


_MIN_KEPT = 200
"""Points a cloud keeps for its correspondences however flat they are (the least flat)."""


def flatness(fpfh: F64) -> F64:
    """(N,) share of each (N, 33) FPFH feature's mass in the fullest bin of each of its three
    11-bin angle histograms, averaged: near 1 inside a plane (every neighbour's normal and
    offset angles alike), lower at edges, corners and curved detail."""
    blocks = fpfh.reshape(len(fpfh), 3, 11)
    total = np.maximum(blocks.sum(axis=2), 1e-12)
    return np.asarray((blocks.max(axis=2) / total).mean(axis=1))


def structured(fpfh: F64, max_flatness: float | None) -> np.ndarray:
    """Indices of the features at most ``max_flatness`` flat (:func:`flatness`); the
    ``_MIN_KEPT`` least flat when fewer pass; all without a limit."""
    if max_flatness is None:
        return np.arange(len(fpfh))
    flat = flatness(fpfh)
    keep = np.flatnonzero(flat <= max_flatness)
    if len(keep) < min(_MIN_KEPT, len(fpfh)):
        keep = np.argsort(flat)[: min(_MIN_KEPT, len(fpfh))]
    return keep


def upright_models(p: F64, q: F64, i: np.ndarray, j: np.ndarray) -> tuple[F64, F64, F64]:
    """(yaw rad, scale, translation) of the 4-DoF similarity mapping each sample's two source
    points ``p[i], p[j]`` onto the target points ``q[i], q[j]`` (z-up frames)."""
    dp, dq = p[j] - p[i], q[j] - q[i]
    yaw = np.arctan2(dq[:, 1], dq[:, 0]) - np.arctan2(dp[:, 1], dp[:, 0])
    scale = np.linalg.norm(dq, axis=1) / np.maximum(np.linalg.norm(dp, axis=1), 1e-12)
    c, s = np.cos(yaw), np.sin(yaw)
    mid_p, mid_q = 0.5 * (p[i] + p[j]), 0.5 * (q[i] + q[j])
    rx = c * mid_p[:, 0] - s * mid_p[:, 1]
    ry = s * mid_p[:, 0] + c * mid_p[:, 1]
    t = mid_q - scale[:, None] * np.stack([rx, ry, mid_p[:, 2]], axis=1)
    return yaw, scale, t


def fit_upright(p: F64, q: F64) -> F64:
    """The 4 × 4 least-squares yaw + scale + translation taking (N, 3) ``p`` onto ``q``."""
    mp, mq = p.mean(axis=0), q.mean(axis=0)
    a, b = p - mp, q - mq
    yaw = np.arctan2(
        np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])
    )
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    scale = float(np.sum((a @ R.T) * b) / max(float(np.sum(a * a)), 1e-12))
    T = np.eye(4)
    T[:3, :3] = scale * R
    T[:3, 3] = mq - scale * R @ mp
    return T


class UprightFpfh(_FeatureRegistrator):
    """FPFH correspondences, then a vectorised 2-point RANSAC over yaw, scale and translation."""

    _focus: tuple[F64, float] | None = None
    _frame: tuple[float, F64] = (1.0, np.zeros(3))

    def solve(self, job: Job) -> Estimate:
        """The base class's scale search, remembering the job's focus (start frame)."""
        cfg = self.cfg
        assert isinstance(cfg, UprightFpfhConfig)
        self._focus = None
        if job.source_focus is None:
            return super().solve(job)
        centre, radius = job.source_focus
        self._focus = (job.start.apply(np.asarray(centre)[None])[0], job.start.scale * radius)
        if cfg.focus_voxels is None:
            return super().solve(job)
        # The voxel fraction of the source's robust radius (as the base class measures it)
        # that makes the coarse voxel the focus radius over `focus_voxels`.
        src0 = job.start.apply(job.source)
        r_s = robust_radius(src0, np.median(src0, axis=0))
        fraction = min(0.5, self._focus[1] / cfg.focus_voxels / max(r_s, 1e-12))
        self.cfg = cfg.model_copy(update={"voxel_fraction": fraction})
        try:
            return super().solve(job)
        finally:
            self.cfg = cfg

    def _hypothesis(
        self, search: Any, s: float, voxel_fraction: float, seed: int
    ) -> tuple[float | None, Sim3 | None, dict[str, object]]:
        self._frame = (s, search.c_s)  # the hypothesis's source frame: s × (x − c_s)
        return super()._hypothesis(search, s, voxel_fraction, seed)

    def _near_focus(self, xyz: F64) -> np.ndarray:
        """Mask of the (hypothesis-frame) source points within ``focus_reach`` focus radii of
        the photographed object (all without a focus)."""
        cfg = self.cfg
        assert isinstance(cfg, UprightFpfhConfig)
        if self._focus is None or cfg.focus_reach is None:
            return np.ones(len(xyz), dtype=bool)
        s, c_s = self._frame
        centre = s * (self._focus[0] - c_s)
        near = np.linalg.norm(xyz - centre, axis=1) <= cfg.focus_reach * s * self._focus[1]
        return near if near.sum() >= _MIN_KEPT // 4 else np.ones(len(xyz), dtype=bool)

    def _match(self, src: Any, tgt: Any, voxel: float, seed: int) -> F64:  # type: ignore[override]
        """The 4 × 4 best upright similarity of the FPFH correspondences of the source and
        target :class:`~fusion.registration.preprocess.Features` (numpy sampler, ``seed``)."""
        return self._models(src, tgt, voxel, seed)[0]

    def _models(self, src: Any, tgt: Any, voxel: float, seed: int) -> list[F64]:
        """The 4 × 4 upright similarities of the ``top_models`` best distinct samples (most
        probe points on the target first) of the FPFH correspondences of the source and
        target :class:`~fusion.registration.preprocess.Features` (numpy sampler, ``seed``)."""
        cfg = self.cfg
        assert isinstance(cfg, UprightFpfhConfig)
        fs, ft = _features(src.fpfh), _features(tgt.fpfh)
        near = self._near_focus(src.xyz)
        ks, kt = structured(fs, cfg.max_flatness), structured(ft, cfg.max_flatness)
        p, q = self._correspondences(src.xyz[ks], tgt.xyz[kt], fs[ks], ft[kt])
        if len(p) < 3:
            raise ValueError("too few correspondences")
        # One point of each sample near the photographed object (when known), the other
        # anywhere: the object's pairs are the likeliest right, and the room around it tells
        # the right turn from the object's own symmetric twins.
        first = np.flatnonzero(self._near_focus(p))
        samples = min(cfg.max_iterations, max(_MIN_SAMPLES, int(cfg.samples_per_pair * len(p))))
        dist = cfg.distance_factor * voxel
        rng = np.random.default_rng(seed)
        probe = self._probe(src.xyz[ks], near[ks], rng)
        tree = cKDTree(tgt.xyz)
        kept = _Models(cfg.top_models, cfg.min_sample_spacing * voxel)
        for _ in range(max(1, samples // _BATCH)):
            i, j = first[rng.integers(0, len(first), _BATCH)], rng.integers(0, len(p), _BATCH)
            keep = self._plausible(p, q, i, j, voxel)
            if not keep.any():
                continue
            yaw, scale, t = upright_models(p, q, i[keep], j[keep])
            # Screen every model on a random share of the pairs, count the best few on all,
            # and keep the one that puts the most probe points on the target's surfaces.
            screen = rng.choice(len(p), min(len(p), _SCREEN_PAIRS), replace=False)
            rough = self._count(p[screen], q[screen], yaw, scale, t, dist)
            top = np.argsort(-rough)[:_SCREEN_KEEP]
            yaw, scale, t = yaw[top], scale[top], t[top]
            # (A wrong model can gather more pairs than the right one: FPFH of a photo cloud
            # and of a scan agree on few points, and a room repeats its edges.)
            kept.add(self._overlap(probe, tree, yaw, scale, t, dist), yaw, scale, t)
        if not kept.models:
            raise ValueError("no plausible sample")
        # The samples' own models: a least-squares refit over their inliers, wrong pairs
        # among them, would shrink the scale (regression dilution); ICP refines them next.
        return [_matrix(yaw, scale, t) for _, yaw, scale, t in kept.models]

    @staticmethod
    def _probe(xyz: F64, near: np.ndarray, rng: np.random.Generator) -> F64:
        """Up to ``_PROBE`` of the structured source points ``xyz`` that models are scored on,
        half of them near the photographed object (``near``) when there are enough."""
        inside, outside = np.flatnonzero(near), np.flatnonzero(~near)
        half = _PROBE // 2
        a = rng.choice(inside, min(len(inside), half), replace=False)
        b = rng.choice(outside, min(len(outside), _PROBE - len(a)), replace=False)
        return xyz[np.concatenate([a, b])]

    @staticmethod
    def _overlap(probe: F64, tree: cKDTree, yaw: F64, scale: F64, t: F64, dist: float) -> F64:
        """Share of the ``probe`` points within ``dist`` of the target (``tree``) under each
        model (yaw, scale, t)."""
        moved = _moved(probe, yaw, scale, t).reshape(-1, 3)
        d, _ = tree.query(moved, k=1, distance_upper_bound=dist, workers=2)
        return np.asarray(np.isfinite(d).reshape(len(yaw), -1).mean(axis=1))

    def _correspondences(self, xs: F64, xt: F64, fs: F64, ft: F64) -> tuple[F64, F64]:
        """Source and target points of the feature-space pairs: each source point with its
        ``candidates_per_point`` nearest target features (optionally mutual only)."""
        cfg = self.cfg
        assert isinstance(cfg, UprightFpfhConfig)
        k = min(cfg.candidates_per_point, len(xt))
        _, idx = cKDTree(ft).query(fs, k=k, workers=2)
        idx = idx.reshape(len(xs), k)
        src = np.repeat(np.arange(len(xs)), k)
        tgt = idx.ravel()
        if cfg.mutual_filter:
            _, back = cKDTree(fs).query(ft[tgt], k=1, workers=2)
            keep = back == src
            src, tgt = src[keep], tgt[keep]
        return xs[src], xt[tgt]

    def _plausible(self, p: F64, q: F64, i: np.ndarray, j: np.ndarray, voxel: float) -> np.ndarray:
        """Samples whose two pairs could be related by an upright similarity within the scale
        drift: distinct, horizontally apart, and with vertical offsets scaling like lengths."""
        cfg = self.cfg
        assert isinstance(cfg, UprightFpfhConfig)
        dp, dq = p[j] - p[i], q[j] - q[i]
        hp, hq = np.linalg.norm(dp[:, :2], axis=1), np.linalg.norm(dq[:, :2], axis=1)
        lp, lq = np.linalg.norm(dp, axis=1), np.linalg.norm(dq, axis=1)
        ratio = lq / np.maximum(lp, 1e-12)
        drift = cfg.max_scale_drift
        tilt = np.abs(np.arctan2(dq[:, 2], hq) - np.arctan2(dp[:, 2], hp))
        return (
            (hp >= cfg.min_sample_spacing * voxel)
            & (hq >= cfg.min_sample_spacing * voxel)
            & (ratio >= 1.0 / drift)
            & (ratio <= drift)
            & (tilt <= np.radians(cfg.max_tilt_deg) + 2.0 * voxel / np.maximum(lq, 1e-12))
        )

    @staticmethod
    def _count(p: F64, q: F64, yaw: F64, scale: F64, t: F64, dist: float) -> np.ndarray:
        """Correspondences within ``dist`` under each of the models, in blocks of models."""
        out = np.empty(len(yaw), dtype=np.int64)
        block = max(1, 2_000_000 // max(len(p), 1))
        for a in range(0, len(yaw), block):
            b = slice(a, a + block)
            d2 = np.sum((_moved(p, yaw[b], scale[b], t[b]) - q[None]) ** 2, axis=2)
            out[b] = (d2 <= dist * dist).sum(axis=1)
        return out


class _Models:
    """The ``size`` best-scoring distinct upright models seen so far: two are the same when
    their yaws are within ``_SAME_YAW_DEG``, their scales within ``_SAME_SCALE`` and their
    translations (where the centred source's origin goes) within ``same_m``."""

    def __init__(self, size: int, same_m: float) -> None:
        self.size, self.same_m = size, same_m
        self.models: list[tuple[float, float, float, F64]] = []  # (score, yaw, scale, t)

    def add(self, scores: F64, yaw: F64, scale: F64, t: F64) -> None:
        """Merge a batch's models (each with its score) into the best distinct ones."""
        pool = self.models + [
            (float(scores[k]), float(yaw[k]), float(scale[k]), t[k]) for k in range(len(scores))
        ]
        pool.sort(key=lambda m: -m[0])
        out: list[tuple[float, float, float, F64]] = []
        for m in pool:
            if len(out) == self.size:
                break
            if not any(self._same(m, o) for o in out):
                out.append(m)
        self.models = out

    def _same(self, a: tuple[float, float, float, F64], b: tuple[float, float, float, F64]) -> bool:
        turn = abs((a[1] - b[1] + np.pi) % (2 * np.pi) - np.pi)
        return bool(
            turn <= np.radians(_SAME_YAW_DEG)
            and abs(np.log(a[2] / b[2])) <= np.log(_SAME_SCALE)
            and np.linalg.norm(a[3] - b[3]) <= self.same_m
        )


_SAME_YAW_DEG = 5.0
"""Models whose yaws differ by less are the same alignment (with the other two alike)."""
_SAME_SCALE = 1.05
"""Models whose scales differ by less than this factor are the same alignment."""


def _moved(p: F64, yaw: F64, scale: F64, t: F64) -> F64:
    """(M, N, 3) the (N, 3) points ``p`` under each of M upright models (yaw, scale, t)."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    x = c * p[None, :, 0] - s * p[None, :, 1]
    y = s * p[None, :, 0] + c * p[None, :, 1]
    z = np.broadcast_to(p[None, :, 2], x.shape)
    return np.asarray(scale[:, None, None] * np.stack([x, y, z], axis=2) + t[:, None, :])


def _matrix(yaw: float, scale: float, t: F64) -> F64:
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = scale * np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    T[:3, 3] = t
    return T


register_registrator(
    "upright_fpfh",
    UprightFpfhConfig,
    lambda cfg: UprightFpfh(cfg),
    "coarse: FPFH + 2-point upright RANSAC (yaw, scale, translation) over scale hypotheses; "
    "both clouds z-up (the photo cloud levelled by its cameras' gravity)",
)
