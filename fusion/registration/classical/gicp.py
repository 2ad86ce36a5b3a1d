"""Fine registration by generalized ICP: Open3D's and small_gicp's (both rigid; the scale is
kept from the initial transform). Distances are multiples of the caller's ``resolution``."""

from __future__ import annotations

import time
from typing import Literal

import numpy as np
from pydantic import Field
from scipy.spatial import cKDTree

from fusion.optional import optional_import
from fusion.registration.base import RegistratorConfig, register_registrator
from fusion.registration.classical.icp import _kernel, refine_open3d
from fusion.registration.preprocess import fitness_rmse
from fusion.types import F64, RegistrationResult, Sim3


class GicpConfig(RegistratorConfig):
    """Generalized ICP (plane-to-plane) by Open3D, with a robust kernel."""

    type: Literal["gicp"] = "gicp"
    """`gicp`."""
    max_iterations: int = Field(default=30, gt=0)
    """Iteration limit."""
    max_distance: float = Field(default=3.0, gt=0)
    """Correspondence distance, in resolutions."""
    kernel: Literal["none", "huber", "tukey", "cauchy"] = "huber"
    """Robust kernel on the residuals."""
    kernel_scale: float = Field(default=1.0, gt=0)
    """Kernel width, in resolutions."""
    inlier_distance: float = Field(default=2.0, gt=0)
    """Distance for the reported fitness and RMSE, in resolutions."""


class SmallGicpConfig(RegistratorConfig):
    """Generalized ICP by small_gicp (fast, multi-threaded)."""

    type: Literal["small_gicp"] = "small_gicp"
    """`small_gicp`."""
    variant: Literal["GICP", "VGICP", "PLANE_ICP", "ICP"] = "GICP"
    """small_gicp's registration type."""
    max_iterations: int = Field(default=30, gt=0)
    """Iteration limit."""
    max_distance: float = Field(default=3.0, gt=0)
    """Correspondence distance, in resolutions."""
    downsampling: float = Field(default=0.5, gt=0)
    """small_gicp's own voxel downsampling, in resolutions."""
    threads: int = Field(default=2, gt=0)
    """Worker threads."""
    inlier_distance: float = Field(default=2.0, gt=0)
    """Distance for the reported fitness and RMSE, in resolutions."""


class Gicp:
    """Open3D generalized ICP."""

    def __init__(self, cfg: GicpConfig) -> None:
        self.cfg = cfg

    def register(
        self,
        source: F64,
        target: F64,
        T_target_source_init: Sim3,
        *,
        resolution: float = 1.0,
        seed: int = 0,
    ) -> RegistrationResult:
        """Refine rotation and translation; (N, 3) source, (M, 3) target."""
        import open3d as o3d

        t0 = time.perf_counter()
        cfg = self.cfg
        est = o3d.pipelines.registration.TransformationEstimationForGeneralizedICP(
            epsilon=1e-3, kernel=_kernel(cfg.kernel, cfg.kernel_scale * resolution)
        )
        T, it, conv = refine_open3d(
            source,
            target,
            T_target_source_init,
            estimation=est,
            max_distance=cfg.max_distance * resolution,
            max_iterations=cfg.max_iterations,
            target_normal_radius=None,
        )
        fitness, rmse = fitness_rmse(
            T.apply(source), cKDTree(target), cfg.inlier_distance * resolution
        )
        return RegistrationResult(T, conv, it, fitness, rmse, time.perf_counter() - t0)


class SmallGicp:
    """small_gicp's ``align`` (GICP by default), run on the source pre-mapped by the init."""

    def __init__(self, cfg: SmallGicpConfig) -> None:
        self.cfg = cfg

    def register(
        self,
        source: F64,
        target: F64,
        T_target_source_init: Sim3,
        *,
        resolution: float = 1.0,
        seed: int = 0,
    ) -> RegistrationResult:
        """Refine rotation and translation; (N, 3) source, (M, 3) target."""
        small_gicp = optional_import("small_gicp", "registration", "the small_gicp registrator")
        t0 = time.perf_counter()
        cfg = self.cfg
        moved = T_target_source_init.apply(source)
        # small_gicp quantises at 21 bits per axis: work relative to the target's centre.
        c = target.mean(axis=0)
        res = small_gicp.align(
            np.ascontiguousarray(target - c),
            np.ascontiguousarray(moved - c),
            registration_type=cfg.variant,
            voxel_resolution=resolution,
            downsampling_resolution=cfg.downsampling * resolution,
            max_correspondence_distance=cfg.max_distance * resolution,
            num_threads=cfg.threads,
            max_iterations=cfg.max_iterations,
        )
        M = np.asarray(res.T_target_source)
        centre = Sim3(1.0, np.eye(3), c)
        T = centre @ Sim3(1.0, M[:3, :3], M[:3, 3]) @ centre.inverse() @ T_target_source_init
        fitness, rmse = fitness_rmse(
            T.apply(source), cKDTree(target), cfg.inlier_distance * resolution
        )
        return RegistrationResult(
            T, bool(res.converged), int(res.iterations), fitness, rmse, time.perf_counter() - t0
        )


register_registrator("gicp", GicpConfig, lambda cfg: Gicp(cfg), "fine: generalized ICP (Open3D)")
register_registrator(
    "small_gicp", SmallGicpConfig, lambda cfg: SmallGicp(cfg), "fine: generalized ICP (small_gicp)"
)
