"""The HTML accuracy report (self-contained) and its Markdown twin."""

from __future__ import annotations

from fusion.report.build import Figure, Report, Shown, collect
from fusion.report.failure import report_failed_run
from fusion.report.html import to_html
from fusion.report.make import report_run, write_report
from fusion.report.markdown import to_markdown
from fusion.report.options import AtLeast, AtMost, QualityThresholds, ReportOptions

__all__ = [
    "AtLeast",
    "AtMost",
    "Figure",
    "QualityThresholds",
    "Report",
    "ReportOptions",
    "Shown",
    "collect",
    "report_failed_run",
    "report_run",
    "to_html",
    "to_markdown",
    "write_report",
]
