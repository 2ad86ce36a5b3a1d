"""The ``dense`` stage: multi-view stereo on the SfM result → a dense coloured photo cloud."""

from __future__ import annotations

import shutil
from typing import ClassVar

from fusion.config import StageConfig
from fusion.dense.options import DenseOptions
from fusion.dense.run import run_dense
from fusion.pipeline import Stage, StageContext, StageResult, register_stage


class DenseConfig(StageConfig, DenseOptions):
    """Options of the dense stage (the defaults suit 24–100 photos of an object or a room)."""

    type: str = "dense"
    """The stage type: `dense`."""


@register_stage
class DenseStage(Stage):
    """Depth maps of every registered image, checked against each other and fused."""

    type_name = "dense"
    Config = DenseConfig
    inputs: ClassVar[dict[str, bool]] = {"sfm_model": True, "photos": False}
    outputs = ("photo_cloud", "cameras", "dense_summary", "depth_maps")
    summary = "multi-view stereo (CPU plane sweep, or pycolmap's CUDA PatchMatch): dense cloud"

    def run(self, ctx: StageContext) -> StageResult:
        """Reconstruct into ``<stage>/``; depth maps are cached in ``<run>/.<stage>.depth-cache``
        while the stage runs (a killed run resumes there) and moved into ``<stage>/depth_maps``
        when it has finished."""
        cfg = ctx.config
        assert isinstance(cfg, DenseConfig)
        opts = DenseOptions.model_validate(cfg.model_dump(include=set(DenseOptions.model_fields)))
        cache = ctx.run_dir / f".{ctx.name}.depth-cache"
        out = run_dense(
            ctx.inputs["sfm_model"],
            ctx.out_dir,
            opts,
            images_dir=ctx.inputs.get("photos"),
            executor=ctx.executor,
            cache_dir=cache,
            progress=ctx.progress,
        )
        depth_maps = ctx.out_dir / "depth_maps"
        shutil.move(str(cache), str(depth_maps))
        s = out.summary
        return StageResult(
            artefacts={
                "photo_cloud": out.cloud,
                "cameras": out.cameras,
                "dense_summary": out.summary_path,
                "depth_maps": depth_maps,
            },
            metrics={k: s[k] for k in ("path", "images", "points", "time_s", "timings_s")},
        )
