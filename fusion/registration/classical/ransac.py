"""Coarse global registration on FPFH features: RANSAC (Open3D) or FGR, with a scale search.

Scale initialisation without hints (the method, see also the README): the photo cloud covers the
object, the LiDAR the object and its surroundings, so the ratio of their robust radii
``R_target / R_source`` bounds the scale from above (full overlap) and, divided by at most
``1 / sqrt(min_overlap)``-ish, from below. The registrator tries scale hypotheses
``s_k = g_k · R_target / R_source`` on a geometric grid ``g_k`` over ``extent_ratio_range``; for
each it scales the source, voxelises *both* clouds at the same voxel (a fixed fraction of the
scaled source's radius, so features compare like with like), computes FPFH and runs RANSAC
with a similarity estimator (the residual scale error is solved by the consensus itself).
Hypotheses are scored by their coarse fitness (share of source points within 1.5 voxels of the
target), tried from the likeliest scale outwards; the search stops at the first one whose
fitness reaches ``accept_fitness`` (the source then lies almost wholly on the target), otherwise
the best one wins. Runner-ups that disagree with the winner are reported for the restarts and
the ambiguity check.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import Field
from scipy.spatial.transform import Rotation

from fusion.registration.base import RegistratorConfig, register_registrator
from fusion.registration.preprocess import (
    Features,
    estimate_normals,
    fpfh_features,
    median_spacing,
    robust_radius,
    subsample,
    voxel_downsample,
)
from fusion.registration.template import BaseRegistrator, Estimate, Job
from fusion.sfm.gravity import rotation_onto
from fusion.types import F64, Sim3

log = logging.getLogger(__name__)


class _FeatureConfig(RegistratorConfig):
    voxel_fraction: float = Field(default=0.16, gt=0, lt=1)
    """Coarse voxel edge as a fraction of the (scaled) source's robust radius: both clouds are
    voxelised at it for features (about 1/voxel_fraction² points on a surface)."""
    normal_factor: float = Field(default=2.5, gt=0)
    """Normal-estimation radius in coarse voxels."""
    feature_factor: float = Field(default=5.0, gt=0)
    """FPFH radius in coarse voxels."""
    max_points: int = Field(default=2500, gt=10)
    """At most this many source points enter the feature matching (random subset)."""
    target_points_ratio: float = Field(default=2.5, gt=0)
    """At most this many times `max_points` target points enter the matching."""
    feature_neighbours: int = Field(default=60, gt=2)
    """Most neighbours per FPFH histogram."""
    extent_ratio_range: tuple[float, float] = (0.2, 1.25)
    """Scale hypotheses span `[lo, hi] × R_target / R_source` (robust radii) when no initial
    transform is given; `lo` is about the smallest share of the target's radius the source may
    cover (0.2: the object is a fifth of the LiDAR's extent)."""
    hypothesis_step: float = Field(default=1.7, gt=1)
    """Ratio between successive scale hypotheses (the similarity consensus recovers a scale
    some 1.5× off, so neighbouring hypotheses overlap)."""
    likely_extent_ratio: float = Field(default=0.7, gt=0)
    """Hypotheses are tried in order of their distance (in log scale) from this ×
    `R_target / R_source`: the object usually fills most of the scan's robust radius."""
    accept_fitness: float | None = Field(default=0.95, gt=0, le=1)
    """Stop the scale search at the first hypothesis whose coarse fitness reaches this (the
    source, an object inside the scan, then lies almost wholly on the target); null: try
    every hypothesis. The restarts and checks after the fine chain still guard the result."""
    screen_voxel_fraction: float | None = Field(default=None, gt=0, lt=1)
    """First pass: every hypothesis at this coarser voxel fraction (fast); then only the
    `screen_keep` best, at their consensus scales, at `voxel_fraction`. Null: one pass."""
    screen_keep: int = Field(default=2, gt=0)
    """Hypotheses kept after the screening pass."""
    alternatives: int = Field(default=3, ge=0)
    """Report this many distinct runner-up alignments (the caller restarts the fine chain
    from them: symmetric objects give near-equal coarse scores to flipped alignments)."""
    hint_scale_tolerance: float = Field(default=1.2, ge=1)
    """With an initial transform, hypotheses span its scale ×/÷ this (1: trust it)."""
    max_scale_drift: float = Field(default=1.5, gt=1)
    """A hypothesis whose consensus scale moves by more than this factor is discarded."""
    distance_factor: float = Field(default=1.5, gt=0)
    """Inlier distance of the consensus, in coarse voxels."""
    refine_iterations: int = Field(default=16, ge=0)
    """Each hypothesis's result is refined by this many trimmed ICP iterations (rigid, then
    with scale) on the coarse clouds before it is scored, so that hypotheses converging to
    the same alignment agree and the fitness separates right from wrong."""
    score_distance: float = Field(default=1.0, gt=0)
    """Inlier distance of the score (coarse fitness), in coarse voxels."""


class RansacFpfhConfig(_FeatureConfig):
    """FPFH + RANSAC (Open3D) with a similarity estimator, over scale hypotheses."""

    type: Literal["ransac_fpfh"] = "ransac_fpfh"
    """`ransac_fpfh`."""
    max_iterations: int = Field(default=6_000, gt=0)
    """RANSAC iterations per scale hypothesis."""
    confidence: float = Field(default=0.999, gt=0, lt=1)
    """RANSAC stops early at this confidence."""
    edge_length_ratio: float = Field(default=0.8, gt=0, lt=1)
    """Prune samples whose edge lengths differ by more than this ratio (scale-aware)."""
    mutual_filter: bool = True
    """Keep only mutual nearest neighbours in feature space."""
    axis_candidates: bool = True
    """When no hypothesis reaches `accept_fitness` nor `axis_below_fitness`, also match with
    the source turned so that each of its three dominant surface-normal axes, either way, lies
    along the target's
    (the target axis nearest z), by the 2-point RANSAC over yaw, scale and translation of
    `upright_fpfh`: a room's walls and floor fix its turn up to these six, and two right
    feature pairs then make a right sample where a general similarity needs three (among
    FPFH pairs on walls and boxes only 1–5 % are right, too few for 3-point samples). The
    best of each turn joins the candidates and the runner-ups the restarts choose from."""
    axis_below_fitness: float = Field(default=0.93, gt=0, le=1)
    """The axis candidates are tried only when the best hypothesis's coarse fitness is below
    this (rooms the general RANSAC missed scored 0.70–0.91; objects it found, 0.94 and up):
    elsewhere they would only cost time."""
    axis_iterations: int = Field(default=20_000, gt=0)
    """Two-point samples per scale hypothesis and turn of the axis candidates."""


class FgrFpfhConfig(_FeatureConfig):
    """FPFH + Fast Global Registration (Open3D), over scale hypotheses (rigid per hypothesis,
    scale from the hypothesis; refine with ICP)."""

    type: Literal["fgr_fpfh"] = "fgr_fpfh"
    """`fgr_fpfh`."""
    max_iterations: int = Field(default=64, gt=0)
    """FGR iterations per hypothesis."""
    # FGR is rigid: each hypothesis keeps its own scale up to the trimmed ICP that scores it,
    # so the grid is denser and every hypothesis is screened before the
    # best two are matched again at a finer voxel.
    hypothesis_step: float = Field(default=1.3, gt=1)
    """Ratio between successive scale hypotheses."""
    accept_fitness: float | None = Field(default=None, gt=0, le=1)
    """Stop the scale search at the first hypothesis whose coarse fitness reaches this; null:
    try every hypothesis."""
    voxel_fraction: float = Field(default=0.1, gt=0, lt=1)
    """Coarse voxel edge of the final pass, as a fraction of the (scaled) source's radius."""
    screen_voxel_fraction: float | None = Field(default=0.16, gt=0, lt=1)
    """Voxel fraction of the screening pass over every hypothesis (null: one pass)."""


def scale_hypotheses(base: float, lo: float, hi: float, step: float) -> list[float]:
    """Geometric grid ``base × g`` for g from ``lo`` to ``hi`` (inclusive) with ratio ``step``."""
    n = max(1, math.ceil(math.log(hi / lo) / math.log(step)) + 1) if hi > lo else 1
    if n == 1:
        return [base * math.sqrt(lo * hi)]
    return [base * lo * (hi / lo) ** (k / (n - 1)) for k in range(n)]


@dataclass
class _Search:
    """One scale search: the init-mapped source and the target, their centres and robust radii,
    the features cache and the hypotheses tried so far."""

    src0: F64
    target: F64
    c_s: F64
    c_t: F64
    r_s: float
    r_t: float
    seed: int
    cache: dict[float, Features] = field(default_factory=dict)
    targets: dict[tuple[float, int], Features] = field(default_factory=dict)
    tried: list[dict[str, object]] = field(default_factory=list)
    runner_ups: list[tuple[float, Sim3]] = field(default_factory=list)
    """The models of each hypothesis below its best (fitness, T mapping the init-mapped
    source): alternatives, not winners."""


class _FeatureRegistrator(BaseRegistrator[_FeatureConfig]):
    def _match(self, src, tgt, voxel: float, seed: int) -> np.ndarray:  # type: ignore[no-untyped-def]
        """The 4 × 4 transform source → target of one scale hypothesis: Open3D's random
        generator seeded with ``seed``, then :meth:`_feature_match` on the two clouds and their
        FPFH features (the part the RANSAC and FGR registrators share)."""
        import open3d as o3d

        o3d.utility.random.seed(seed)
        features = (src.pcd, tgt.pcd, src.fpfh, tgt.fpfh)
        result = self._feature_match(o3d.pipelines.registration, features, voxel)
        return np.asarray(result.transformation)

    def _feature_match(self, reg: Any, features: tuple[Any, ...], voxel: float) -> Any:
        """Open3D's result of matching ``features`` (source cloud, target cloud, source FPFH,
        target FPFH) with voxel size ``voxel``; ``reg`` is ``open3d.pipelines.registration``."""
        raise NotImplementedError

    def solve(self, job: Job) -> Estimate:
        """Search scale hypotheses; per hypothesis match FPFH features. ``job.resolution`` is
        not used.

        The translation and rotation of ``job.T_init`` are kept as the starting frame of the
        source; with an initial transform (a hint) its scale is trusted within
        ``hint_scale_tolerance``, without one (None) the scales span ``extent_ratio_range``.
        """
        cfg = self.cfg
        T0 = job.start
        src0 = T0.apply(job.source)
        c_s, c_t = np.median(src0, axis=0), np.median(job.target, axis=0)
        r_s, r_t = robust_radius(src0, c_s), robust_radius(job.target, c_t)
        search = _Search(src0, job.target, c_s, c_t, r_s, r_t, job.seed)
        if job.T_init is None and job.scale_range is not None:
            lo, hi = job.scale_range
            scales = scale_hypotheses(
                math.sqrt(lo * hi), math.sqrt(lo / hi), math.sqrt(hi / lo), cfg.hypothesis_step
            )
            likely = math.sqrt(lo * hi)
        elif job.T_init is None:
            lo, hi = cfg.extent_ratio_range
            scales = scale_hypotheses(r_t / r_s, lo, hi, cfg.hypothesis_step)
            likely = cfg.likely_extent_ratio * r_t / r_s
        else:
            tol = cfg.hint_scale_tolerance
            scales = scale_hypotheses(1.0, 1.0 / tol, tol, cfg.hypothesis_step)
            likely = 1.0
        # (seed offset, scale) of each hypothesis, the likeliest first
        order = sorted(enumerate(scales), key=lambda ks: abs(math.log(ks[1] / likely)))
        screened: list[tuple[float, Sim3]] = []
        if cfg.screen_voxel_fraction is not None and len(scales) > cfg.screen_keep:
            screened = self._pass(search, order, cfg.screen_voxel_fraction, "screen", 0)
            screened = sorted(((f, T @ T0) for f, T in screened), key=lambda c: -c[0])
            order = list(enumerate(T.scale / T0.scale for _, T in screened[: cfg.screen_keep]))
            # Screened hypotheses stay available as alternatives (for restarts), ranked below
            # the final ones.
            screened = [(0.5 * f, T) for f, T in screened]
        search.runner_ups = []  # the final pass's own
        final = self._pass(search, order, cfg.voxel_fraction, "final", 1000)
        candidates = [(f, T @ T0) for f, T in final]
        screened += [(f, T @ T0) for f, T in search.runner_ups]
        accept = cfg.accept_fitness if cfg.accept_fitness is not None else math.inf
        extra: list[tuple[float, Sim3]] = []
        if not any(f >= accept for f, _ in final):
            best = max((f for f, _ in final), default=0.0)
            extra = [(f, T @ T0) for f, T in self._more_candidates(search, order, best)]
        return self._estimate(search, candidates + extra, screened, T0, len(extra))

    def _more_candidates(
        self, search: _Search, order: list[tuple[int, float]], best_fitness: float
    ) -> list[tuple[float, Sim3]]:
        """Candidates of a second kind, tried when no hypothesis of ``order`` was accepted
        (the best reached ``best_fitness``; none here); (fitness, T mapping the init-mapped
        source) each."""
        return []

    def _pass(
        self,
        search: _Search,
        order: list[tuple[int, float]],
        voxel_fraction: float,
        name: str,
        offset: int,
    ) -> list[tuple[float, Sim3]]:
        """Match at each (k, scale) of ``order`` in turn at ``voxel_fraction`` (seed offset
        ``offset + k``), stopping at the first whose fitness reaches ``accept_fitness``;
        (fitness, T mapping the init-mapped source) each."""
        accept = self.cfg.accept_fitness if self.cfg.accept_fitness is not None else math.inf
        out = []
        for k, s in order:
            fitness, T, record = self._hypothesis(
                search, s, voxel_fraction, search.seed + offset + k
            )
            search.tried.append({"pass": name, **record})
            if fitness is not None and T is not None:
                out.append((fitness, T))
                if fitness >= accept:
                    break
        return out

    def _estimate(
        self,
        search: _Search,
        candidates: list[tuple[float, Sim3]],
        screened: list[tuple[float, Sim3]],
        T0: Sim3,
        extra: int = 0,
    ) -> Estimate:
        """The best candidate with the distinct runner-ups as alternatives, ``extra`` more of
        them than ``alternatives`` (one per candidate of a second kind), or the start, not
        converged, when no hypothesis gave a transform."""
        diagnostics: dict[str, object] = {
            "hypotheses": search.tried,
            "r_source": search.r_s,
            "r_target": search.r_t,
        }
        if not candidates:
            return Estimate(T0, False, len(search.tried), diagnostics, (0.0, float("inf")))
        fitness, T = max(candidates, key=lambda c: c[0])
        # Alignments that put the source's centre more than its robust radius apart are
        # distinct places, whatever their turns (another room of a building).
        centre = T0.inverse().apply(search.c_s[None])[0]
        apart = search.r_s * T.scale / T0.scale
        alternatives = _alternatives(
            candidates + screened, T, self.cfg.alternatives + extra, centre, apart
        )
        log.debug("coarse: best fitness %.3f, scale %.4g", fitness, T.scale)
        diagnostics["rival"] = alternatives[0] if alternatives else None
        diagnostics["alternatives"] = alternatives
        return Estimate(T, True, len(search.tried), diagnostics, (fitness, float("nan")))

    def _hypothesis(
        self, search: _Search, s: float, voxel_fraction: float, seed: int
    ) -> tuple[float | None, Sim3 | None, dict[str, object]]:
        """Match features of the source scaled by ``s`` at a voxel of ``voxel_fraction × r_s × s``;
        returns (fitness, T mapping the init-mapped source into the target, record)."""
        fs = self._source_features(search, voxel_fraction).scaled(s)
        voxel = voxel_fraction * search.r_s * s
        ft = self._target_features(search, voxel, seed)
        if len(fs.xyz) < 10 or len(ft.xyz) < 10:
            return None, None, {"scale": s, "skipped": "too few points"}
        try:
            models = [Sim3.from_matrix(M) for M in self._models(fs, ft, voxel, seed)]
        except ValueError:
            return None, None, {"scale": s, "skipped": "degenerate"}
        # Each model refined and scored on the coarse clouds; the best fitness stands.
        scored = [x for x in (self._scored(search, fs, ft, T_h, s) for T_h in models) if x]
        if not scored:
            drift = ", ".join(f"{T_h.scale:.3f}" for T_h in models)
            return None, None, {"scale": s, "skipped": f"scale drift {drift}"}
        scored.sort(key=lambda x: -x[0])
        fitness, T = scored[0]
        search.runner_ups += scored[1:]
        record: dict[str, object] = {"scale": s, "fitness": fitness, "result_scale": T.scale}
        if len(models) > 1:
            record["models"] = len(models)
        return fitness, T, record

    def _models(self, src: Any, tgt: Any, voxel: float, seed: int) -> list[F64]:
        """The 4 × 4 candidate transforms of one scale hypothesis (:meth:`_match`'s one)."""
        return [self._match(src, tgt, voxel, seed)]

    def _source_features(self, search: _Search, voxel_fraction: float) -> Features:
        """The centred, unscaled source's features at ``voxel_fraction × r_s``, computed once.

        They serve every scale hypothesis: voxels, normal and feature radii all scale with
        ``s``, so the voxelised source at ``s`` is ``s ×`` this one and FPFH (angles) is
        unchanged (kept with the seed of their subsample: the same whatever the order)."""
        cfg = self.cfg
        if voxel_fraction not in search.cache:
            unit_voxel = voxel_fraction * search.r_s
            unit = subsample(
                voxel_downsample(search.src0 - search.c_s, unit_voxel), cfg.max_points, search.seed
            )
            search.cache[voxel_fraction] = (
                fpfh_features(unit, unit_voxel, **self._feature_kw())
                if len(unit) >= 10
                else Features(None, None, unit_voxel, unit)
            )
        return search.cache[voxel_fraction]

    def _target_features(self, search: _Search, voxel: float, seed: int) -> Features:
        """The centred target voxelised at ``voxel`` (a random subset of at most
        ``target_points_ratio × max_points``, drawn with ``seed``) with its features; computed
        once per (voxel, seed)."""
        cfg = self.cfg
        key = (voxel, seed)
        if key not in search.targets:
            n_t = int(cfg.target_points_ratio * cfg.max_points)
            tgt_h = subsample(voxel_downsample(search.target - search.c_t, voxel), n_t, seed)
            search.targets[key] = (
                fpfh_features(tgt_h, voxel, **self._feature_kw())
                if len(tgt_h) >= 10
                else Features(None, None, voxel, tgt_h)
            )
        return search.targets[key]

    def _feature_kw(self) -> dict[str, Any]:
        cfg = self.cfg
        return {
            "normal_factor": cfg.normal_factor,
            "feature_factor": cfg.feature_factor,
            "max_nn": cfg.feature_neighbours,
        }

    def _scored(
        self, search: _Search, fs: Features, ft: Features, T_h: Sim3, s: float
    ) -> tuple[float, Sim3] | None:
        """``T_h`` (centred scaled source → centred target) refined and scored on the coarse
        clouds: (fitness, T mapping the init-mapped source into the target), or None when its
        scale drifted more than ``max_scale_drift`` from the hypothesis ``s``."""
        cfg = self.cfg
        if not (1.0 / cfg.max_scale_drift <= T_h.scale <= cfg.max_scale_drift):
            return None
        if cfg.refine_iterations > 0:
            T_h = self._refine(fs.xyz, ft.xyz, T_h, fs.voxel)
        fitness = self._fitness(fs.xyz, ft.xyz, T_h, cfg.score_distance * fs.voxel)
        S_h = Sim3(s, np.eye(3), -s * search.c_s)  # centred, scaled source
        return fitness, Sim3(1.0, np.eye(3), search.c_t) @ T_h @ S_h  # un-centre the target

    def _refine(self, src: F64, tgt: F64, T: Sim3, voxel: float) -> Sim3:
        from fusion.registration.classical.icp import IcpPointToPoint, IcpPointToPointConfig

        icp = IcpPointToPoint(
            IcpPointToPointConfig(
                max_iterations=self.cfg.refine_iterations, max_distance=3.0, min_distance=1.0
            )
        )
        return icp.register(src, tgt, T, resolution=voxel).T_target_source

    @staticmethod
    def _fitness(src: F64, tgt: F64, T: Sim3, dist: float) -> float:
        from scipy.spatial import cKDTree

        d, _ = cKDTree(tgt).query(T.apply(src), k=1, distance_upper_bound=dist)
        return float(np.isfinite(d).mean())


_Z = np.array([0.0, 0.0, 1.0])


def normal_axes(normals: F64, *, width_deg: float = 10.0, votes: int = 400) -> F64:
    """(3, 3) orthonormal columns: the most common direction of the (N, 3) unit normals (the
    one with the most normals within ``width_deg`` of it, either way, among ``votes`` of them
    tried), the most common one orthogonal to it, and their cross product: a building's
    floor and wall normals. (The eigenvectors of the normals' scatter mix walls and floor
    when their areas are alike.)"""
    cos_w, sin_w = math.cos(math.radians(width_deg)), math.sin(math.radians(width_deg))
    first = _mode(normals, np.ones(len(normals), bool), cos_w, votes)
    second = _mode(normals, np.abs(normals @ first) <= sin_w, cos_w, votes)
    second = second - (second @ first) * first
    if np.linalg.norm(second) < 1e-6:  # every normal along the first (a plane): any other
        second = np.cross(first, np.eye(3)[int(np.argmin(np.abs(first)))])
    second /= float(np.linalg.norm(second))
    return np.stack([first, second, np.cross(first, second)], axis=1)


def _mode(normals: F64, allowed: np.ndarray, cos_w: float, votes: int) -> F64:
    """The unit direction among ``normals[allowed]`` with the most of them within the cone
    ``cos_w`` (either way), refined as the main axis of those; +z when none is allowed."""
    pool = normals[allowed]
    if len(pool) == 0:
        return _Z.copy()
    step = max(1, len(pool) // votes)
    tried = pool[::step]
    counts = (np.abs(tried @ pool.T) >= cos_w).sum(axis=1)
    best = tried[int(np.argmax(counts))]
    near = pool[np.abs(pool @ best) >= cos_w]
    lam, V = np.linalg.eigh(near.T @ near)
    axis = V[:, int(np.argmax(lam))]
    return np.asarray(axis * (1.0 if axis @ best >= 0 else -1.0))


def fine_axes(xyz: F64) -> F64:
    """(3, 3) :func:`normal_axes` of (N, 3) points (an already voxelised cloud: the job's),
    their normals from neighbours within 3 median spacings."""
    return normal_axes(estimate_normals(xyz, 3.0 * median_spacing(xyz)))


def level_rotation(axes: F64, tolerance_deg: float = 0.5) -> F64:
    """(3, 3) rotation taking the column of ``axes`` nearest z onto +z (the identity when it
    is within ``tolerance_deg`` of z already: a scan after ``align_axes``)."""
    j = int(np.argmax(np.abs(axes[2])))
    up = axes[:, j] * np.sign(axes[2, j])
    if up[2] >= math.cos(math.radians(tolerance_deg)):
        return np.eye(3)
    return rotation_onto(up, _Z)


def axis_turns(axes: F64) -> list[F64]:
    """The six (3, 3) rotations taking each column of ``axes``, either way, onto +z."""
    return [rotation_onto(sign * axes[:, a], _Z) for a in range(3) for sign in (1.0, -1.0)]


def _alternatives(
    candidates: list[tuple[float, Sim3]],
    best: Sim3,
    count: int,
    centre: F64 | None = None,
    apart: float = math.inf,
) -> list[dict[str, object]]:
    """Up to ``count`` best-scoring candidates that disagree with ``best`` and with each other
    (> 10° or > 10 % in scale, or mapping the source point ``centre`` more than ``apart``
    away), best first, as JSON-ready records with their matrices."""
    picked: list[tuple[float, Sim3]] = []
    for fitness, T in sorted(candidates, key=lambda c: -c[0]):
        if len(picked) >= count:
            break
        others = [best] + [t for _, t in picked]
        if all(_disagree(T, other, centre, apart) for other in others):
            picked.append((fitness, T))
    return [
        {
            "fitness": f,
            "rotation_deg": (T.inverse() @ best).rotation_angle_deg(),
            "scale_ratio": T.scale / best.scale,
            "matrix": T.matrix.tolist(),
        }
        for f, T in picked
    ]


def _disagree(a: Sim3, b: Sim3, centre: F64 | None = None, apart: float = math.inf) -> bool:
    turned = (a.inverse() @ b).rotation_angle_deg() > 10.0
    if turned or abs(math.log(a.scale / b.scale)) > math.log(1.1):
        return True
    if centre is None:
        return False
    return float(np.linalg.norm(a.apply(centre[None]) - b.apply(centre[None]))) > apart


class RansacFpfh(_FeatureRegistrator):
    """FPFH + RANSAC with a similarity (Umeyama) estimator per scale hypothesis, and the
    axis candidates (see ``RansacFpfhConfig.axis_candidates``)."""

    cfg: RansacFpfhConfig

    def _more_candidates(
        self, search: _Search, order: list[tuple[int, float]], best_fitness: float
    ) -> list[tuple[float, Sim3]]:
        """The axis candidates, when ``best_fitness`` is below ``axis_below_fitness``: per
        turn of the source (each of its dominant normal axes, either way, onto the target's
        up axis) the best over the hypotheses of ``order`` of the 2-point upright RANSAC
        (yaw, scale, translation), and that one turned by each quarter turn about the up axis
        (a rectangular room fits its walls half a turn off almost as well), each refined and
        scored like every hypothesis."""
        cfg = self.cfg
        assert isinstance(cfg, RansacFpfhConfig)
        unit = self._source_features(search, cfg.voxel_fraction)
        if not cfg.axis_candidates or unit.pcd is None or best_fitness >= cfg.axis_below_fitness:
            return []
        turns = axis_turns(fine_axes(search.src0))
        level = Sim3(1.0, level_rotation(fine_axes(search.target)), np.zeros(3))
        best: dict[int, tuple[float, Sim3, float, Features]] = {}
        for k, s in order:
            voxel = cfg.voxel_fraction * search.r_s * s
            ft, fs = self._target_features(search, voxel, search.seed + 1000 + k), unit.scaled(s)
            if ft.pcd is None:
                continue
            for i, T_h in self._upright_matches(fs, ft, turns, level, search.seed + k):
                fitness = self._fitness(fs.xyz, ft.xyz, T_h, cfg.score_distance * voxel)
                if i not in best or fitness > best[i][0]:
                    best[i] = (fitness, T_h, s, ft)
            search.tried.append({"pass": "axes", "scale": s})
        up = level.R.T @ _Z
        out = []
        for _, T_h, s, ft in best.values():
            fs = unit.scaled(s)
            centre = T_h.apply(fs.xyz).mean(axis=0)
            for quarter in range(4):
                R = Rotation.from_rotvec(0.5 * math.pi * quarter * up).as_matrix()
                scored = self._scored(search, fs, ft, Sim3(1.0, R, centre - R @ centre) @ T_h, s)
                if scored is not None:
                    out.append(scored)
        return out

    def _upright_matches(
        self, fs: Features, ft: Features, turns: list[F64], level: Sim3, seed: int
    ) -> list[tuple[int, Sim3]]:
        """(index of the turn, T centred scaled source → centred target) of the upright
        2-point RANSAC (``upright_fpfh``'s matcher) between the source turned by each of
        ``turns`` and the target levelled by ``level``; turns without a plausible sample are
        left out."""
        from fusion.registration.classical.upright import UprightFpfh, UprightFpfhConfig

        cfg = self.cfg
        assert isinstance(cfg, RansacFpfhConfig)
        matcher = UprightFpfh(
            UprightFpfhConfig(
                max_iterations=cfg.axis_iterations,
                distance_factor=cfg.distance_factor,
                # each sample solves its own scale: neighbouring hypotheses just overlap
                max_scale_drift=1.1 * math.sqrt(cfg.hypothesis_step),
            )
        )
        levelled = Features(None, ft.fpfh, ft.voxel, level.apply(ft.xyz))
        out = []
        for i, R in enumerate(turns):
            turn = Sim3(1.0, R, np.zeros(3))
            turned = Features(None, fs.fpfh, fs.voxel, turn.apply(fs.xyz))
            try:
                M = matcher._match(turned, levelled, ft.voxel, seed + 7 * i)
                out.append((i, level.inverse() @ Sim3.from_matrix(M) @ turn))
            except ValueError:  # no plausible sample, or a degenerate model
                continue
        return out

    def _feature_match(self, reg: Any, features: tuple[Any, ...], voxel: float) -> Any:
        """RANSAC with the similarity estimator and the edge-length and distance checks."""
        cfg = self.cfg
        assert isinstance(cfg, RansacFpfhConfig)
        dist = cfg.distance_factor * voxel
        return reg.registration_ransac_based_on_feature_matching(
            *features,
            cfg.mutual_filter,
            dist,
            reg.TransformationEstimationPointToPoint(True),
            3,
            [
                reg.CorrespondenceCheckerBasedOnEdgeLength(cfg.edge_length_ratio),
                reg.CorrespondenceCheckerBasedOnDistance(dist),
            ],
            reg.RANSACConvergenceCriteria(cfg.max_iterations, cfg.confidence),
        )


class FgrFpfh(_FeatureRegistrator):
    """FPFH + Fast Global Registration (rigid) per scale hypothesis."""

    def _feature_match(self, reg: Any, features: tuple[Any, ...], voxel: float) -> Any:
        """Fast Global Registration, correspondences up to `distance_factor` voxels apart."""
        cfg = self.cfg
        assert isinstance(cfg, FgrFpfhConfig)
        return reg.registration_fgr_based_on_feature_matching(
            *features,
            reg.FastGlobalRegistrationOption(
                maximum_correspondence_distance=cfg.distance_factor * voxel,
                iteration_number=cfg.max_iterations,
                use_absolute_scale=True,
            ),
        )


register_registrator(
    "ransac_fpfh",
    RansacFpfhConfig,
    lambda cfg: RansacFpfh(cfg),
    "coarse: FPFH + RANSAC with scale, over scale hypotheses (Open3D)",
)
register_registrator(
    "fgr_fpfh",
    FgrFpfhConfig,
    lambda cfg: FgrFpfh(cfg),
    "coarse: FPFH + Fast Global Registration over scale hypotheses (Open3D)",
)
