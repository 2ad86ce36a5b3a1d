"""The run manifest (``manifest.json``): resolved config, package versions, platform, per-stage
records, the transforms found, the metrics and the run's status."""

from __future__ import annotations

import os
import platform
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from fusion.atomic import write_json_atomic
from fusion.pipeline.cache import StageRecord
from fusion.pipeline.plan import Plan

MANIFEST = "manifest.json"
_PACKAGES = (
    "fusion",
    "numpy",
    "scipy",
    "open3d",
    "laspy",
    "lazrs",
    "pydantic",
    "pyyaml",
    "pycolmap",
    "opencv-python-headless",
    "probreg",
    "small_gicp",
    "dask",
    "distributed",
    "torch",
    "pye57",
    "pyproj",
    "matplotlib",
)


def package_versions() -> dict[str, str]:
    """Python's and the installed versions of fusion and the packages it uses."""
    out = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            continue
    return out


class Manifest:
    """The manifest of one run, rewritten atomically after each stage and at the end."""

    def __init__(self, plan: Plan, run_dir: Path) -> None:
        self.path = run_dir / MANIFEST
        packages = package_versions()
        self.data: dict[str, Any] = {
            "fusion_version": packages.get("fusion"),
            "config_file": str(plan.source) if plan.source else None,
            "config": plan.resolved(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "command": sys.argv,
            "platform": {"system": platform.platform(), "cpus": os.cpu_count()},
            "packages": packages,
            "status": "running",
            "stages": [],
            "transforms": {},
            "metrics": {},
        }

    def add(self, record: StageRecord) -> None:
        """Add a finished (or cached) stage's record, transforms and metrics, and save."""
        self.data["stages"].append(record.to_dict())
        for k, v in record.transforms.items():
            self.data["transforms"][f"{record.name}.{k}"] = v
        if record.metrics:
            self.data["metrics"][record.name] = record.metrics
        self.save()

    def finish(self, wall_s: float, error: BaseException | None, stage: str | None) -> None:
        """Set the final status (and the error and the stage that raised it) and save."""
        self.data["status"] = "complete" if error is None else "failed"
        if error is not None:
            self.data["error"] = f"{type(error).__name__}: {error}"
            self.data["failed_stage"] = stage
        self.data["wall_s"] = wall_s
        self.save()

    def save(self) -> None:
        """Write manifest.json atomically."""
        write_json_atomic(self.path, self.data)
