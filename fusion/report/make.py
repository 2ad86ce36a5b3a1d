"""Writing a run's report: picking the cloud to show, reading it, rendering, writing
report.html and report.md atomically. Used by the report stage, ``fusion report RUN_DIR``
and the pipeline when a stage fails."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from fusion.atomic import write_text_atomic
from fusion.report.build import Report, Shown, collect
from fusion.report.options import ReportOptions
from fusion.report.run import RunView, load_run

log = logging.getLogger(__name__)

SHOWN_PREFERENCE = ("fused", "clipped", "registered", "lidar", "photo_cloud")
"""Artefacts to picture when none is named, best first (the last stage's wins a tie)."""


def write_report(rep: Report, out_dir: Path) -> tuple[Path, Path]:
    """Write report.html and report.md (atomically) into ``out_dir``."""
    from fusion.report.html import to_html
    from fusion.report.markdown import to_markdown

    out_dir.mkdir(parents=True, exist_ok=True)
    html_path = write_text_atomic(out_dir / "report.html", to_html(rep))
    md_path = write_text_atomic(out_dir / "report.md", to_markdown(rep))
    return html_path, md_path


def report_stage_name(run: RunView) -> str | None:
    """The name of the run's first report stage, if its config has one."""
    return next((s.name for s in run.stages if s.type == "report"), None)


def options_of(run: RunView, stage: str | None) -> ReportOptions:
    """The report options the run's config gave its report stage (defaults without one)."""
    cfg = (run.manifest["config"].get("stages") or {}).get(stage or "", {}) or {}
    known = {k: v for k, v in cfg.items() if k in ReportOptions.model_fields}
    return ReportOptions.model_validate(known)


def _bound(run: RunView, stage: str | None, name: str) -> Path | None:
    """The artefact the report stage's config binds ``name`` to, when it exists."""
    cfg = (run.manifest["config"].get("stages") or {}).get(stage or "", {}) or {}
    ref = (cfg.get("inputs") or {}).get(name)
    if not isinstance(ref, str):
        return None
    producer, _, art = ref.partition(".")
    for s in run.stages:
        if s.name == producer and s.finished and art in s.artefacts:
            return s.artefacts[art] if s.artefacts[art].exists() else None
    path = Path(ref)
    return path if path.is_file() else None


def pick_shown(run: RunView, stage: str | None) -> tuple[Path | None, Path | None]:
    """The cloud (and reference) the report shows: those bound to the report stage when
    they exist, else the best cloud artefact of the finished stages."""
    cloud = _bound(run, stage, "cloud")
    reference = _bound(run, stage, "reference")
    if cloud is not None:
        return cloud, reference
    for art in SHOWN_PREFERENCE:
        for s in reversed(run.stages):
            path = s.artefacts.get(art) if s.finished else None
            if path is not None and path.is_file():
                return path, None
    return None, None


def read_shown(
    cloud: Path | None, reference: Path | None, options: ReportOptions, seed: int = 0
) -> Shown | None:
    """Subsamples of the shown cloud and its reference."""
    from fusion.metrics.sample import read_subsample

    if cloud is None:
        return None
    sub, total = read_subsample(cloud, options.view_points, seed=seed, keep_attributes=("source",))
    ref = None
    if reference is not None:
        ref, _ = read_subsample(reference, options.reference_points, seed=seed + 1)
    return Shown(sub, cloud.name, total, ref)


def report_run(
    run_dir: Path,
    out_dir: Path | None = None,
    *,
    options: ReportOptions | None = None,
    cloud: Path | None = None,
    reference: Path | None = None,
    manifest: dict[str, Any] | None = None,
    writer: str | None = None,
    seed: int = 0,
) -> tuple[Path, Path]:
    """Write the report of ``run_dir`` into ``out_dir`` (default: the run's report stage's
    folder, else ``<run>/report``). Options and the shown cloud default to what the run's
    config gave its report stage.

    Raises:
        InputError: no readable manifest, or an unreadable cloud.
    """
    run = load_run(run_dir, manifest)
    stage = writer or report_stage_name(run)
    options = options or options_of(run, stage)
    if cloud is None:
        cloud, picked_reference = pick_shown(run, stage)
        reference = reference or picked_reference
    shown = read_shown(cloud, reference, options, seed)
    rep = collect(run_dir, shown, options, manifest=run.manifest, writer=writer)
    return write_report(rep, out_dir or run_dir / (stage or "report"))
