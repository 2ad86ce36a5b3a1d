"""The HTML accuracy report (self-contained) and its Markdown twin."""

from __future__ import annotations

from fusion.report.build import Report, collect, to_html, to_markdown, write_report

__all__ = ["Report", "collect", "to_html", "to_markdown", "write_report"]
