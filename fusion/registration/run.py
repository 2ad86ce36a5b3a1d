"""The registration pipeline: hints → preprocess → coarse (scale search) → fine chain → checks.

``register_clouds(source_xyz, target_xyz, config)`` returns a :class:`RegistrationOutcome`
whose ``result.T_target_source`` maps source (photo) coordinates into the target (LiDAR) frame,
or raises :class:`~fusion.errors.RegistrationFailed` with the diagnostics.
"""

from __future__ import annotations

import functools
import logging
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from fusion.errors import ConfigError
from fusion.geometry import estimate_similarity
from fusion.registration.base import build_registrator
from fusion.registration.checks import check_result
from fusion.registration.classical.icp import IcpPointToPlane, IcpPointToPoint
from fusion.registration.config import HintsConfig, PreprocessConfig, RegistrationConfig, RoiConfig
from fusion.registration.preprocess import (
    check_points,
    estimate_normals,
    median_spacing,
    nn_distances,
    remove_outliers,
    subsample,
    voxel_downsample,
)
from fusion.types import F64, RegistrationResult, Sim3

log = logging.getLogger(__name__)


@dataclass
class PreparedCloud:
    """A cloud ready for registration (points in its own frame, downsampled).

    Attributes:
        xyz: (K, 3) downsampled, outlier-filtered points, original coordinates.
        spacing: median point spacing of the input, its units.
        voxel: fine voxel edge used, its units.
        points_in: points before preprocessing.
    """

    xyz: F64
    spacing: float
    voxel: float
    points_in: int

    _normals: tuple[float, F64] | None = field(default=None, repr=False)

    @functools.cached_property
    def tree(self) -> cKDTree:
        """A KD-tree of ``xyz`` (built once)."""
        return cKDTree(self.xyz)

    def normals(self, radius: float) -> F64:
        """(K, 3) unit normals of ``xyz`` from neighbours within ``radius`` (its units).

        Computed once and reused while the asked radius stays within 10 % of the one they were
        computed at (the fine steps, restarts and rival of one registration ask for radii
        that differ by the small scale changes between them)."""
        if self._normals is None or abs(np.log(radius / self._normals[0])) > np.log(1.1):
            self._normals = (radius, estimate_normals(self.xyz, radius))
        return self._normals[1]


@dataclass
class RegistrationOutcome:
    """The accepted result plus what the outputs need.

    Attributes:
        result: the final RegistrationResult (``T_target_source``, fitness, RMSE, ...).
        steps: one dict per step (name, type, time, iterations, fitness, RMSE, scale).
        residuals: (K,) distance of each preprocessed source point to the target, target units
            (inf beyond the inlier distance × 4).
        resolution: the fine resolution in target units (distances in configs are multiples).
        preprocess: per-cloud preprocessing figures.
    """

    result: RegistrationResult
    steps: list[dict[str, Any]] = field(default_factory=list)
    residuals: F64 = field(default_factory=lambda: np.empty(0))
    resolution: float = 0.0
    preprocess: dict[str, Any] = field(default_factory=dict)


_COUNT_SAMPLE = 100_000
"""Points a large cloud's voxel count is estimated on (see :func:`prepare_cloud`)."""


def prepare_cloud(xyz: F64, cfg: PreprocessConfig, max_points: int, seed: int) -> PreparedCloud:
    """Voxel-downsample (N, 3) points at ``voxel_factor`` × their median spacing (dropping
    sparse voxels), cap the count, remove statistical outliers."""
    spacing = median_spacing(xyz, seed=seed)
    voxel = cfg.voxel_factor * spacing
    sparse = cfg.sparse_voxel_ratio
    if len(xyz) > 2 * _COUNT_SAMPLE:
        # The voxel that leaves about max_points, found on a random share of the points (the
        # filled voxels of a surface go as 1 / voxel²; two rounds, from the share's own
        # spacing), so that the whole cloud is voxelised once.
        share = subsample(xyz, _COUNT_SAMPLE, seed)
        trial = voxel * float(np.sqrt(len(xyz) / _COUNT_SAMPLE))
        for _ in range(2):
            filled = len(voxel_downsample(share, trial, sparse_ratio=sparse))
            trial *= float(np.sqrt(filled / max_points))
        voxel = max(voxel, trial)
    down = voxel_downsample(xyz, voxel, sparse_ratio=sparse)
    if len(down) > 1.5 * max_points:  # coarser voxels keep the sampling even
        voxel *= float(np.sqrt(len(down) / max_points))
        down = voxel_downsample(xyz, voxel, sparse_ratio=sparse)
    down = subsample(down, max_points, seed)
    down = remove_outliers(down, neighbours=cfg.outlier_neighbours, std_ratio=cfg.outlier_std_ratio)
    return PreparedCloud(xyz=down, spacing=spacing, voxel=voxel, points_in=len(xyz))


def crop_roi(xyz: F64, roi: RoiConfig) -> F64:
    """The (N, 3) points inside the box or sphere ``roi`` (target coordinates)."""
    if roi.centre is not None and roi.radius is not None:
        keep = np.linalg.norm(xyz - np.asarray(roi.centre), axis=1) <= roi.radius
    else:
        keep = np.all((xyz >= np.asarray(roi.min)) & (xyz <= np.asarray(roi.max)), axis=1)
    return xyz[keep]


def initial_from_hints(hints: HintsConfig) -> Sim3:
    """T_target_source from the hints (pairs, then matrix, then known distance), or identity."""
    if hints.source_points is not None and hints.target_points is not None:
        try:
            return estimate_similarity(hints.source_points, hints.target_points)
        except ValueError as exc:
            raise ConfigError(f"point pairs: {exc}", key="hints.source_points") from exc
    if hints.initial_transform is not None:
        try:
            return Sim3.from_matrix(np.asarray(hints.initial_transform))
        except ValueError as exc:
            raise ConfigError(str(exc), key="hints.initial_transform") from exc
    if hints.known_distance is not None:
        kd = hints.known_distance
        d = float(np.linalg.norm(np.subtract(kd.source_a, kd.source_b)))
        if d <= 0:
            raise ConfigError("the two points coincide", key="hints.known_distance")
        return Sim3(kd.distance / d, np.eye(3), np.zeros(3))
    return Sim3.identity()


def _step_record(name: str, res: RegistrationResult) -> dict[str, Any]:
    return {
        "step": name,
        "time_s": res.runtime_s,
        "iterations": res.iterations,
        "converged": res.converged,
        "fitness": res.fitness,
        "inlier_rmse": res.inlier_rmse,
        "scale": res.T_target_source.scale,
    }


def _near(target: F64, source_in_target: F64, margin: float) -> np.ndarray:
    """(M,) mask of the target points inside the source's bounding box grown by ``margin``
    (speeds fine steps); all of them when fewer than 10 are inside."""
    lo = source_in_target.min(axis=0) - margin
    hi = source_in_target.max(axis=0) + margin
    keep = np.all((target >= lo) & (target <= hi), axis=1)
    return keep if keep.sum() >= 10 else np.ones(len(target), bool)


def _fine_chain(
    ps: PreparedCloud,
    pt: PreparedCloud,
    T: Sim3,
    cfg: RegistrationConfig,
    seed: int,
    *,
    first_points: int | None = None,
) -> tuple[Sim3, list[dict[str, Any]]]:
    """Run the fine registrators in order from ``T`` (centred frames); returns T and steps.

    With ``first_points`` and several steps, the first runs on a random subset of that many
    source points: it only brings the coarse alignment into the next step's range."""
    steps = []
    for i, section in enumerate(cfg.fine):
        src = ps
        if i == 0 and first_points is not None and len(cfg.fine) > 1:
            src = _subset(ps, first_points, seed)
        resolution = max(pt.voxel, T.scale * src.voxel)
        near = _near(pt.xyz, T.apply(src.xyz), 10 * resolution)
        reg = build_registrator(section)
        if isinstance(reg, IcpPointToPlane):  # the target's normals are computed once
            normals = pt.normals(reg.cfg.normal_radius * resolution)[near]
            res = reg.register(
                src.xyz, pt.xyz[near], T, resolution=resolution, target_normals=normals
            )
        else:
            res = reg.register(src.xyz, pt.xyz[near], T, resolution=resolution, seed=seed + i)
        steps.append(_step_record(f"fine[{i}]:{section.type}", res))
        T = res.T_target_source
    return T, steps


def _fitness(
    ps: PreparedCloud, pt: PreparedCloud, T: Sim3, cfg: RegistrationConfig
) -> tuple[float, float, F64, float]:
    """Final fitness, inlier RMSE, residuals (inf beyond 4 inlier distances), resolution."""
    resolution = max(pt.voxel, T.scale * ps.voxel)
    inlier = cfg.checks.inlier_distance * resolution
    residuals = nn_distances(T.apply(ps.xyz), pt.tree, 4 * inlier)
    inl = residuals <= inlier
    fitness = float(inl.mean())
    rmse = float(np.sqrt(np.mean(residuals[inl] ** 2))) if inl.any() else float("inf")
    return fitness, rmse, residuals, resolution


def structure_weights(xyz: F64, neighbours: int = 16) -> F64:
    """(N,) weight of each of the (N, 3) points: the surface variation λ₃ / (λ₁ + λ₂ + λ₃) of
    its ``neighbours`` nearest points (0 on a plane, 1/3 for isotropic scatter).

    Planes (floors, walls) fit equally well under many wrong alignments; corners, edges and
    curved detail do not, so scores weighted by this tell an alignment from its twins."""
    from fusion.metrics.covariance import eigen_features

    k = max(3, min(neighbours, len(xyz)))
    return np.nan_to_num(eigen_features(xyz, k)["surface_variation"], nan=0.0)


def _tight_fitness(
    ps: PreparedCloud, pt: PreparedCloud, T: Sim3, cfg: RegistrationConfig, weights: F64
) -> float:
    """Share of the source's structure (``weights``) within ``checks.rival_distance``
    resolutions of the target: a stricter score that separates an alignment from its
    near-symmetric twin."""
    _, _, residuals, resolution = _fitness(ps, pt, T, cfg)
    inside = residuals <= cfg.checks.rival_distance * resolution
    return float(np.sum(weights * inside) / max(float(np.sum(weights)), 1e-300))


def _flips(source_in_target: F64, T: Sim3, angles_deg: list[float]) -> list[Sim3]:
    """``T`` followed by a turn by each of ``angles_deg`` about each principal axis of the mapped
    source (through its centroid): the alignments a near-symmetric object confuses with the
    right one."""
    from scipy.spatial.transform import Rotation

    c = source_in_target.mean(axis=0)
    _, V = np.linalg.eigh(np.cov((source_in_target - c).T))
    out = []
    for i in range(3):
        for angle in angles_deg:
            R = Rotation.from_rotvec(np.radians(angle) * V[:, i]).as_matrix()
            out.append(Sim3(1.0, R, c - R @ c) @ T)
    return out


def _restarts(
    ps: PreparedCloud,
    ps_sub: PreparedCloud,
    pt: PreparedCloud,
    T_best: Sim3,
    coarse: RegistrationResult | None,
    cfg: RegistrationConfig,
    seed: int,
) -> list[tuple[float, Sim3, float]]:
    """The first fine step run again from the coarse step's distinct runner-ups (up to
    ``checks.restarts``) and from turns of the winner about the source's principal axes
    by ``checks.flip_angles_deg`` (``checks.flip_restarts``), on the subset ``ps_sub`` of
    ``ps``: (fitness, T, scale of the start) each."""
    starts: list[Sim3] = []
    if coarse is not None:
        for alt in coarse.diagnostics.get("alternatives", [])[: cfg.checks.restarts]:
            starts.append(Sim3.from_matrix(np.asarray(alt["matrix"])))
    if cfg.checks.flip_restarts:
        starts += _flips(T_best.apply(ps.xyz), T_best, cfg.checks.flip_angles_deg)
    # A quick version of the first step on a subset: enough to tell right from flipped.
    first = cfg.fine[:1]
    if first and "max_iterations" in type(first[0]).model_fields:
        limit = min(int(first[0].model_dump()["max_iterations"]), cfg.checks.restart_iterations)
        first = [first[0].model_copy(update={"max_iterations": limit})]
    sub = cfg.model_copy(update={"fine": first})
    # Starts that do not even overlap the target as well as the winner (within the ICP's
    # capture range) cannot end better than it: skip them unrefined.
    reach = 4.0 * cfg.checks.inlier_distance * max(pt.voxel, T_best.scale * ps.voxel)

    moved = np.concatenate([T.apply(ps_sub.xyz) for T in [T_best, *starts]])  # one query
    near = np.isfinite(nn_distances(moved, pt.tree, reach)).reshape(len(starts) + 1, -1)
    overlaps = near.mean(axis=1)
    least = cfg.checks.restart_screen * overlaps[0]
    kept = [(k, T0) for k, T0 in enumerate(starts) if overlaps[k + 1] >= least]

    if not kept:
        return []
    reg = build_registrator(sub.fine[0]) if sub.fine else None
    if isinstance(reg, IcpPointToPoint):
        # All starts at once (one KD-tree query per iteration for all of them).
        jobs = [(T0, max(pt.voxel, T0.scale * ps_sub.voxel)) for _, T0 in kept]
        ends = reg.refine_many(ps_sub.xyz, pt.xyz, pt.tree, jobs)
        refined = [(T0, r.T_target_source) for (_, T0), r in zip(kept, ends, strict=True)]
    else:

        def refine(job: tuple[int, Sim3]) -> tuple[Sim3, Sim3]:
            k, T0 = job
            return T0, _fine_chain(ps_sub, pt, T0, sub, seed + 100 + k)[0]

        # Independent restarts on two threads (the KD-tree queries release the GIL).
        with ThreadPoolExecutor(max_workers=2) as pool:
            refined = list(pool.map(refine, kept))
    return [(_fitness(ps_sub, pt, T_r, cfg)[0], T_r, T0.scale) for T0, T_r in refined]


def _subset(ps: PreparedCloud, points: int, seed: int) -> PreparedCloud:
    """``ps`` with at most ``points`` of its points (a random subset, fixed by ``seed``)."""
    return PreparedCloud(subsample(ps.xyz, points, seed), ps.spacing, ps.voxel, ps.points_in)


def _distinct(a: Sim3, b: Sim3) -> bool:
    """Whether two alignments differ by more than 2° or 2 % in scale."""
    return (a.inverse() @ b).rotation_angle_deg() > 2.0 or abs(np.log(a.scale / b.scale)) > 0.02


def register_clouds(
    source_xyz: F64,
    target_xyz: F64,
    config: RegistrationConfig | None = None,
    *,
    seed: int = 0,
    source_name: str = "source",
    target_name: str = "target",
) -> RegistrationOutcome:
    """Find T_target_source mapping (N, 3) source points onto (M, 3) target points.

    Raises:
        InputError: empty, too small or non-finite inputs.
        RegistrationFailed: the result failed a check (message gives fitness and RMSE).
    """
    cfg = config or RegistrationConfig()
    t_all = time.perf_counter()
    src = check_points(source_xyz, source_name)
    tgt = check_points(target_xyz, target_name)
    if cfg.hints.roi is not None:
        tgt = check_points(crop_roi(tgt, cfg.hints.roi), f"{target_name} (inside the ROI)")
    T_init = initial_from_hints(cfg.hints)
    # Work relative to each cloud's median so large georeferenced coordinates lose no precision.
    # (A median of 100k points is as good a reference as that of all of them.)
    c_s = np.median(subsample(src, _COUNT_SAMPLE, seed), axis=0)
    c_t = np.median(subsample(tgt, _COUNT_SAMPLE, seed), axis=0)
    to_src = Sim3(1.0, np.eye(3), -c_s)
    to_tgt = Sim3(1.0, np.eye(3), -c_t)
    t0 = time.perf_counter()
    # Both clouds at once: the sorting, KD-tree and Open3D parts release the GIL.
    with ThreadPoolExecutor(max_workers=2) as pool:
        job = pool.submit(
            prepare_cloud, to_src.apply(src), cfg.preprocess, cfg.preprocess.max_source_points, seed
        )
        pt = prepare_cloud(
            to_tgt.apply(tgt), cfg.preprocess, cfg.preprocess.max_target_points, seed
        )
        ps = job.result()
    steps: list[dict[str, Any]] = [{"step": "preprocess", "time_s": time.perf_counter() - t0}]
    check_points(ps.xyz, f"{source_name} (after preprocessing)")
    check_points(pt.xyz, f"{target_name} (after preprocessing)")
    # Centred source → centred target; without hints the identity (the coarse step then
    # searches scales widely; with hints it trusts their scale within a tolerance).
    has_hint = not np.allclose(T_init.matrix, np.eye(4))
    T = to_tgt @ T_init @ to_src.inverse() if has_hint else Sim3.identity()
    coarse_result: RegistrationResult | None = None
    if cfg.coarse is not None:
        coarse_result = build_registrator(cfg.coarse).register(ps.xyz, pt.xyz, T, seed=seed)
        steps.append(_step_record(f"coarse:{cfg.coarse.type}", coarse_result))
        T = coarse_result.T_target_source
    coarse_scale = T.scale
    # The fine steps see the target near the source only, at its own resolution.
    t0 = time.perf_counter()
    moved = T.apply(ps.xyz)
    margin = 0.15 * float(np.linalg.norm(moved.max(axis=0) - moved.min(axis=0)))
    # Worth a finer preparation of the part that matters? (Judged on the prepared points.)
    if _near(pt.xyz, moved, margin).sum() < 0.7 * len(pt.xyz):
        tgt_c = to_tgt.apply(tgt)
        near = tgt_c[_near(tgt_c, moved, margin)]
        pt = prepare_cloud(near, cfg.preprocess, cfg.preprocess.max_target_points, seed)
        check_points(pt.xyz, f"{target_name} (near the coarse alignment)")
        steps.append({"step": "target_near_source", "time_s": time.perf_counter() - t0})
    T, fine_steps = _fine_chain(ps, pt, T, cfg, seed, first_points=cfg.fine_first_points)
    steps += fine_steps
    t0 = time.perf_counter()
    ps_sub = _subset(ps, cfg.checks.restart_points, seed)
    tries = [(_fitness(ps_sub, pt, T, cfg)[0], T, coarse_scale)]
    tries += _restarts(ps, ps_sub, pt, T, coarse_result, cfg, seed)
    restart: dict[str, Any] | None = None
    if len(tries) > 1:
        best_f, best_T, start_scale = max(tries, key=lambda x: x[0])
        if best_T is not T and _distinct(best_T, T):
            # A restart won elsewhere: finish it with the rest of the chain. (One that ends
            # where the chain did only scores higher by the quick step's own criterion.)
            log.info("a restart fits better (%.3f > %.3f); taking it", best_f, tries[0][0])
            coarse_scale = start_scale  # the scale check compares with where it started
            T, _ = _fine_chain(ps, pt, best_T, cfg.model_copy(update={"fine": cfg.fine[1:]}), seed)
        others = sorted((t for t in tries if _distinct(t[1], T)), key=lambda x: -x[0])
        steps.append({"step": f"restarts ({len(tries) - 1})", "time_s": time.perf_counter() - t0})
        if others and others[0][0] >= cfg.checks.max_rival_fitness * best_f:
            # A quick restart that scores close: refine it fully before calling it a rival.
            # The whole chain on the restarts' subset, compared by structure-weighted fitness.
            t0 = time.perf_counter()
            weights = structure_weights(ps_sub.xyz)
            T_r, _ = _fine_chain(ps_sub, pt, others[0][1], cfg, seed + 200)
            f_best = _tight_fitness(ps_sub, pt, T, cfg, weights)
            f_r = _tight_fitness(ps_sub, pt, T_r, cfg, weights)
            if f_r > f_best:  # the rival wins: finish it on every source point
                log.info("the refined rival fits better (%.3f > %.3f); taking it", f_r, f_best)
                T_r_all, _ = _fine_chain(
                    ps, pt, T_r, cfg, seed + 300, first_points=cfg.fine_first_points
                )
                T, T_r, f_best, f_r = T_r_all, T, f_r, f_best
                coarse_scale = others[0][2]
            steps.append({"step": "rival refined", "time_s": time.perf_counter() - t0})
            if _distinct(T_r, T):
                restart = {
                    "fitness": f_r,
                    "share": f_r / max(f_best, 1e-12),
                    "rotation_deg": (T_r.inverse() @ T).rotation_angle_deg(),
                    "scale_ratio": T_r.scale / T.scale,
                }
    fitness, rmse, residuals, resolution = _fitness(ps, pt, T, cfg)
    T_full = to_tgt.inverse() @ T @ to_src
    diagnostics: dict[str, Any] = {
        "steps": steps,
        "resolution": resolution,
        "inlier_distance": cfg.checks.inlier_distance * resolution,
        "coarse": None if coarse_result is None else coarse_result.diagnostics,
        "coarse_scale": coarse_scale,
        "restart": restart,
        "source_points_used": len(ps.xyz),
        "target_points_used": len(pt.xyz),
    }
    result = RegistrationResult(
        T_target_source=T_full,
        converged=all(bool(st.get("converged", True)) for st in steps),
        iterations=sum(int(st.get("iterations", 0)) for st in steps),
        fitness=fitness,
        inlier_rmse=rmse,
        runtime_s=time.perf_counter() - t_all,
        diagnostics=diagnostics,
    )
    check_result(result, cfg.checks, resolution=resolution, coarse=coarse_result)
    prep = {
        name: {"points": c.points_in, "spacing": c.spacing, "voxel": c.voxel, "kept": len(c.xyz)}
        for name, c in (("source", ps), ("target", pt))
    }
    return RegistrationOutcome(result, steps, residuals, resolution, prep)
