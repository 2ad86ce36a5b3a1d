"""The accuracy report: one self-contained HTML file (no external assets) and a Markdown twin.

It reads the run directory (``manifest.json``, the stages' artefacts) and, when given, a cloud
to show: top and side views, a kNN-distance histogram and an interactive 3D view (plotly, with
its script embedded).
"""

from __future__ import annotations

import html
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fusion.atomic import write_text_atomic
from fusion.report.figures import (
    cloud_views,
    cloud_views_by_source,
    cloud_views_by_value,
    histogram,
    png_data_uri,
)
from fusion.types import Cloud, Sim3

Table = tuple[list[str], list[list[str]]]


@dataclass
class Report:
    """Sections of the report as tables and figures (rendered to HTML and Markdown)."""

    title: str
    tables: list[tuple[str, Table]] = field(default_factory=list)
    figures: list[tuple[str, bytes]] = field(default_factory=list)
    view3d: str = ""


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if v is None:
        return "–"
    return str(v)


def _flatten(d: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            rows.extend(_flatten(v, key + "."))
        else:
            rows.append((key, v))
    return rows


def collect(
    run_dir: Path,
    cloud: Cloud | None,
    cloud_name: str,
    cloud_points: int | None = None,
    *,
    reference: Cloud | None = None,
) -> Report:
    """Build the report's content from a run directory and optionally a cloud to show (a
    subsample of a cloud of ``cloud_points`` points; views coloured by its ``source``
    attribute when it has one, and by distance to ``reference`` when given)."""
    manifest = json.loads((run_dir / "manifest.json").read_text())
    rep = Report(title=f"fusion report — {manifest['config'].get('name', run_dir.name)}")
    rep.tables.append(
        (
            "Run",
            (
                ["field", "value"],
                [
                    ["run directory", str(run_dir)],
                    ["status when the report was written", manifest.get("status", "?")],
                    ["started", manifest.get("started", "?")],
                    ["fusion", manifest.get("fusion_version", "?")],
                    ["config file", _fmt(manifest.get("config_file"))],
                ],
            ),
        )
    )
    rep.tables.append(
        (
            "Stages: time and memory",
            (
                ["stage", "type", "status", "wall time (s)", "peak memory (MiB)"],
                [
                    [
                        s["name"],
                        s["type"],
                        s["status"],
                        f"{s['wall_s']:.2f}",
                        f"{s['peak_rss_mb']:.0f}",
                    ]
                    for s in manifest.get("stages", [])
                ],
            ),
        )
    )
    transforms = manifest.get("transforms", {})
    if transforms:
        rows = []
        for name, t in transforms.items():
            T = Sim3.from_dict(t)
            rows.append(
                [
                    name,
                    f"{T.scale:.6g}",
                    f"{T.rotation_angle_deg():.4f}",
                    _fmt([round(x, 4) for x in T.t.tolist()]),
                ]
            )
        rep.tables.append(
            ("Transforms", (["transform", "scale", "rotation (°)", "translation"], rows))
        )
    for stage, metrics in manifest.get("metrics", {}).items():
        rows = [[k, _fmt(v)] for k, v in _flatten(metrics)]
        rep.tables.append((f"Metrics: {stage}", (["metric", "value"], rows)))
    for s in manifest.get("stages", []):
        for art, rel in s["artefacts"].items():
            path = run_dir / s["name"] / rel
            if path.suffix.lower() == ".png" and path.is_file():
                rep.figures.append((f"{s['name']}: {art}", path.read_bytes()))
            if art == "metrics" and path.suffix == ".json":
                _metrics_tables(rep, s["name"], json.loads(path.read_text()))
    config_text = json.dumps(manifest.get("config", {}), indent=2)
    rep.tables.append(("Resolved config", (["config"], [[config_text]])))
    if cloud is not None and len(cloud):
        _cloud_sections(rep, cloud, cloud_name, cloud_points or len(cloud), reference)
    return rep


def _metrics_tables(rep: Report, stage: str, m: dict[str, Any]) -> None:
    for obj in m.get("objects", []):
        rows = [
            [
                dim,
                f"{r['measured']:.4f}",
                f"{r['true']:.4f}",
                f"{r['abs_diff'] * 100:+.2f}",
                f"{r['pct_diff']:+.2f}",
            ]
            for dim, r in zip(("length", "width", "height"), obj["sizes"], strict=True)
        ]
        how = f", {obj['segmented']}" if "segmented" in obj else ""
        rep.tables.append(
            (
                f"{stage}: size of {obj['name']} ({obj['points']} points{how})",
                (["dimension", "measured (m)", "true (m)", "diff (cm)", "diff (%)"], rows),
            )
        )
    if "registration" in m:
        r = m["registration"]
        rep.tables.append(
            (
                f"{stage}: registration against the truth ({r['frame']} frame)",
                (
                    [
                        "rotation error (°)",
                        "translation error",
                        "of the object size (%)",
                        "scale error (%)",
                        "scale (estimated / true)",
                    ],
                    [
                        [
                            f"{r['rotation_deg']:.4f}",
                            f"{r['translation']:.4g}",
                            f"{100 * r['translation_rel']:.3f}",
                            f"{100 * r['scale_rel']:.4f}",
                            f"{r['scale_est']:.6g} / {r['scale_true']:.6g}",
                        ]
                    ],
                ),
            )
        )
    if "c2c" in m:
        c = m["c2c"]
        rows = [
            [d, *(f"{c[d][k]:.5g}" for k in ("mean", "median", "rms", "p95", "max"))]
            for d in ("to_reference", "from_reference")
        ]
        from fusion.report.figures import histogram_counts

        for d, label in (("to_reference", "to the reference"), ("from_reference", "from it")):
            h = c[d].get("histogram")
            if h:
                rep.figures.append(
                    (
                        f"{stage}: cloud-to-cloud distances {label}",
                        histogram_counts(h["edges"], h["counts"], f"distances {label}", "distance"),
                    )
                )
        rep.tables.append(
            (
                f"{stage}: cloud-to-cloud distances (τ = {c['tau']:.4g}: precision "
                f"{c['precision']:.3f}, recall {c['recall']:.3f}, F {c['fscore']:.3f})",
                (["direction", "mean", "median", "RMS", "95th pct", "max"], rows),
            )
        )


def _cloud_sections(
    rep: Report,
    cloud: Cloud,
    name: str,
    total: int,
    reference: Cloud | None = None,
    max_view: int = 40_000,
) -> None:
    from fusion.metrics import knn_distances
    from fusion.report.view3d import scatter3d_html

    rng = np.random.default_rng(0)
    idx = np.sort(rng.choice(len(cloud), min(len(cloud), max_view), replace=False))
    sub = cloud.select(idx)
    # Views in local coordinates: georeferenced offsets of 10^6 m make unreadable axes.
    origin = np.floor(sub.xyz.min(axis=0))
    source = sub.attributes.get("source")
    distance = None
    if reference is not None and len(reference):
        from fusion.metrics.c2c import nearest_distances

        distance = nearest_distances(sub.xyz, reference.xyz)
    sub = Cloud(xyz=sub.xyz - origin, rgb=sub.rgb)
    name = f"{name} (axes relative to {origin.tolist()})"
    rep.figures.append((f"{name}: top and side views", cloud_views(sub.xyz, sub.rgb, name)))
    if source is not None:
        rep.figures.append(
            (
                f"{name}: coloured by source",
                cloud_views_by_source(sub.xyz, np.asarray(source), name),
            )
        )
    if distance is not None:
        rep.figures.append(
            (
                f"{name}: coloured by distance to the reference",
                cloud_views_by_value(sub.xyz, distance, name, "distance to the reference"),
            )
        )
    if len(sub) > 11:
        mean_d, _, _ = knn_distances(sub.xyz, 10)
        rep.figures.append(
            (
                f"{name}: mean distance to the 10 nearest neighbours (subsample "
                f"of {len(sub):,} points)",
                histogram(mean_d, "kNN distances (k = 10)", "distance"),
            )
        )
    rep.view3d = scatter3d_html(sub.xyz, sub.rgb, title=f"{name}: {len(sub):,} of {total:,} points")


_CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;max-width:1200px;
color:#222}h1{font-size:1.6em}h2{font-size:1.15em;margin-top:1.6em;border-bottom:1px solid #ddd}
table{border-collapse:collapse;margin:.5em 0;font-size:.92em}td,th{border:1px solid #ccc;
padding:.25em .6em;text-align:left;vertical-align:top}th{background:#f3f3f3}
pre{margin:0;font-size:.85em;white-space:pre-wrap}img{max-width:100%;border:1px solid #eee}
"""


def to_html(rep: Report) -> str:
    """The report as one self-contained HTML page."""
    out = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(rep.title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(rep.title)}</h1>",
    ]
    config = [t for t in rep.tables if t[1][0] == ["config"]]
    for title, (header, rows) in [t for t in rep.tables if t not in config]:
        out.append(f"<h2>{html.escape(title)}</h2><table><tr>")
        out.extend(f"<th>{html.escape(h)}</th>" for h in header)
        out.append("</tr>")
        for row in rows:
            cells = "".join(
                f"<td><pre>{html.escape(c)}</pre></td>"
                if "\n" in c
                else f"<td>{html.escape(c)}</td>"
                for c in row
            )
            out.append(f"<tr>{cells}</tr>")
        out.append("</table>")
    for title, png in rep.figures:
        out.append(
            f"<h2>{html.escape(title)}</h2><img alt='{html.escape(title)}' "
            f"src='{png_data_uri(png)}'>"
        )
    if rep.view3d:
        out.append("<h2>3D view (drag to rotate, scroll to zoom)</h2>" + rep.view3d)
    for title, (_, rows) in config:
        out.append(
            f"<h2>{html.escape(title)}</h2><details><summary>show</summary><pre>"
            f"{html.escape(rows[0][0])}</pre></details>"
        )
    out.append("</body></html>")
    return "\n".join(out)


def to_markdown(rep: Report) -> str:
    """The report's tables as Markdown (for pasting into papers)."""
    out = [f"# {rep.title}", ""]
    for title, (header, rows) in rep.tables:
        if header == ["config"]:
            out += [f"## {title}", "", "```json", rows[0][0], "```", ""]
            continue
        out += [f"## {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        out += ["| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" for row in rows]
        out.append("")
    return "\n".join(out)


def write_report(rep: Report, out_dir: Path) -> tuple[Path, Path]:
    """Write report.html and report.md (atomically) into ``out_dir``."""
    html_path = write_text_atomic(out_dir / "report.html", to_html(rep))
    md_path = write_text_atomic(out_dir / "report.md", to_markdown(rep))
    return html_path, md_path
