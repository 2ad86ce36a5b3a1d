"""The ``sfm`` stage: Structure-from-Motion (pycolmap) → cameras and a sparse coloured cloud."""

from __future__ import annotations

from typing import ClassVar

from fusion.config import StageConfig
from fusion.pipeline import Stage, StageContext, StageResult, register_stage
from fusion.sfm.options import SfmOptions
from fusion.sfm.reconstruct import reconstruct


class SfmConfig(StageConfig, SfmOptions):
    """Options of the SfM stage (the defaults suit phone photos and handheld video)."""

    type: str = "sfm"
    """The stage type: `sfm`."""


@register_stage
class SfmStage(Stage):
    """Reconstructs cameras and a sparse coloured cloud from photos or video frames."""

    type_name = "sfm"
    Config = SfmConfig
    inputs: ClassVar[dict[str, bool]] = {"photos": True, "lidar": False}
    outputs = ("photo_cloud", "cameras", "sfm_model", "sfm_summary")
    summary = "Structure-from-Motion (pycolmap): cameras and a sparse coloured photo cloud"

    def run(self, ctx: StageContext) -> StageResult:
        """Reconstruct into ``<stage>/``; GPS alignment goes into the LiDAR's CRS when a LAS/LAZ
        `lidar` input is bound and `target_crs` is unset."""
        cfg = ctx.config
        assert isinstance(cfg, SfmConfig)
        opts = SfmOptions.model_validate(cfg.model_dump(include=set(SfmOptions.model_fields)))
        lidar = ctx.inputs.get("lidar")
        if (
            opts.target_crs is None
            and lidar is not None
            and lidar.suffix.lower() in (".las", ".laz")
        ):
            opts = opts.model_copy(update={"target_crs": str(lidar)})
        out = reconstruct(
            ctx.inputs["photos"], ctx.out_dir / "sfm", opts, seed=ctx.seed, progress=ctx.progress
        )
        s = out.summary
        return StageResult(
            artefacts={
                "photo_cloud": out.photo_cloud,
                "cameras": out.cameras,
                "sfm_model": out.model_dir,
                "sfm_summary": out.summary_path,
            },
            metrics={
                k: s[k]
                for k in (
                    "images_given",
                    "images_registered",
                    "points",
                    "mean_reprojection_error_px",
                    "mean_track_length",
                    "timings_s",
                )
            },
        )
