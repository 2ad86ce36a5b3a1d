"""The accuracy report's content, gathered from a run directory.

It leads with the answers: a summary (inputs, outputs, CRS, time), a quality check with pass /
warn / fail per stage, and a picture of the cloud, then the interactive 3D view; accuracy
sections next (registration, object sizes, cloud-to-cloud distances); figures; and last,
collapsed, the details (times, memory, raw metrics, the resolved config). Rendering is in
:mod:`fusion.report.html` and :mod:`fusion.report.markdown`.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fusion.report import fmt
from fusion.report.accuracy import Table, accuracy_sections
from fusion.report.figures import (
    cloud_picture,
    cloud_views,
    cloud_views_by_source,
    cloud_views_by_value,
    histogram,
    histogram_counts,
)
from fusion.report.options import ReportOptions
from fusion.report.quality import StageCheck, quality_check, verdict
from fusion.report.run import RunView, load_run
from fusion.report.summary import summarise
from fusion.types import Cloud

log = logging.getLogger(__name__)

ARTEFACT_WORDS = {
    "yaw_histogram": "histogram of the wall directions",
    "residuals": "distances of the registered photo cloud to the LiDAR",
}


@dataclass
class Figure:
    """A titled PNG figure; ``id`` becomes the HTML element id when set."""

    title: str
    png: bytes
    id: str = ""


@dataclass
class Report:
    """The report's content in reading order (rendered to HTML and Markdown)."""

    title: str
    status: str = ""
    verdict: str = ""
    summary: list[list[str]] = field(default_factory=list)
    checks: list[StageCheck] = field(default_factory=list)
    picture: Figure | None = None
    view3d: str = ""
    accuracy: list[Table] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    details: list[Table] = field(default_factory=list)
    config_text: str = ""


@dataclass(frozen=True)
class Shown:
    """The cloud the report pictures: a subsample of ``total`` points of file ``name``, and
    optionally a reference its distances are measured to."""

    cloud: Cloud
    name: str
    total: int
    reference: Cloud | None = None


def collect(
    run_dir: Path,
    shown: Shown | None = None,
    options: ReportOptions | None = None,
    *,
    manifest: dict[str, Any] | None = None,
    writer: str | None = None,
) -> Report:
    """Build the report of ``run_dir`` (``manifest``: the pipeline's in-memory copy, else
    read from the run directory); ``writer`` is the report stage writing it (left out of
    the quality check, counted as finished).

    Raises:
        InputError: no readable manifest.
    """
    options = options or ReportOptions()
    run = load_run(run_dir, manifest)
    status = run.status_words(writer)
    checks = quality_check(run, options.quality, writer)
    summary = summarise(run, status)
    rep = Report(
        title=f"fusion report — {run.name}",
        status=status,
        verdict="fail" if run.failed else verdict(checks),
        summary=summary.rows,
        checks=checks,
        accuracy=accuracy_sections(run, summary.origin).tables,
    )
    if shown is not None and len(shown.cloud):
        _cloud_sections(rep, shown, summary.origin)
    _stage_figures(rep, run)
    rep.details = _details(run, writer)
    rep.config_text = json.dumps(run.manifest.get("config", {}), indent=2)
    return rep


def _stage_figures(rep: Report, run: RunView) -> None:
    for s in run.stages:
        for art, path in s.artefacts.items():
            if path.suffix.lower() == ".png" and path.is_file():
                words = ARTEFACT_WORDS.get(art, art.replace("_", " "))
                rep.figures.append(Figure(f"{words} (stage {s.name})", path.read_bytes()))
    for s in run.of_type("metrics"):
        c2c = (s.json("metrics") or {}).get("c2c")
        if not isinstance(c2c, dict):
            continue
        for d, label in (("to_reference", "to the reference"), ("from_reference", "from it")):
            h = (c2c.get(d) or {}).get("histogram")
            if h:
                png = histogram_counts(
                    h["edges"], h["counts"], f"distances {label}", "distance (m)"
                )
                rep.figures.append(
                    Figure(f"cloud-to-cloud distances {label} (stage {s.name})", png)
                )


def _cloud_sections(rep: Report, shown: Shown, origin: np.ndarray | None) -> None:
    from fusion.metrics import knn_distances
    from fusion.report.view3d import scatter3d_html

    sub = shown.cloud
    source = sub.attributes.get("source")
    distance = None
    if shown.reference is not None and len(shown.reference):
        from fusion.metrics.c2c import nearest_distances

        distance = nearest_distances(sub.xyz, shown.reference.xyz)
    where = "local coordinates"
    if origin is None:  # no LAS offset: views relative to the cloud's own corner
        origin = np.floor(sub.xyz.min(axis=0))
        where = f"axes relative to ({', '.join(f'{v:g}' for v in origin)}) m"
    xyz = sub.xyz - origin
    name = f"{shown.name} ({where})"
    of = f"{fmt.count(len(sub))} of {fmt.count(shown.total)} points"
    rep.picture = Figure(f"{shown.name}: {of}", cloud_picture(xyz, sub.rgb), id="picture")
    rep.figures.append(Figure(f"{name}: top and side views", cloud_views(xyz, sub.rgb, name)))
    if source is not None:
        png = cloud_views_by_source(xyz, np.asarray(source), name)
        rep.figures.append(Figure(f"{name}: coloured by source", png))
    if distance is not None:
        png = cloud_views_by_value(xyz, distance, name, "distance to the reference (m)")
        rep.figures.append(Figure(f"{name}: coloured by distance to the reference", png))
    if len(sub) > 11:
        mean_d, _, _ = knn_distances(xyz, 10)
        rep.figures.append(
            Figure(
                f"{name}: mean distance to the 10 nearest neighbours ({of})",
                histogram(mean_d, "kNN distances (k = 10)", "distance (m)"),
            )
        )
    rep.view3d = scatter3d_html(xyz, sub.rgb, title=f"{shown.name}: {of}")


def _flatten(d: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            rows.extend(_flatten(v, key + "."))
        else:
            rows.append((key, v))
    return rows


def _raw(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_raw(x) for x in v) + "]"
    return "–" if v is None else str(v)


def _details(run: RunView, writer: str | None) -> list[Table]:
    m = run.manifest
    out = [
        Table(
            "Stages: time and memory",
            ["stage", "type", "status", "wall time", "peak memory (MiB)"],
            [
                [
                    s.name,
                    s.type,
                    "writing this report" if s.name == writer else s.status,
                    fmt.seconds(s.wall_s),
                    "–" if s.peak_rss_mb is None else f"{s.peak_rss_mb:.0f}",
                ]
                for s in run.stages
            ],
            id="stage-times",
        ),
        Table(
            "Run",
            ["field", "value"],
            [
                ["run directory", str(run.run_dir)],
                ["fusion", str(m.get("fusion_version", "–"))],
                ["config file", _raw(m.get("config_file"))],
                ["command", " ".join(str(a) for a in m.get("command") or [])],
                ["platform", _raw((m.get("platform") or {}).get("system"))],
            ],
        ),
    ]
    for s in run.stages:
        if s.metrics:
            rows = [[k, _raw(v)] for k, v in _flatten(s.metrics)]
            out.append(Table(f"Raw metrics of stage {s.name}", ["metric", "value"], rows))
        for tname, t in s.transforms.items():
            rows = [[" ".join(f"{v: .9g}" for v in r)] for r in t.get("matrix", [])]
            out.append(Table(f"{tname} of stage {s.name} (4×4)", ["matrix"], rows))
    return out
