"""The ``report`` stage: a self-contained HTML report (and report.md) of the run so far."""

from __future__ import annotations

from typing import ClassVar

from fusion.config import StageConfig
from fusion.pipeline import Stage, StageContext, StageResult, register_stage
from fusion.report import ReportOptions, report_run


class ReportConfig(StageConfig, ReportOptions):
    """Options of the report: the points it draws and the quality check's thresholds."""

    type: str = "report"


@register_stage
class ReportStage(Stage):
    """Summary, quality check (pass / warn / fail per stage), picture, 3D view, accuracy
    tables, figures, and the details collapsed."""

    type_name = "report"
    Config = ReportConfig
    inputs: ClassVar[dict[str, bool]] = {"cloud": False, "reference": False}
    outputs = ("report", "report_md")
    summary = "self-contained HTML report (+ Markdown) of the run: quality check, tables, 3D view"

    def run(self, ctx: StageContext) -> StageResult:
        """Collect the run directory's manifest and artefacts into report.html / report.md."""
        cfg = ctx.config
        assert isinstance(cfg, ReportConfig)
        options = ReportOptions.model_validate(
            cfg.model_dump(include=set(ReportOptions.model_fields))
        )
        html_path, md_path = report_run(
            ctx.run_dir,
            ctx.out_dir,
            options=options,
            cloud=ctx.inputs.get("cloud"),
            reference=ctx.inputs.get("reference") if "cloud" in ctx.inputs else None,
            writer=ctx.name,
            seed=ctx.seed,
        )
        return StageResult(artefacts={"report": html_path, "report_md": md_path})
