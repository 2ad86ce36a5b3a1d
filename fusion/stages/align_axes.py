"""The ``align_axes`` stage: rotate a LAS/LAZ scan onto its building's axes (chunked)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import ClassVar, Literal

from pydantic import ConfigDict, Field

from fusion.align import SideOutputs, YawParams, align_axes
from fusion.config import ExecutorConfig, StageConfig
from fusion.memory import MemoryPlan, executor_for, plan_for
from fusion.parallel import make_executor
from fusion.pipeline import Stage, StageContext, StageResult, register_stage


class AlignAxesConfig(StageConfig, YawParams):
    """Options of the axis alignment (the defaults suit terrestrial scans of buildings)."""

    model_config = ConfigDict(frozen=False)

    type: str = "align_axes"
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
    write_cloud: bool = True
    """Write the rotated cloud; false: only estimate the yaw (yaw.json and the plot)."""

    def yaw_params(self) -> YawParams:
        """The analysis parameters (the fields this model takes from :class:`YawParams`)."""
        return YawParams.model_validate(self.model_dump(include=set(YawParams.model_fields)))


@register_stage
class AlignAxesStage(Stage):
    """Finds the yaw of the building's walls and writes the scan rotated onto its axes."""

    type_name = "align_axes"
    Config = AlignAxesConfig
    inputs: ClassVar[dict[str, bool]] = {"lidar": True}
    outputs = ("lidar", "yaw", "yaw_histogram")
    optional_outputs = ("lidar",)
    summary = "rotate a LAS/LAZ scan onto the building's axes (chunked, bounded memory)"

    def memory_plan(
        self, config: StageConfig, inputs: Mapping[str, Path], executor: ExecutorConfig
    ) -> MemoryPlan:
        """Chunks of the scan (~100 B a point: records, keys, moments); the yaw histogram and
        per-cell results it holds are small."""
        assert isinstance(config, AlignAxesConfig)
        return plan_for(self.type_name, executor, config.chunk_points, 100)

    def run(self, ctx: StageContext) -> StageResult:
        """Analyse, check the confidence, write the rotated cloud and yaw.json / the plot."""
        cfg = ctx.config
        assert isinstance(cfg, AlignAxesConfig)
        memory = self.memory_plan(cfg, ctx.inputs, ctx.executor)
        src = ctx.inputs["lidar"]
        ext = src.suffix.lower() if cfg.output_format == "same" else f".{cfg.output_format}"
        dst = ctx.out_dir / f"aligned{ext}" if cfg.write_cloud else None
        with make_executor(executor_for(ctx.executor, memory)) as executor:
            out = align_axes(
                src,
                dst,
                executor,
                side=SideOutputs.in_folder(ctx.out_dir),
                params=cfg.yaw_params(),
                chunk_points=memory.chunk_points,
                min_confidence=cfg.min_confidence,
                min_wall_cells=cfg.min_wall_cells,
                pivot=cfg.pivot,
            )
        est = out.estimate
        t = est.timings_s
        return StageResult(
            artefacts={"yaw": out.yaw_json, "yaw_histogram": out.histogram_png}
            | ({} if dst is None else {"lidar": dst}),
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
