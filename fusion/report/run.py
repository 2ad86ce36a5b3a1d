"""A run directory as the report sees it: every configured stage, finished, failed or not run.

The manifest lists the stages that finished; the resolved config lists every stage in order.
A failed run's manifest holds ``error`` (``"ErrorType: message"``) and ``failed_stage``; the
failure hook's in-memory copy holds ``failure`` (the stage, the message and the error type
apart); an older manifest only holds ``error``, and the failed stage is then the first
configured one that did not finish.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fusion.errors import InputError

MANIFEST = "manifest.json"
CLOUD_SUFFIXES = (".las", ".laz", ".ply", ".pcd", ".e57")


@dataclass
class StageView:
    """One configured stage.

    Attributes:
        name: the stage's name in the config.
        type: its stage type.
        status: ``ran``, ``cached``, ``failed`` or ``not run``.
        wall_s: wall time in seconds (None when it did not finish).
        peak_rss_mb: peak memory in MiB (None when it did not finish).
        artefacts: artefact name → absolute path.
        inputs: input name → path it read.
        metrics: the stage's metrics in the manifest.
        transforms: transform name → Sim3 as a dict.
        error: the error message of a failed stage.
        error_type: the exception's class name of a failed stage.
    """

    name: str
    type: str
    status: str
    wall_s: float | None = None
    peak_rss_mb: float | None = None
    artefacts: dict[str, Path] = field(default_factory=dict)
    inputs: dict[str, str] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    transforms: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    error_type: str | None = None

    @property
    def finished(self) -> bool:
        """Whether the stage has a complete result."""
        return self.status in ("ran", "cached")

    def json(self, artefact: str) -> dict[str, Any] | None:
        """A JSON artefact's content, or None when it is absent or unreadable."""
        path = self.artefacts.get(artefact)
        if path is None or not path.is_file():
            return None
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        return data if isinstance(data, dict) else None


@dataclass
class RunView:
    """A run directory: its manifest and every configured stage in config order."""

    run_dir: Path
    manifest: dict[str, Any]
    stages: list[StageView]

    @property
    def name(self) -> str:
        """The run's name."""
        return str(self.manifest.get("config", {}).get("name") or self.run_dir.name)

    @property
    def failed(self) -> StageView | None:
        """The stage that failed, if one did."""
        return next((s for s in self.stages if s.status == "failed"), None)

    def of_type(self, *types: str) -> list[StageView]:
        """The finished stages of the given types, in order."""
        return [s for s in self.stages if s.type in types and s.finished]

    def status_words(self, writer: str | None = None) -> str:
        """The run's state in words: complete, failed at a stage, or incomplete. ``writer``
        (the report stage writing this report) counts as finished."""
        failed = self.failed
        if failed is not None:
            return f"failed at stage {failed.name} ({failed.error_type or 'error'})"
        missing = [s.name for s in self.stages if not s.finished and s.name != writer]
        if not missing:
            return "complete"
        return f"incomplete: {', '.join(missing)} did not run"

    def total_s(self) -> float:
        """The time of the run's results: the sum of its finished stages' wall times (a
        cached stage counts with the time it took when it ran)."""
        return float(sum(s.wall_s or 0.0 for s in self.stages))


def read_manifest(run_dir: Path) -> dict[str, Any]:
    """The run directory's manifest.

    Raises:
        InputError: no manifest, or one that is not a JSON object with a config.
    """
    path = run_dir / MANIFEST
    if not path.is_file():
        raise InputError(run_dir, "not a run directory", field=MANIFEST, expected="manifest.json")
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(path, f"unreadable manifest: {exc}", expected="a JSON object") from exc
    if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
        raise InputError(path, "no resolved config", field="config", expected="a JSON object")
    return data


def load_run(run_dir: Path, manifest: dict[str, Any] | None = None) -> RunView:
    """Read ``run_dir`` (or use ``manifest``, the pipeline's in-memory copy) into a RunView.

    Raises:
        InputError: see :func:`read_manifest`.
    """
    manifest = read_manifest(run_dir) if manifest is None else manifest
    records = {r["name"]: r for r in manifest.get("stages", []) if isinstance(r, dict)}
    configured = manifest["config"].get("stages") or {}
    failure = manifest.get("failure") if isinstance(manifest.get("failure"), dict) else None
    failed_name = failure["stage"] if failure else manifest.get("failed_stage")
    if failed_name is None and manifest.get("status") == "failed":
        failed_name = next((n for n in configured if n not in records), None)
    stages = []
    for name, cfg in configured.items():
        stype = str((cfg or {}).get("type", name))
        rec = records.get(name)
        if rec is not None:
            stages.append(_finished(run_dir, rec))
        elif name == failed_name:
            stages.append(_failed(name, stype, failure, manifest))
        else:
            stages.append(StageView(name, stype, "not run"))
        if rec is None:
            stages[-1].inputs = _file_inputs(cfg or {}, manifest.get("config_file"), configured)
    return RunView(run_dir=run_dir, manifest=manifest, stages=stages)


def _file_inputs(
    cfg: dict[str, Any], config_file: str | None, configured: dict[str, Any]
) -> dict[str, str]:
    """The inputs a stage's config binds to existing files (relative paths from the config
    file's folder), for a stage without a record."""
    base = Path(config_file).parent if config_file else Path.cwd()
    out = {}
    for name, ref in (cfg.get("inputs") or {}).items():
        if not isinstance(ref, str) or ref.split(".", 1)[0] in configured:
            continue  # unbound, or another stage's artefact
        path = Path(ref).expanduser()
        path = path if path.is_absolute() else base / path
        if path.exists():
            out[name] = str(path)
    return out


def _failed(
    name: str, stype: str, failure: dict[str, Any] | None, manifest: dict[str, Any]
) -> StageView:
    """A failed stage's view: the error as recorded by the failure hook, else the manifest's
    ``error`` (``"ErrorType: message"``)."""
    if failure is not None:
        error, etype = str(failure.get("error", "failed")), failure.get("error_type")
        return StageView(name, stype, "failed", error=error, error_type=etype)
    head, _, tail = str(manifest.get("error", "failed")).partition(": ")
    if not tail:  # no "ErrorType: " prefix
        return StageView(name, stype, "failed", error=head)
    return StageView(name, stype, "failed", error=tail, error_type=head)


def _finished(run_dir: Path, rec: dict[str, Any]) -> StageView:
    return StageView(
        name=rec["name"],
        type=rec.get("type", rec["name"]),
        status=rec.get("status", "ran"),
        wall_s=rec.get("wall_s"),
        peak_rss_mb=rec.get("peak_rss_mb"),
        artefacts={k: run_dir / rec["name"] / v for k, v in rec.get("artefacts", {}).items()},
        inputs=dict(rec.get("inputs", {})),
        metrics=dict(rec.get("metrics", {})),
        transforms=dict(rec.get("transforms", {})),
    )
