"""Experiments: scenes × variants × repetitions of a base run config, resumable, aggregated.

An experiments file (YAML)::

    name: objects
    base: base.yaml              # a run config, relative to this file
    out: runs/experiments/objects
    repetitions: 3
    seed: 100                    # repetition r runs with seed 100 + r
    parallel: 1                  # runs at once (each run has its own executor)
    scenes:                      # name → overrides (key path → value) of the base config
      bench_2m: {stages.scene.scene.target_object: bench}
    variants:
      default: {}
      small_cells: {stages.align.cell_voxels: 16}

Each run goes to ``out/<scene>/<variant>/rep<r>/``; a run whose manifest says ``complete`` is
skipped, so an interrupted experiment resumes where it stopped.
"""

from __future__ import annotations

import json
import logging
import math
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import Field, ValidationError

from fusion.atomic import write_text_atomic
from fusion.config import StrictModel, apply_override, load_yaml, validation_to_config_error
from fusion.errors import ConfigError
from fusion.pipeline import plan_run

log = logging.getLogger(__name__)


class ExperimentsConfig(StrictModel):
    """A set of runs: scenes × variants × repetitions of a base config."""

    name: str = Field(default="experiment", pattern=r"^[A-Za-z0-9_.-]+$")
    """Name of the experiment."""
    base: str
    """The base run config (YAML), relative to the experiments file."""
    out: str = "runs/experiments"
    """Folder of the runs (relative to the current directory unless absolute)."""
    repetitions: int = Field(default=3, gt=0)
    """Repetitions of every scene × variant (seed + r)."""
    seed: int = 0
    """Seed of the first repetition."""
    parallel: int = Field(default=1, gt=0)
    """Runs executed at the same time."""
    scenes: dict[str, dict[str, Any]] = Field(min_length=1)
    """Scene name → overrides (key path → value) applied to the base config."""
    variants: dict[str, dict[str, Any]] = Field(default_factory=lambda: _default_variants())
    """Variant name → overrides applied after the scene's."""


def _default_variants() -> dict[str, dict[str, Any]]:
    return {"default": {}}


@dataclass(frozen=True)
class RunSpec:
    """One run of an experiment."""

    scene: str
    variant: str
    repetition: int
    seed: int
    config: dict[str, Any]
    run_dir: Path


def load_experiments(path: str | Path) -> tuple[ExperimentsConfig, list[RunSpec]]:
    """Read an experiments file and expand it into validated runs.

    Raises:
        ConfigError: a bad experiments file, base config or override (named with its key).
    """
    p = Path(path)
    data = load_yaml(p)
    try:
        exp = ExperimentsConfig.model_validate(data)
    except ValidationError as exc:
        raise validation_to_config_error(exc, ExperimentsConfig, file=p) from None
    base_path = (p.parent / exp.base).resolve()
    base = load_yaml(base_path)
    out = Path(exp.out)
    runs = []
    for scene, scene_over in exp.scenes.items():
        for variant, var_over in exp.variants.items():
            for r in range(exp.repetitions):
                cfg = json.loads(json.dumps(base))
                for key, value in {**scene_over, **var_over}.items():
                    apply_override(cfg, f"{key}={json.dumps(value)}")
                cfg["seed"] = exp.seed + r
                cfg["name"] = f"{exp.name}-{scene}-{variant}-{r}"
                plan_run(cfg, source=base_path)  # validate every run before any starts
                runs.append(
                    RunSpec(scene, variant, r, exp.seed + r, cfg, out / scene / variant / f"rep{r}")
                )
    return exp, runs


def is_complete(run_dir: Path) -> bool:
    """Whether the run directory holds a complete run."""
    manifest = run_dir / "manifest.json"
    try:
        return bool(json.loads(manifest.read_text()).get("status") == "complete")
    except (OSError, ValueError):
        return False


def run_one(spec: RunSpec, base_dir: Path) -> tuple[RunSpec, int, str]:
    """Run one configuration in a fresh ``fusion run`` process; returns its exit code."""
    spec.run_dir.mkdir(parents=True, exist_ok=True)
    cfg_path = spec.run_dir / "experiment_config.yaml"
    write_text_atomic(cfg_path, yaml.safe_dump(spec.config, sort_keys=False))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "fusion.cli",
            "-q",
            "run",
            str(cfg_path.resolve()),
            "--out",
            str(spec.run_dir.resolve()),
        ],
        capture_output=True,
        text=True,
        cwd=base_dir,
        check=False,
    )
    return spec, proc.returncode, proc.stderr.strip().splitlines()[-1] if proc.stderr else ""


def run_experiments(path: str | Path) -> dict[str, int]:
    """Run every not yet complete run of an experiments file; returns counts by outcome."""
    exp, runs = load_experiments(path)
    todo = [r for r in runs if not is_complete(r.run_dir)]
    counts = {"total": len(runs), "skipped": len(runs) - len(todo), "ran": 0, "failed": 0}
    log.info("%s: %d runs, %d already complete", exp.name, len(runs), counts["skipped"])
    base_dir = Path(path).resolve().parent
    with ThreadPoolExecutor(max_workers=exp.parallel) as pool:
        for spec, code, last in pool.map(lambda s: run_one(s, base_dir), todo):
            if code == 0:
                counts["ran"] += 1
                log.info("done: %s / %s / rep%d", spec.scene, spec.variant, spec.repetition)
            else:
                counts["failed"] += 1
                log.warning(
                    "failed (exit %d): %s / %s / rep%d: %s",
                    code,
                    spec.scene,
                    spec.variant,
                    spec.repetition,
                    last,
                )
    return counts


# --------------------------------------------------------------------------- aggregation


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, float]:
    out: dict[str, float] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            out[key] = float(v)
    return out


def collect_runs(out: Path) -> list[dict[str, Any]]:
    """One row per complete run under ``out``: scene, variant, repetition and every numeric
    metric and per-stage time of its manifest."""
    rows = []
    for manifest in sorted(out.glob("*/*/rep*/manifest.json")):
        data = json.loads(manifest.read_text())
        if data.get("status") != "complete":
            continue
        rep_dir = manifest.parent
        values = _flatten(data.get("metrics", {}))
        for s in data.get("stages", []):
            values[f"{s['name']}.wall_s"] = float(s["wall_s"])
            values[f"{s['name']}.peak_rss_mb"] = float(s["peak_rss_mb"])
        rows.append(
            {
                "scene": rep_dir.parent.parent.name,
                "variant": rep_dir.parent.name,
                "repetition": rep_dir.name,
                "values": values,
            }
        )
    return rows


def aggregate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean, std and count of every value per (scene, variant)."""
    import numpy as np

    groups: dict[tuple[str, str], list[dict[str, float]]] = {}
    for r in rows:
        groups.setdefault((r["scene"], r["variant"]), []).append(r["values"])
    table = []
    for (scene, variant), values in sorted(groups.items()):
        keys = sorted({k for v in values for k in v})
        stats = {}
        for k in keys:
            xs = np.array([v[k] for v in values if k in v])
            stats[k] = {
                "mean": float(xs.mean()),
                "std": float(xs.std(ddof=1)) if len(xs) > 1 else 0.0,
                "n": len(xs),
            }
        table.append({"scene": scene, "variant": variant, "runs": len(values), "stats": stats})
    return table


def load_or_fail(path: str | Path) -> Path:
    """The ``out`` folder of an experiments file (for aggregation)."""
    exp, _ = load_experiments(path)
    out = Path(exp.out)
    if not out.is_dir():
        raise ConfigError(f"no runs yet in {out}", file=path)
    return out
