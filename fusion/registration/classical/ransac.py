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

import functools
import logging
import math
import time
from typing import Literal

import numpy as np
from pydantic import Field

from fusion.registration.base import RegistratorConfig, register_registrator
from fusion.registration.preprocess import (
    Features,
    fpfh_features,
    robust_radius,
    subsample,
    voxel_downsample,
)
from fusion.types import F64, RegistrationResult, Sim3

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


class _FeatureRegistrator:
    def __init__(self, cfg: _FeatureConfig) -> None:
        self.cfg = cfg

    def _match(self, src, tgt, voxel: float, seed: int) -> np.ndarray:  # type: ignore[no-untyped-def]
        raise NotImplementedError

    def register(
        self,
        source: F64,
        target: F64,
        T_target_source_init: Sim3,
        *,
        resolution: float = 0.0,
        seed: int = 0,
    ) -> RegistrationResult:
        """Search scale hypotheses; per hypothesis match FPFH features. ``resolution`` unused.

        The translation and rotation of ``T_target_source_init`` are kept as the starting frame
        of the source; with a non-identity init its scale is trusted within
        ``hint_scale_tolerance``.
        """
        t0 = time.perf_counter()
        cfg = self.cfg
        src0 = T_target_source_init.apply(source)
        c_s = np.median(src0, axis=0)
        c_t = np.median(target, axis=0)
        r_s = robust_radius(src0, c_s)
        r_t = robust_radius(target, c_t)
        is_identity = np.allclose(T_target_source_init.matrix, np.eye(4))
        if is_identity:
            lo, hi = cfg.extent_ratio_range
            scales = scale_hypotheses(r_t / r_s, lo, hi, cfg.hypothesis_step)
            likely = cfg.likely_extent_ratio * r_t / r_s
        else:
            tol = cfg.hint_scale_tolerance
            scales = scale_hypotheses(1.0, 1.0 / tol, tol, cfg.hypothesis_step)
            likely = 1.0
        order = sorted(range(len(scales)), key=lambda k: abs(math.log(scales[k] / likely)))
        accept = cfg.accept_fitness if cfg.accept_fitness is not None else math.inf
        tried: list[dict[str, object]] = []
        cache: dict[float, Features] = {}
        hypothesis = functools.partial(
            self._hypothesis, src0, target, c_s, c_t, r_s, features=(seed, cache)
        )
        screened: list[tuple[float, Sim3]] = []
        if cfg.screen_voxel_fraction is not None and len(scales) > cfg.screen_keep:
            for k in order:
                got = hypothesis(scales[k], cfg.screen_voxel_fraction, seed + k)
                tried.append({"pass": "screen", **got[2]})
                if got[0] is not None and got[1] is not None:
                    screened.append((got[0], got[1] @ T_target_source_init))
                    if got[0] >= accept:
                        break
            screened.sort(key=lambda c: -c[0])
            init_scale = T_target_source_init.scale
            scales = [T.scale / init_scale for _, T in screened[: cfg.screen_keep]]
            order = list(range(len(scales)))
            # Screened hypotheses stay available as alternatives (for restarts), ranked below
            # the final ones.
            screened = [(0.5 * f, T) for f, T in screened]
        best: tuple[float, Sim3] | None = None
        candidates: list[tuple[float, Sim3]] = []
        for k in order:
            fitness, T_c, record = hypothesis(scales[k], cfg.voxel_fraction, seed + 1000 + k)
            tried.append({"pass": "final", **record})
            if fitness is None or T_c is None:
                continue
            T = T_c @ T_target_source_init
            candidates.append((fitness, T))
            if best is None or fitness > best[0]:
                best = (fitness, T)
            if fitness >= accept:
                break
        runtime = time.perf_counter() - t0
        if best is None:
            return RegistrationResult(
                T_target_source=T_target_source_init,
                converged=False,
                iterations=len(tried),
                fitness=0.0,
                inlier_rmse=float("inf"),
                runtime_s=runtime,
                diagnostics={"hypotheses": tried, "r_source": r_s, "r_target": r_t},
            )
        fitness, T = best
        alternatives = _alternatives(candidates + screened, T, cfg.alternatives)
        rival = alternatives[0] if alternatives else None
        log.debug(
            "coarse: %d hypotheses, best fitness %.3f, scale %.4g", len(scales), fitness, T.scale
        )
        return RegistrationResult(
            T_target_source=T,
            converged=True,
            iterations=len(tried),
            fitness=fitness,
            inlier_rmse=float("nan"),
            runtime_s=runtime,
            diagnostics={
                "hypotheses": tried,
                "r_source": r_s,
                "r_target": r_t,
                "rival": rival,
                "alternatives": alternatives,
            },
        )

    def _hypothesis(
        self,
        src0: F64,
        target: F64,
        c_s: F64,
        c_t: F64,
        r_s: float,
        s: float,
        voxel_fraction: float,
        seed: int,
        features: tuple[int, dict[float, Features]],
    ) -> tuple[float | None, Sim3 | None, dict[str, object]]:
        """Match features of the source scaled by ``s`` at a voxel of ``voxel_fraction × r_s × s``;
        returns (fitness, T mapping the init-mapped source into the target, record).

        The source's features do not depend on ``s``: voxels, normal and feature radii all
        scale with it, so the voxelised source is ``s ×`` the unscaled one and FPFH (angles)
        is unchanged. They are computed once per ``voxel_fraction`` (kept in the cache of
        ``features``, with the seed of their subsample: the same whatever the order).
        """
        cfg = self.cfg
        voxel = voxel_fraction * r_s * s
        S_h = Sim3(s, np.eye(3), -s * c_s)  # centred, scaled source
        kw = {
            "normal_factor": cfg.normal_factor,
            "feature_factor": cfg.feature_factor,
            "max_nn": cfg.feature_neighbours,
        }
        feature_seed, cache = features
        if voxel_fraction not in cache:
            unit_voxel = voxel_fraction * r_s
            unit = subsample(voxel_downsample(src0 - c_s, unit_voxel), cfg.max_points, feature_seed)
            cache[voxel_fraction] = (
                fpfh_features(unit, unit_voxel, **kw)  # type: ignore[arg-type]
                if len(unit) >= 10
                else Features(None, None, unit_voxel, unit)
            )
        fs = cache[voxel_fraction].scaled(s)
        src_h = fs.xyz
        n_t = int(cfg.target_points_ratio * cfg.max_points)
        tgt_h = subsample(voxel_downsample(target - c_t, voxel), n_t, seed)
        if len(src_h) < 10 or len(tgt_h) < 10:
            return None, None, {"scale": s, "skipped": "too few points"}
        ft = fpfh_features(tgt_h, voxel, **kw)  # type: ignore[arg-type]
        try:
            T_h = Sim3.from_matrix(self._match(fs, ft, voxel, seed))
        except ValueError:
            return None, None, {"scale": s, "skipped": "degenerate"}
        if not (1.0 / cfg.max_scale_drift <= T_h.scale <= cfg.max_scale_drift):
            return None, None, {"scale": s, "skipped": f"scale drift {T_h.scale:.3f}"}
        if cfg.refine_iterations > 0:
            T_h = self._refine(src_h, tgt_h, T_h, voxel)
        fitness = self._fitness(src_h, tgt_h, T_h, cfg.score_distance * voxel)
        T = Sim3(1.0, np.eye(3), c_t) @ T_h @ S_h  # un-centre the target
        return fitness, T, {"scale": s, "fitness": fitness, "result_scale": T.scale}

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


def _alternatives(
    candidates: list[tuple[float, Sim3]], best: Sim3, count: int
) -> list[dict[str, object]]:
    """Up to ``count`` best-scoring candidates that disagree with ``best`` and with each other
    (> 10° or > 10 % in scale), best first, as JSON-ready records with their matrices."""
    picked: list[tuple[float, Sim3]] = []
    for fitness, T in sorted(candidates, key=lambda c: -c[0]):
        if len(picked) >= count:
            break
        if all(_disagree(T, other) for other in [best] + [t for _, t in picked]):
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


def _disagree(a: Sim3, b: Sim3) -> bool:
    return (a.inverse() @ b).rotation_angle_deg() > 10.0 or abs(
        math.log(a.scale / b.scale)
    ) > math.log(1.1)


class RansacFpfh(_FeatureRegistrator):
    """FPFH + RANSAC with a similarity (Umeyama) estimator per scale hypothesis."""

    cfg: RansacFpfhConfig

    def _match(self, src, tgt, voxel: float, seed: int) -> np.ndarray:  # type: ignore[no-untyped-def]
        import open3d as o3d

        reg = o3d.pipelines.registration
        cfg = self.cfg
        assert isinstance(cfg, RansacFpfhConfig)
        dist = cfg.distance_factor * voxel
        o3d.utility.random.seed(seed)
        result = reg.registration_ransac_based_on_feature_matching(
            src.pcd,
            tgt.pcd,
            src.fpfh,
            tgt.fpfh,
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
        return np.asarray(result.transformation)


class FgrFpfh(_FeatureRegistrator):
    """FPFH + Fast Global Registration (rigid) per scale hypothesis."""

    def _match(self, src, tgt, voxel: float, seed: int) -> np.ndarray:  # type: ignore[no-untyped-def]
        import open3d as o3d

        reg = o3d.pipelines.registration
        cfg = self.cfg
        assert isinstance(cfg, FgrFpfhConfig)
        o3d.utility.random.seed(seed)
        result = reg.registration_fgr_based_on_feature_matching(
            src.pcd,
            tgt.pcd,
            src.fpfh,
            tgt.fpfh,
            reg.FastGlobalRegistrationOption(
                maximum_correspondence_distance=cfg.distance_factor * voxel,
                iteration_number=cfg.max_iterations,
                use_absolute_scale=True,
            ),
        )
        return np.asarray(result.transformation)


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
