"""The ``fuse`` stage: weighted voxel fusion of the clipped LiDAR and photo clouds, colour onto
the LiDAR geometry (nearby photo points, or the photos with an occlusion test)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from fusion.atomic import write_json_atomic
from fusion.clip.frames import load_cameras, load_transform
from fusion.config import ExecutorConfig, StageConfig, StrictModel
from fusion.errors import InputError
from fusion.fuse import (
    PointWeight,
    ProjectionOptions,
    Source,
    colour_voxels,
    fuse_files,
    write_fused,
)
from fusion.fuse.voxel import redundant_voxels, select_voxels
from fusion.io.tools import cloud_points
from fusion.memory import MemoryPlan, executor_for, plan_for
from fusion.parallel import make_executor
from fusion.pipeline import Stage, StageContext, StageResult, register_stage
from fusion.registration.outputs import registration_uncertainty


class PointWeightConfig(StrictModel):
    """A per-point weight factor of one source."""

    mode: Literal["value", "inverse_square", "range"] = "inverse_square"
    """`value`: the attribute itself; `inverse_square`: 1 / (1 + (attribute / scale)²), e.g. of
    the SfM `reprojection_error` (px); `range`: the same of the distance to `origin` (m)."""
    attribute: str | None = None
    """The attribute read by `value` and `inverse_square` (e.g. `reprojection_error`)."""
    scale: float = Field(default=1.0, gt=0)
    """The attribute value (or range in m) at which the weight halves."""
    origin: tuple[float, float, float] | None = None
    """The station position for `range` (cloud frame, m)."""


class ColourConfig(StrictModel):
    """How fused points without colour get one."""

    method: Literal["none", "nearest", "projection", "auto"] = "auto"
    """`nearest`: from the nearest photo-coloured voxels; `projection`: from the photos (needs
    the `cameras` input); `auto`: projection when cameras are given, then nearest."""
    k: int = Field(default=4, gt=0)
    """Neighbours of `nearest` (inverse-distance weighted)."""
    max_distance_m: float = Field(default=0.05, gt=0)
    """Search radius of `nearest`, m."""
    cell_px: int = Field(default=2, gt=0)
    """Z-buffer cell edge of the occlusion test, pixels."""
    depth_tolerance_m: float = Field(default=0.03, ge=0)
    """Absolute depth slack of the occlusion test, m."""
    depth_tolerance_rel: float = Field(default=0.02, ge=0)
    """Relative depth slack of the occlusion test (share of the depth)."""


class FuseConfig(StageConfig):
    """Options of the voxel fusion."""

    type: str = "fuse"
    voxel_size_m: float = Field(default=0.01, gt=0)
    """Edge of the (finest) voxels, m."""
    coarse_factor: int = Field(default=1, ge=1)
    """Density-adaptive size: coarse cells of `coarse_factor` voxels per axis where both
    sources are dense are fused into one voxel; elsewhere the fine voxels stay (1: off)."""
    dense_min_points: int = Field(default=8, ge=1)
    """A coarse cell is dense when each source has at least this many points in it."""
    lidar_weight: float = Field(default=1.0, ge=0)
    """Weight of each LiDAR point."""
    photo_weight: float = Field(default=1.0, ge=0)
    """Weight of each photo-cloud point."""
    lidar_point_weight: PointWeightConfig | None = None
    """Optional per-point weight of the LiDAR (e.g. `{mode: range, origin: [...]}`)."""
    photo_point_weight: PointWeightConfig | None = None
    """Optional per-point weight of the photo cloud (e.g. `{attribute: reprojection_error}`)."""
    map_photo: bool = False
    """The photo cloud is in the photo (SfM) frame: map it with the `registration` input."""
    colour: ColourConfig = Field(default_factory=ColourConfig)
    """Colour onto geometry."""
    photo_redundant_m: float | None = Field(default=None, gt=0)
    """After colouring, drop photo-only voxels within this distance of a voxel with LiDAR
    points: where the LiDAR saw the surface its geometry stands (carrying the photo colour),
    and photo points stay only where they fill the LiDAR's gaps. Null: keep every voxel."""
    output_format: Literal["las", "laz", "ply"] = "las"
    """Format of the fused cloud."""
    chunk_points: int = Field(default=2_000_000, gt=0)
    """Points per chunk."""


@register_stage
class FuseStage(Stage):
    """Fuses the LiDAR and photo clouds into weighted voxel centroids with photo colour."""

    type_name = "fuse"
    Config = FuseConfig
    inputs: ClassVar[dict[str, bool]] = {
        "lidar": True,
        "photo": True,
        "cameras": False,
        "photos": False,
        "registration": False,
    }
    outputs = ("fused", "fuse_report")
    summary = "weighted voxel fusion of LiDAR + photo cloud, colour onto the LiDAR geometry"

    def memory_plan(
        self, config: StageConfig, inputs: Mapping[str, Path], executor: ExecutorConfig
    ) -> MemoryPlan:
        """Chunks of either cloud (~200 B a point: the chunk, its voxel keys and sums) and the
        merged voxel table held whole (~200 B a voxel; at most one voxel per input point)."""
        assert isinstance(config, FuseConfig)
        points = sum(cloud_points(Path(inputs[k])) for k in ("lidar", "photo"))
        return plan_for(self.type_name, executor, config.chunk_points, 200, points * 200)

    def run(self, ctx: StageContext) -> StageResult:
        """Fuse, colour, write fused.<fmt> and fuse.json."""

        cfg = ctx.config
        assert isinstance(cfg, FuseConfig)
        memory = self.memory_plan(cfg, ctx.inputs, ctx.executor)
        registration = ctx.inputs.get("registration")
        T = None
        if cfg.map_photo:
            if registration is None:
                raise InputError(
                    ctx.inputs["photo"],
                    "map_photo needs a registration input",
                    expected="inputs.registration",
                )
            T = load_transform(registration)
        sources = [
            Source(ctx.inputs["lidar"], "lidar", cfg.lidar_weight, _pw(cfg.lidar_point_weight)),
            Source(ctx.inputs["photo"], "photo", cfg.photo_weight, _pw(cfg.photo_point_weight), T),
        ]
        with make_executor(executor_for(ctx.executor, memory)) as ex:
            result = fuse_files(
                sources,
                cfg.voxel_size_m,
                coarse_factor=cfg.coarse_factor,
                dense_min_points=cfg.dense_min_points,
                executor=ex,
                chunk_points=memory.chunk_points,
            )
        views = images = None
        if "cameras" in ctx.inputs:
            cams = load_cameras(ctx.inputs["cameras"], registration, ctx.inputs.get("photos"))
            views, images = cams.views, cams.images
        c = cfg.colour
        colour_source = colour_voxels(
            result.voxels,
            c.method,
            views=views,
            images=images,
            k=c.k,
            max_distance_m=c.max_distance_m,
            opts=ProjectionOptions(c.cell_px, c.depth_tolerance_m, c.depth_tolerance_rel),
        )
        dropped = 0
        if cfg.photo_redundant_m is not None:
            keep = ~redundant_voxels(result.voxels, cfg.photo_redundant_m)
            dropped = int((~keep).sum())
            result.voxels = select_voxels(result.voxels, keep)
            colour_source = colour_source[keep]
        out = write_fused(
            ctx.out_dir / f"fused.{cfg.output_format}",
            result.voxels,
            ["lidar", "photo"],
            colour_source=colour_source,
            crs=result.crs,
            registration=None if registration is None else registration_uncertainty(registration),
        )
        report = fuse_summary(result, colour_source)
        report["photo_redundant_dropped"] = dropped
        report["memory"] = memory.to_dict()
        rep = write_json_atomic(ctx.out_dir / "fuse.json", report)
        return StageResult(artefacts={"fused": out, "fuse_report": rep}, metrics=report)


def _pw(cfg: PointWeightConfig | None) -> Any:
    if cfg is None:
        return None
    return PointWeight(cfg.mode, cfg.attribute, cfg.scale, cfg.origin)


def fuse_summary(result: Any, colour_source: Any) -> dict[str, Any]:
    """JSON-ready figures of a fusion: points in, voxels out, per-source and colour counts."""
    v = result.voxels
    return {
        "points_in": dict(zip([s.name for s in result.sources], result.points_in, strict=True)),
        "voxels": len(v),
        "voxel_size_m": result.grid.voxel_size_m,
        "coarse_voxels": int(np.sum(v.voxel_size_m > result.grid.voxel_size_m * 1.0001)),
        "voxels_with": {
            s.name: int(np.sum(v.counts[:, i] > 0)) for i, s in enumerate(result.sources)
        },
        "colour_source": {
            name: int(np.sum(colour_source == code))
            for code, name in enumerate(("none", "own", "nearest", "projection"))
        },
    }
