"""The ``report`` stage: a self-contained HTML report (and report.md) of the run so far."""

from __future__ import annotations

from typing import ClassVar

from pydantic import Field

from fusion.config import StageConfig
from fusion.metrics.sample import read_subsample
from fusion.pipeline import Stage, StageContext, StageResult, register_stage
from fusion.report import collect, write_report


class ReportConfig(StageConfig):
    """Options of the report."""

    type: str = "report"
    view_points: int = Field(default=40_000, gt=0)
    """Points of the shown cloud drawn in the views and the interactive 3D view."""
    reference_points: int = Field(default=500_000, gt=0)
    """Points of the reference (subsample) the shown cloud's distances are measured to."""


@register_stage
class ReportStage(Stage):
    """Tables of the run's stages, transforms and metrics, figures, and a 3D view."""

    type_name = "report"
    Config = ReportConfig
    inputs: ClassVar[dict[str, bool]] = {"cloud": False, "reference": False}
    outputs = ("report", "report_md")
    summary = "self-contained HTML report (+ Markdown) of the run: tables, plots, 3D view"

    def run(self, ctx: StageContext) -> StageResult:
        """Collect the run directory's manifest and artefacts into report.html / report.md."""
        cfg = ctx.config
        assert isinstance(cfg, ReportConfig)
        cloud = None
        name = ""
        total = None
        reference = None
        if "cloud" in ctx.inputs:
            cloud, total = read_subsample(
                ctx.inputs["cloud"], cfg.view_points, seed=ctx.seed, keep_attributes=("source",)
            )
            name = ctx.inputs["cloud"].name
            if "reference" in ctx.inputs:
                reference, _ = read_subsample(
                    ctx.inputs["reference"], cfg.reference_points, seed=ctx.seed + 1
                )
        rep = collect(ctx.run_dir, cloud, name, total, reference=reference)
        html_path, md_path = write_report(rep, ctx.out_dir)
        return StageResult(artefacts={"report": html_path, "report_md": md_path})
