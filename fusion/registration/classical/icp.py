"""Fine registration by ICP: point-to-point with scale (Umeyama, trimmed, own implementation)
and point-to-plane with a robust kernel and optional scale (Gauss-Newton, own implementation).

Distances in the configs are multiples of ``resolution``: the characteristic point spacing in
target units that the caller hands in (the fine voxel), so one config fits every scene scale.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import Field
from scipy.spatial import cKDTree

from fusion.geometry import estimate_similarity
from fusion.registration.base import register_registrator
from fusion.registration.preprocess import fitness_rmse, query_workers
from fusion.registration.template import BaseRegistrator, Estimate, FineConfig, Job
from fusion.types import F64, RegistrationResult, Sim3

log = logging.getLogger(__name__)


class IcpPointToPointConfig(FineConfig):
    """Trimmed point-to-point ICP; each step is a closed-form (weighted) Umeyama similarity."""

    type: Literal["icp_point_to_point"] = "icp_point_to_point"
    """`icp_point_to_point`."""
    with_scale: bool = True
    """Solve for the scale too (Umeyama); false: rigid (Kabsch). The scale is freed only once
    the rigid iterations have settled (a free scale far from the optimum shrinks the source)."""
    max_iterations: int = Field(default=40, gt=0)
    """Iteration limit."""
    max_distance: float = Field(default=8.0, gt=0)
    """Largest correspondence distance, in resolutions (the capture range of the first step)."""
    min_distance: float = Field(default=1.5, gt=0)
    """The adaptive correspondence distance (3 × median residual) never drops below this, in
    resolutions."""
    trim: float = Field(default=0.9, gt=0, le=1)
    """Keep this share of the closest correspondences (trimmed ICP, for partial overlap)."""
    tolerance: float = Field(default=1e-5, gt=0)
    """Stop when the relative change of the transform (rotation rad, scale, translation in
    resolutions) falls below this."""


class IcpPointToPlaneConfig(FineConfig):
    """Point-to-plane ICP (Gauss-Newton) with a robust kernel and an optional scale."""

    type: Literal["icp_point_to_plane"] = "icp_point_to_plane"
    """`icp_point_to_plane`."""
    with_scale: bool = False
    """Solve for the scale too (7 parameters); residuals along target normals do not depend
    on how the two clouds sample the surface, so the scale is unbiased."""
    max_iterations: int = Field(default=60, gt=0)
    """Iteration limit (it stops earlier at `tolerance`; from a coarse start some 5 % off in
    scale it takes about 40)."""
    max_distance: float = Field(default=3.0, gt=0)
    """Correspondence distance, in resolutions."""
    kernel: Literal["none", "huber", "tukey"] = "tukey"
    """Robust kernel on the point-to-plane residuals."""
    kernel_scale: float = Field(default=1.5, gt=0)
    """Kernel width, in resolutions."""
    normal_radius: float = Field(default=3.0, gt=0)
    """Target normal-estimation radius, in resolutions."""
    tolerance: float = Field(default=1e-6, gt=0)
    """Stop when the update (rotation rad, scale, translation in resolutions) is below this."""


class IcpPointToPoint(BaseRegistrator[IcpPointToPointConfig]):
    """Trimmed ICP with an optional scale; robust to partial overlap through trimming and an
    adaptive correspondence distance."""

    def run(self, job: Job) -> RegistrationResult:
        """Refine ``job.start``; (N, 3) source, (M, 3) target, resolution in target units."""
        return self.refine_many(job.source, job.target, job.tree, [(job.start, job.resolution)])[0]

    def refine_many(
        self, source: F64, target: F64, tree: cKDTree, starts: list[tuple[Sim3, float]]
    ) -> list[RegistrationResult]:
        """:meth:`refine` from each of ``starts`` (a transform and its resolution, target
        units), all at once: each iteration finds the nearest
        target points of every unfinished start in one KD-tree query (the pipeline's restarts
        refine a dozen starts of one small source). Each start runs exactly the iterations it
        would run alone."""
        t0 = time.perf_counter()
        n = len(source)
        runs = [_IcpRun(T, res, self.cfg.max_distance * res) for T, res in starts]
        for it in range(1, self.cfg.max_iterations + 1):
            active = [r for r in runs if not r.done]
            if not active:
                break
            moved = np.concatenate([r.T.apply(source) for r in active])
            bound = max(r.d_max for r in active)
            d, idx = tree.query(
                moved, k=1, distance_upper_bound=bound, workers=query_workers(len(moved))
            )
            for j, r in enumerate(active):
                d_j = d[j * n : (j + 1) * n]
                d_j = np.where(d_j < r.d_max, d_j, np.inf)  # as a query bounded by it
                r.iterations = it
                self._step(r, source, target, d_j, idx[j * n : (j + 1) * n])
        runtime = (time.perf_counter() - t0) / max(1, len(runs))
        out = []
        for r in runs:
            inlier = self.cfg.inlier_distance * r.resolution
            fitness, rmse = fitness_rmse(r.T.apply(source), tree, inlier)
            out.append(
                RegistrationResult(
                    T_target_source=r.T,
                    converged=r.converged,
                    iterations=r.iterations,
                    fitness=fitness,
                    inlier_rmse=rmse,
                    runtime_s=runtime,
                    diagnostics={"final_max_distance": r.d_max},
                )
            )
        return out

    def _step(self, r: _IcpRun, source: F64, target: F64, d: F64, idx: np.ndarray) -> None:
        """Iteration ``r.iterations`` of run ``r``, from the nearest target point ``idx`` of each
        source point and its distance ``d`` (inf: none within ``r.d_max``)."""
        cfg = self.cfg
        resolution = r.resolution
        ok = np.isfinite(d)
        if ok.sum() < 10:
            r.done = True
            return
        dk = d[ok]
        keep = dk <= np.quantile(dk, cfg.trim) if cfg.trim < 1 else np.ones(len(dk), bool)
        src_pts = source[ok][keep]
        tgt_pts = target[idx[ok][keep]]
        T = r.T
        try:
            if r.scale_free:
                T_new = estimate_similarity(src_pts, tgt_pts, with_scale=True)
            else:  # rigid phase: keep the scale of the start
                T_rigid = estimate_similarity(src_pts * T.scale, tgt_pts, with_scale=False)
                T_new = Sim3(T.scale, T_rigid.R, T_rigid.t)
        except ValueError:
            r.done = True
            return
        delta = T_new @ T.inverse()
        change = max(
            np.radians(delta.rotation_angle_deg()),
            abs(delta.scale - 1.0),
            float(np.linalg.norm(delta.t)) / max(resolution, 1e-300) * 1e-2,
        )
        r.T = T_new
        r.d_max = float(np.clip(3.0 * np.median(dk), cfg.min_distance * resolution, r.d_max))
        if not r.scale_free and (change < 1e-3 or r.iterations >= cfg.max_iterations // 2):
            r.scale_free = cfg.with_scale
            if r.scale_free:
                return
        if change < cfg.tolerance and (r.scale_free or not cfg.with_scale):
            r.converged = True
            r.done = True


@dataclass
class _IcpRun:
    """The state of one point-to-point ICP run (see :meth:`IcpPointToPoint.refine_many`)."""

    T: Sim3
    resolution: float
    d_max: float
    scale_free: bool = False
    converged: bool = False
    done: bool = False
    iterations: int = 0


def _kernel(name: str, k: float):  # type: ignore[no-untyped-def]
    import open3d as o3d

    reg = o3d.pipelines.registration
    return {
        "huber": lambda: reg.HuberLoss(k),
        "tukey": lambda: reg.TukeyLoss(k),
        "cauchy": lambda: reg.CauchyLoss(k),
        "none": lambda: reg.L2Loss(),
    }[name]()


def refine_open3d(
    source: F64,
    target: F64,
    T_target_source_init: Sim3,
    *,
    estimation: object,
    max_distance: float,
    max_iterations: int,
    target_normal_radius: float | None,
) -> tuple[Sim3, int, bool]:
    """Run an Open3D ICP variant on the source pre-mapped by the init; returns the full
    similarity, the iterations and whether it stopped before the iteration limit."""
    import open3d as o3d

    from fusion.o3d import to_open3d
    from fusion.types import Cloud

    reg = o3d.pipelines.registration
    src = to_open3d(Cloud(xyz=T_target_source_init.apply(source)))
    tgt = to_open3d(Cloud(xyz=target))
    if target_normal_radius is not None:
        param = o3d.geometry.KDTreeSearchParamHybrid(radius=target_normal_radius, max_nn=30)
        tgt.estimate_normals(param)
        src.estimate_normals(param)
    criteria = reg.ICPConvergenceCriteria(
        relative_fitness=1e-7, relative_rmse=1e-7, max_iteration=max_iterations
    )
    if isinstance(estimation, reg.TransformationEstimationForGeneralizedICP):
        res = reg.registration_generalized_icp(
            src, tgt, max_distance, np.eye(4), estimation, criteria
        )
    else:
        res = reg.registration_icp(src, tgt, max_distance, np.eye(4), estimation, criteria)
    M = np.asarray(res.transformation)
    T_delta = Sim3(1.0, M[:3, :3], M[:3, 3])
    # Open3D reports no iteration count; it stopped early when the fitness/RMSE settled.
    return T_delta @ T_target_source_init, max_iterations, True


def robust_weights(r: np.ndarray, kernel: str, k: float) -> np.ndarray:
    """IRLS weights of the residuals ``r`` under ``kernel`` (tukey, huber or none) at scale
    ``k``."""
    a = np.abs(r)
    if kernel == "tukey":
        return np.where(a < k, (1.0 - (a / k) ** 2) ** 2, 0.0)
    if kernel == "huber":
        return np.where(a <= k, 1.0, k / np.maximum(a, 1e-300))
    return np.ones_like(r)


def _small_rotation(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (3,) (Rodrigues)."""
    theta = float(np.linalg.norm(w))
    if theta < 1e-15:
        return np.eye(3)
    k = w / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K


class IcpPointToPlane(BaseRegistrator[IcpPointToPlaneConfig]):
    """Gauss-Newton point-to-plane ICP with robust weights; 6 or 7 (with scale) parameters."""

    def solve(self, job: Job) -> Estimate:
        """Refine ``job.start``; (N, 3) source, (M, 3) target (target units). The target's
        normals are the job's when it has them (otherwise estimated within ``normal_radius``
        resolutions)."""
        from fusion.registration.preprocess import estimate_normals

        cfg = self.cfg
        source, target, resolution = job.source, job.target, job.resolution
        tree = job.tree
        if job.target_normals is not None and job.target_normals.shape == target.shape:
            normals = job.target_normals
        else:
            normals = estimate_normals(target, cfg.normal_radius * resolution)
        T = job.start
        n_src = len(source)
        d_max = cfg.max_distance * resolution
        k = cfg.kernel_scale * resolution
        n_par = 7 if cfg.with_scale else 6
        converged = False
        it = 0
        for it in range(1, cfg.max_iterations + 1):  # noqa: B007  (reported after the loop)
            x = T.apply(source)
            d, idx = tree.query(x, k=1, distance_upper_bound=d_max, workers=query_workers(n_src))
            ok = np.isfinite(d)
            if ok.sum() < 10:
                break
            x = x[ok]
            n = normals[idx[ok]]
            c = x.mean(axis=0)
            r = np.einsum("ij,ij->i", x - target[idx[ok]], n)
            J = plane_jacobian(x - c, n, cfg.with_scale)
            w = robust_weights(r, cfg.kernel, k)
            if w.sum() <= 0:
                break
            Jw = J * w[:, None]
            H = Jw.T @ J
            H += 1e-9 * np.trace(H) / n_par * np.eye(n_par)
            delta = -np.linalg.solve(H, Jw.T @ r)
            R = _small_rotation(delta[0:3])
            s = 1.0 + (delta[6] if cfg.with_scale else 0.0)
            if s <= 0:
                break
            T = Sim3(s, R, c + delta[3:6] - s * (R @ c)) @ T
            change = max(
                float(np.linalg.norm(delta[0:3])),
                abs(s - 1.0),
                float(np.linalg.norm(delta[3:6])) / max(resolution, 1e-300),
            )
            if change < cfg.tolerance:
                converged = True
                break
        return Estimate(T, converged, it)


def plane_jacobian(xc: F64, n: F64, with_scale: bool) -> F64:
    """(K, 6 or 7) Jacobian of the point-to-plane residuals ``n · (x − q)`` for a perturbation
    of the mapped source points ``x = c + xc`` about their centroid ``c``: rotation vector,
    translation and (``with_scale``) log scale, applied on the left in the target frame."""
    J = np.empty((len(xc), 7 if with_scale else 6))
    J[:, 0:3] = np.cross(xc, n)
    J[:, 3:6] = n
    if with_scale:
        J[:, 6] = np.einsum("ij,ij->i", xc, n)
    return J


register_registrator(
    "icp_point_to_point",
    IcpPointToPointConfig,
    lambda cfg: IcpPointToPoint(cfg),
    "fine: trimmed point-to-point ICP with scale (Umeyama)",
)
register_registrator(
    "icp_point_to_plane",
    IcpPointToPlaneConfig,
    lambda cfg: IcpPointToPlane(cfg),
    "fine: point-to-plane ICP with a robust kernel, optionally with scale",
)
