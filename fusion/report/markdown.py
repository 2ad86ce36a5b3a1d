"""The report as Markdown (report.md): the summary and the quality check first, as in the
HTML, then the accuracy tables and the details (for pasting into papers and tickets)."""

from __future__ import annotations

from fusion.report.accuracy import Table
from fusion.report.build import Report


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", "<br>")


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(_cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return out + [""]


def _section(t: Table) -> list[str]:
    out = [f"## {t.title}", "", *_md_table(t.header, t.rows)]
    return out + ([t.note, ""] if t.note else [])


def to_markdown(rep: Report) -> str:
    """The report's summary, quality check and tables as Markdown."""
    out = [f"# {rep.title}", ""]
    if rep.verdict:
        out += [f"**{rep.verdict.upper()}** — {rep.status}", ""]
    if rep.summary:
        out += ["## Summary", "", *_md_table(["", ""], rep.summary)]
    if rep.checks:
        rows = [
            [r.stage, r.status, c.label, c.figure, c.threshold, c.status]
            for r in rep.checks
            for c in r.checks
        ]
        header = ["stage", "stage status", "judged on", "figure", "threshold", "status"]
        out += ["## Quality check", "", *_md_table(header, rows)]
    for t in rep.accuracy:
        out += _section(t)
    out += ["## Details", ""]
    for t in rep.details:
        out += _section(t)
    if rep.config_text:
        out += ["## Resolved config", "", "```json", rep.config_text, "```", ""]
    return "\n".join(out)
