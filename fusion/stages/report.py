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


@register_stage
class ReportStage(Stage):
    """Tables of the run's stages, transforms and metrics, figures, and a 3D view."""

    type_name = "report"
    Config = ReportConfig
    inputs: ClassVar[dict[str, bool]] = {"cloud": False}
    outputs = ("report", "report_md")
    summary = "self-contained HTML report (+ Markdown) of the run: tables, plots, 3D view"

    def run(self, ctx: StageContext) -> StageResult:
        """Collect the run directory's manifest and artefacts into report.html / report.md."""
        cfg = ctx.config
        assert isinstance(cfg, ReportConfig)
        cloud = None
        name = ""
        total = None
        if "cloud" in ctx.inputs:
            cloud, total = read_subsample(ctx.inputs["cloud"], cfg.view_points, seed=ctx.seed)
            name = ctx.inputs["cloud"].name
        rep = collect(ctx.run_dir, cloud, name, total)
        html_path, md_path = write_report(rep, ctx.out_dir)
        return StageResult(artefacts={"report": html_path, "report_md": md_path})
