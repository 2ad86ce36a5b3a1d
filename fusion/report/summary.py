"""The report's summary: the run's inputs and outputs (point counts, file sizes), its CRS, its
time, and the local origin that translations are shown relative to."""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fusion.errors import FusionError
from fusion.report import fmt
from fusion.report.run import CLOUD_SUFFIXES, RunView

log = logging.getLogger(__name__)

SKIPPED_ARTEFACTS = ("mesh", "target_mesh")
"""Cloud-suffixed artefacts that are meshes, not point clouds."""


@dataclass(frozen=True)
class FileFacts:
    """What the summary says about one file: points (None: not a cloud, or unreadable),
    bytes on disk, the CRS name and the LAS header offset when it is a LAS/LAZ file."""

    path: Path
    points: int | None
    size_bytes: int
    crs: str | None = None
    offset: tuple[float, float, float] | None = None

    def words(self) -> str:
        """``fused.las: 123,456 points, 4.5 MB``."""
        parts = [f"{fmt.count(self.points)} points"] if self.points is not None else []
        if self.path.is_dir():
            files = sum(1 for p in self.path.iterdir() if p.is_file())
            parts.append(f"{files} files")
        parts.append(fmt.size_bytes(self.size_bytes))
        return f"{self.path.name}: {', '.join(parts)}"


def file_facts(path: Path) -> FileFacts:
    """Point count, size and CRS of a file from its header only (no points read)."""
    if path.is_dir():
        size = sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
        return FileFacts(path, None, size)
    size = path.stat().st_size
    suffix = path.suffix.lower()
    try:
        if suffix in (".las", ".laz"):
            from fusion.io.las import las_info

            h = las_info(path)
            offset = (float(h.offset[0]), float(h.offset[1]), float(h.offset[2]))
            return FileFacts(path, h.point_count, size, crs_name(h.crs_wkt), offset)
        if suffix == ".ply":
            from fusion.io.ply import read_ply_header

            el = read_ply_header(path).element("vertex")
            return FileFacts(path, el.count if el else None, size)
    except FusionError as exc:  # the summary still lists the file
        log.warning("report: could not read the header of %s: %s", path, exc)
    return FileFacts(path, None, size)


def crs_name(wkt: str | None) -> str | None:
    """A CRS's name and EPSG code from its WKT: ``WGS 84 / UTM zone 32N (EPSG:32632)``."""
    if not wkt:
        return None
    name = re.match(r'\s*\w+\[\s*"([^"]+)"', wkt)
    codes = re.findall(r'(?:ID|AUTHORITY)\[\s*"EPSG"\s*,\s*"?(\d+)"?\s*\]', wkt)
    words = name.group(1) if name else wkt[:60]
    return f"{words} (EPSG:{codes[-1]})" if codes else words


@dataclass
class Summary:
    """The summary's rows and the local origin (None: coordinates are already local)."""

    rows: list[list[str]]
    origin: np.ndarray | None


def _cloud_artefacts(run: RunView, source_stages: bool) -> list[tuple[str, Path]]:
    """(stage, path) of the cloud artefacts of stages without inputs (their data are the
    run's inputs: a synthetic scene) or of the other stages (the run's outputs)."""
    out = []
    for s in run.stages:
        if not s.finished or (not s.inputs) != source_stages:
            continue
        for art, path in s.artefacts.items():
            if art in SKIPPED_ARTEFACTS or not path.exists():
                continue
            if path.suffix.lower() in CLOUD_SUFFIXES or (source_stages and path.is_dir()):
                out.append((s.name, path))
    return out


def _external_inputs(run: RunView) -> list[Path]:
    seen: dict[str, Path] = {}
    root = run.run_dir.resolve()
    for s in run.stages:
        for p in s.inputs.values():
            path = Path(p)
            if path.exists() and root not in path.resolve().parents:
                seen.setdefault(str(path.resolve()), path)
    return list(seen.values())


def summarise(run: RunView, status: str) -> Summary:
    """The summary table (field, value) of a run with its status words."""
    inputs = [file_facts(p) for p in _external_inputs(run)]
    generated = _cloud_artefacts(run, source_stages=True)
    outputs = [file_facts(p) for _, p in _cloud_artefacts(run, source_stages=False)]
    rows = [["run", f"{run.name}: {status}"]]
    rows.append(["started", str(run.manifest.get("started", "–"))])
    rows.append(["total time (all stages)", fmt.seconds(run.total_s())])
    if inputs:
        rows.append(["inputs", "\n".join(f.words() for f in inputs)])
    for stage in dict.fromkeys(name for name, _ in generated):
        facts = [file_facts(p) for name, p in generated if name == stage]
        inputs.extend(facts)
        rows.append([f"inputs made by stage {stage}", "\n".join(f.words() for f in facts)])
    if outputs:
        rows.append(["outputs", "\n".join(f.words() for f in outputs)])
    las = [f for f in (*inputs, *outputs) if f.offset is not None]
    crs = next((f.crs for f in las if f.crs), None)
    rows.append(["coordinate system", crs or "none recorded (local coordinates)"])
    origin = np.asarray(las[0].offset) if las and any(las[0].offset or ()) else None
    if origin is not None:
        rows.append(
            [
                "local origin",
                "coordinates and translations below are relative to "
                f"({', '.join(f'{v:,.2f}' for v in origin)}) m",
            ]
        )
    return Summary(rows=rows, origin=origin)
