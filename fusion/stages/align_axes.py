"""The ``align_axes`` stage: rotate a LAS/LAZ scan onto its building's axes (chunked)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import ClassVar, Literal

from pydantic import Field, field_validator

from fusion.align import YawParams, align_axes
from fusion.config import ExecutorConfig, StageConfig
from fusion.memory import MemoryPlan, executor_for, plan_memory
from fusion.parallel import make_executor
from fusion.pipeline import Stage, StageContext, StageResult, register_stage


class AlignAxesConfig(StageConfig):
    """Options of the axis alignment (the defaults suit terrestrial scans of buildings)."""

    type: str = "align_axes"
    voxel_size_m: float = Field(default=0.02, gt=0)
    """Voxel edge of the density normalisation, m: a planar cell's weight is its number of
    occupied voxels, so densely scanned areas near a station do not dominate."""
    cell_voxels: int = Field(default=32, gt=0)
    """Edge of the grid cells whose points define one plane normal, in voxels (a power of two;
    32 × 2 cm = 64 cm). Normals come from PCA of all points inside each cell's inscribed
    sphere (grid neighbourhoods: one sort per chunk, no KD-tree)."""
    min_cell_points: int = Field(default=12, gt=2)
    """Cells with fewer points are not used."""
    max_flatness: float = Field(default=0.05, gt=0, lt=1)
    """A cell is planar when λ_min / λ_mid of its covariance is below this."""
    wall_max_tilt_deg: float = Field(default=10.0, gt=0, lt=90)
    """Planar cells whose normal is within this of horizontal count as walls."""
    bin_deg: float = Field(default=0.01, gt=0, le=1)
    """Histogram bin width, degrees (must divide 90)."""
    chunk_points: int = Field(default=1_000_000, gt=0)
    """Points per chunk (a chunk is one task for a worker; memory grows with it)."""
    min_confidence: float = Field(default=0.3, ge=0, le=1)
    """Refuse to rotate below this confidence (share of wall weight within ±1° of the peak ×
    (1 − relative height of the second peak))."""
    min_wall_cells: int = Field(default=20, ge=1)
    """Refuse to rotate when fewer planar wall cells than this were found."""
    pivot: tuple[float, float, float] | None = None
    """Point the rotation is about (file coordinates); unset: the header's bounding-box centre."""
    output_format: Literal["same", "las", "laz"] = "same"
    """File type of the rotated cloud: the input's, or las / laz."""
    sample_step: int = Field(default=1, gt=0)
    """Analyse every n-th point only (a faster, approximate mode; 1 = every point)."""

    @field_validator("bin_deg")
    @classmethod
    def _divides_90(cls, v: float) -> float:
        n = round(90.0 / v)
        if abs(n * v - 90.0) > 1e-9:
            raise ValueError(f"bin_deg must divide 90, got {v}")
        return v

    @field_validator("cell_voxels")
    @classmethod
    def _power_of_two(cls, v: int) -> int:
        if v & (v - 1):
            raise ValueError(f"cell_voxels must be a power of two, got {v}")
        return v


@register_stage
class AlignAxesStage(Stage):
    """Finds the yaw of the building's walls and writes the scan rotated onto its axes."""

    type_name = "align_axes"
    Config = AlignAxesConfig
    inputs: ClassVar[dict[str, bool]] = {"lidar": True}
    outputs = ("lidar", "yaw", "yaw_histogram")
    summary = "rotate a LAS/LAZ scan onto the building's axes (chunked, bounded memory)"

    def memory_plan(
        self, config: StageConfig, inputs: Mapping[str, Path], executor: ExecutorConfig
    ) -> MemoryPlan:
        """Chunks of the scan (~100 B a point: records, keys, moments); the yaw histogram and
        per-cell results it holds are small."""
        assert isinstance(config, AlignAxesConfig)
        return plan_memory(
            self.type_name,
            budget=executor.max_memory,
            chunk_points=config.chunk_points,
            max_in_flight=executor.max_in_flight,
            bytes_per_point=100,
        )

    def run(self, ctx: StageContext) -> StageResult:
        """Analyse, check the confidence, write the rotated cloud and yaw.json / the plot."""
        cfg = ctx.config
        assert isinstance(cfg, AlignAxesConfig)
        memory = self.memory_plan(cfg, ctx.inputs, ctx.executor)
        src = ctx.inputs["lidar"]
        ext = src.suffix.lower() if cfg.output_format == "same" else f".{cfg.output_format}"
        dst = ctx.out_dir / f"aligned{ext}"
        params = YawParams(
            voxel_size_m=cfg.voxel_size_m,
            cell_voxels=cfg.cell_voxels,
            min_cell_points=cfg.min_cell_points,
            max_flatness=cfg.max_flatness,
            wall_max_tilt_deg=cfg.wall_max_tilt_deg,
            bin_deg=cfg.bin_deg,
            sample_step=cfg.sample_step,
        )
        with make_executor(executor_for(ctx.executor, memory)) as executor:
            out = align_axes(
                src,
                dst,
                ctx.out_dir,
                executor,
                params=params,
                chunk_points=memory.chunk_points,
                min_confidence=cfg.min_confidence,
                min_wall_cells=cfg.min_wall_cells,
                pivot=cfg.pivot,
            )
        est = out.estimate
        t = est.timings_s
        return StageResult(
            artefacts={"lidar": dst, "yaw": out.yaw_json, "yaw_histogram": out.histogram_png},
            transforms={"T_aligned_lidar": out.T_aligned_input},
            metrics={
                "yaw_deg": est.yaw_deg,
                "rotation_deg": est.rotation_deg,
                "confidence": est.peak.confidence,
                "second_peak_deg": None
                if math.isnan(est.peak.second_angle_deg)
                else est.peak.second_angle_deg,
                "points": est.points,
                "analysis_points_per_s": est.points / t["analysis_wall"],
                "memory": memory.to_dict(),
            },
        )
