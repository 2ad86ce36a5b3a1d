"""A failed run still gets its report: what succeeded, plus a fail row quoting the error.

:func:`report_failed_run` is the pipeline's failure hook (``on_failure(run_dir, stage,
error)``), called once the manifest says the run failed.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)


def with_failure(manifest: dict[str, Any], stage: str, error: BaseException) -> dict[str, Any]:
    """A copy of ``manifest`` noting that ``stage`` failed with ``error`` (its message and
    class name kept apart, so that the report quotes the message as raised)."""
    return {
        **manifest,
        "status": "failed",
        "failure": {"stage": stage, "error": str(error), "error_type": type(error).__name__},
    }


def report_failed_run(run_dir: Path, stage: str, error: BaseException) -> None:
    """When the run's config has a report stage, write the failed run's report into that
    stage's folder.

    Writing the report must not hide the stage's error, so a failure to write it is logged,
    not raised; an interrupt (not an Exception) writes nothing.
    """
    if not isinstance(error, Exception):
        return
    from fusion.report.make import report_run, report_stage_name
    from fusion.report.run import load_run, read_manifest

    try:
        manifest = with_failure(read_manifest(run_dir), stage, error)
        if report_stage_name(load_run(run_dir, manifest)) is None:
            return
        html_path, _ = report_run(run_dir, manifest=manifest)
    except Exception as err:  # the stage's error is the one to raise
        log.warning("could not write the report of the failed run %s: %s", run_dir, err)
        return
    log.info("wrote the failed run's report %s", html_path)
