"""Fine registration by generalized ICP: Open3D's and small_gicp's (both rigid; the scale is
kept from the initial transform). Distances are multiples of the caller's ``resolution``."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from fusion.optional import optional_import
from fusion.registration.base import register_registrator
from fusion.registration.classical.icp import _kernel, refine_open3d
from fusion.registration.template import BaseRegistrator, Estimate, FineConfig, Job
from fusion.types import Sim3


class GicpConfig(FineConfig):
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


class SmallGicpConfig(FineConfig):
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


class Gicp(BaseRegistrator[GicpConfig]):
    """Open3D generalized ICP."""

    def solve(self, job: Job) -> Estimate:
        """Refine rotation and translation; (N, 3) source, (M, 3) target."""
        import open3d as o3d

        cfg = self.cfg
        est = o3d.pipelines.registration.TransformationEstimationForGeneralizedICP(
            epsilon=1e-3, kernel=_kernel(cfg.kernel, cfg.kernel_scale * job.resolution)
        )
        T, it, conv = refine_open3d(
            job.source,
            job.target,
            job.start,
            estimation=est,
            max_distance=cfg.max_distance * job.resolution,
            max_iterations=cfg.max_iterations,
            target_normal_radius=None,
        )
        return Estimate(T, conv, it)


class SmallGicp(BaseRegistrator[SmallGicpConfig]):
    """small_gicp's ``align`` (GICP by default), run on the source pre-mapped by the init."""

    def solve(self, job: Job) -> Estimate:
        """Refine rotation and translation; (N, 3) source, (M, 3) target."""
        small_gicp = optional_import("small_gicp", "registration", "the small_gicp registrator")
        cfg = self.cfg
        resolution = job.resolution
        moved = job.start.apply(job.source)
        # small_gicp quantises at 21 bits per axis: work relative to the target's centre.
        c = job.target.mean(axis=0)
        res = small_gicp.align(
            np.ascontiguousarray(job.target - c),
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
        T = centre @ Sim3(1.0, M[:3, :3], M[:3, 3]) @ centre.inverse() @ job.start
        return Estimate(T, bool(res.converged), int(res.iterations))


register_registrator("gicp", GicpConfig, lambda cfg: Gicp(cfg), "fine: generalized ICP (Open3D)")
register_registrator(
    "small_gicp", SmallGicpConfig, lambda cfg: SmallGicp(cfg), "fine: generalized ICP (small_gicp)"
)
