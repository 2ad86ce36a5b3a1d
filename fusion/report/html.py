"""The report as one self-contained HTML page (no external assets), with a print stylesheet.

The first screen holds the verdict, the quality-check table (``#quality-check``), the summary
(``#summary``) and the picture of the cloud (``#picture``); the interactive 3D view follows
(replaced by the picture when printed); the details are collapsed at the end.
"""

from __future__ import annotations

import html

from fusion.report.accuracy import Table
from fusion.report.build import Figure, Report
from fusion.report.figures import png_data_uri
from fusion.report.quality import StageCheck

_CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;margin:.8em auto;max-width:1360px;
padding:0 .8em;color:#222}h1{font-size:1.45em;margin:.2em 0 .3em}
h2{font-size:1.1em;margin:1.2em 0 .4em;border-bottom:1px solid #ddd}
.first h2{margin-top:.2em}
table{border-collapse:collapse;margin:.4em 0;font-size:.9em}td,th{border:1px solid #ccc;
padding:.2em .5em;text-align:left;vertical-align:top}th{background:#f3f3f3}
pre{margin:0;font-size:.85em;white-space:pre-wrap}img{max-width:100%;border:1px solid #eee}
.first{display:grid;grid-template-columns:minmax(0,1.45fr) minmax(0,1fr);gap:1.2em}
#quality-check{font-size:.82em;width:100%}#quality-check td{padding:.12em .4em}
#quality-check tbody.stage{border-top:2px solid #bbb}
.kv{font-size:.82em;width:100%}.kv th{width:8.5em}.kv td{white-space:pre-line}
.badge{display:inline-block;padding:.05em .5em;border-radius:.3em;font-weight:600;
font-size:.85em;text-transform:uppercase;white-space:nowrap}
.s-pass{background:#dafbe1;color:#116329}.s-warn{background:#fff1b8;color:#7a5200}
.s-fail{background:#ffdcd7;color:#a40e26}.s-not-run{background:#eee;color:#555}
.line{display:flex;gap:.4em;align-items:baseline}.dot{flex:none;width:.6em;height:.6em;
border-radius:50%;display:inline-block}.dot.s-pass{background:#2da44e}
.dot.s-warn{background:#d4a72c}.dot.s-fail{background:#cf222e}.dot.s-not-run{background:#aaa}
.dot.s-info{background:#8aa4c8}
.verdict{font-size:.95em;margin:0 0 .4em}figure{margin:.3em 0}figcaption{font-size:.8em;
color:#555}.note{font-size:.85em;color:#444;margin:.1em 0 .6em}.print-only{display:none}
details{margin-top:1.5em}details>summary{font-size:1.1em;font-weight:600;cursor:pointer}
@media print{
body{max-width:none;margin:0;font-size:10pt}.first{display:block}
.screen-only{display:none!important}.print-only{display:block!important}
table,tr,td,th,figure,img,.keep{break-inside:avoid;page-break-inside:avoid}
thead{display:table-header-group}h2{break-after:avoid;page-break-after:avoid}
.s-pass,.s-warn,.s-fail,.dot{-webkit-print-color-adjust:exact;print-color-adjust:exact}}
"""

_PRINT_JS = (
    "<script>window.addEventListener('beforeprint',function(){"
    "document.querySelectorAll('details').forEach(function(d){d.open=true;});});</script>"
)


def _e(text: str) -> str:
    return html.escape(text, quote=True)


def _cls(status: str) -> str:
    return "s-" + status.replace(" ", "-")


def _table(t: Table) -> str:
    ident = f" id='{_e(t.id)}'" if t.id else ""
    out = [f"<div class='keep'><h2>{_e(t.title)}</h2><table{ident}><thead><tr>"]
    out.extend(f"<th>{_e(h)}</th>" for h in t.header)
    out.append("</tr></thead><tbody>")
    for row in t.rows:
        cells = "".join(
            f"<td><pre>{_e(c)}</pre></td>" if "\n" in c else f"<td>{_e(c)}</td>" for c in row
        )
        out.append(f"<tr>{cells}</tr>")
    out.append("</tbody></table>")
    if t.note:
        out.append(f"<p class='note'>{_e(t.note)}</p>")
    out.append("</div>")
    return "".join(out)


def _figure(f: Figure, extra_class: str = "") -> str:
    ident = f" id='{_e(f.id)}'" if f.id else ""
    cls = f" class='{extra_class}'" if extra_class else ""
    return (
        f"<figure{cls}><img{ident} alt='{_e(f.title)}' src='{png_data_uri(f.png)}'>"
        f"<figcaption>{_e(f.title)}</figcaption></figure>"
    )


def _stage_group(r: StageCheck) -> str:
    """One stage's rows: its name and status spanning one row per judged figure."""
    kind = f"<br><small>{_e(r.type)}</small>" if r.type != r.stage else ""
    span = max(len(r.checks), 1)
    head = (
        f"<td rowspan='{span}'>{_e(r.stage)}{kind}</td><td rowspan='{span}'>"
        f"<span class='badge {_cls(r.status)}'>{_e(r.status)}</span></td>"
    )
    rows = []
    for i, c in enumerate(r.checks):
        dot = f"<span class='dot {_cls(c.status)}' title='{_e(c.status)}'></span>"
        rows.append(
            f"<tr>{head if i == 0 else ''}<td><div class='line'>{dot}<span>{_e(c.label)}"
            f"</span></div></td><td>{_e(c.figure)}</td><td>{_e(c.threshold)}</td></tr>"
        )
    return (
        f"<tbody class='stage' data-stage='{_e(r.stage)}' data-status='{_e(r.status)}'>"
        + "".join(rows)
        + "</tbody>"
    )


def quality_table(rows: list[StageCheck]) -> str:
    """The quality-check table: one row group (``tbody``) per stage, one row per judged
    figure, so that each figure stands beside its threshold."""
    head = (
        "<table id='quality-check'><thead><tr><th>stage</th><th>status</th><th>judged on</th>"
        "<th>figure</th><th>threshold</th></tr></thead>"
    )
    return head + "".join(_stage_group(r) for r in rows) + "</table>"


def _first_screen(rep: Report) -> str:
    summary = "".join(f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in rep.summary)
    picture = _figure(rep.picture) if rep.picture else "<p>No cloud to show.</p>"
    return (
        "<div class='first'><section id='quality'><h2>Quality check</h2>"
        f"{quality_table(rep.checks)}</section><aside><section><h2>Summary</h2>"
        f"<table class='kv' id='summary'>{summary}</table></section>"
        f"<section><h2>Picture</h2>{picture}</section></aside></div>"
    )


def to_html(rep: Report) -> str:
    """The report as one self-contained HTML page."""
    verdict = (
        f"<p class='verdict'><span class='badge {_cls(rep.verdict)}'>{_e(rep.verdict)}</span> "
        f"{_e(rep.status)}</p>"
        if rep.verdict
        else ""
    )
    out = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{_e(rep.title)}</title><style>{_CSS}</style>{_PRINT_JS}</head><body>",
        f"<h1>{_e(rep.title)}</h1>{verdict}",
        _first_screen(rep) if rep.checks or rep.summary or rep.picture else "",
    ]
    if rep.view3d:
        out.append(
            "<section id='view3d-section' class='screen-only'><h2>3D view (drag to rotate, "
            f"scroll to zoom)</h2>{rep.view3d}</section>"
        )
        if rep.picture:
            out.append(f"<div class='print-only'><h2>3D view</h2>{_figure(rep.picture)}</div>")
    if rep.accuracy:
        out.append("<section id='accuracy'>")
        out.extend(_table(t) for t in rep.accuracy)
        out.append("</section>")
    if rep.figures:
        out.append("<section id='figures'><h2>Figures</h2>")
        out.extend(_figure(f, "keep") for f in rep.figures)
        out.append("</section>")
    if rep.details or rep.config_text:
        out.append(
            "<details id='details'><summary>Details: times, memory, raw metrics and the "
            "resolved config</summary>"
        )
        out.extend(_table(t) for t in rep.details)
        if rep.config_text:
            out.append(f"<h2>Resolved config</h2><pre>{_e(rep.config_text)}</pre>")
        out.append("</details>")
    out.append("</body></html>")
    return "\n".join(out)
