"""The ``frames`` stage: pick sharp, well-spaced frames of a video for SfM."""

from __future__ import annotations

from typing import ClassVar

from fusion.config import StageConfig
from fusion.pipeline import Stage, StageContext, StageResult, register_stage
from fusion.sfm.frames import extract_frames
from fusion.sfm.options import FramesOptions


class FramesConfig(StageConfig, FramesOptions):
    """Options of the frame picking (the defaults suit 30 fps handheld video)."""

    type: str = "frames"
    """The stage type: `frames`."""


@register_stage
class FramesStage(Stage):
    """Decodes a video and writes its sharpest, well-spaced frames as JPEGs."""

    type_name = "frames"
    Config = FramesConfig
    inputs: ClassVar[dict[str, bool]] = {"video": True}
    outputs = ("photos",)
    summary = "pick sharp, well-spaced frames of a video (JPEGs for the sfm stage)"

    def run(self, ctx: StageContext) -> StageResult:
        """Write the frames into ``<stage>/photos/`` and their metadata beside that folder."""
        cfg = ctx.config
        assert isinstance(cfg, FramesConfig)
        opts = FramesOptions.model_validate(cfg.model_dump(include=set(FramesOptions.model_fields)))
        out = extract_frames(
            ctx.inputs["video"], ctx.out_dir / "photos", opts, progress=ctx.progress
        )
        return StageResult(
            artefacts={"photos": out.out_dir},
            metrics={
                "frames_written": len(out.frames),
                "windows": out.summary["windows"],
                "fps": out.summary["fps"],
            },
        )
