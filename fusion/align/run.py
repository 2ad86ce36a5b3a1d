"""``align_axes``: analysis, confidence check, rotated write and the side outputs, in one call."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fusion.align.axes import (
    YawEstimate,
    analyse_cloud,
    analyse_file,
    check_estimate,
    header_centre,
    write_rotated,
)
from fusion.align.chunk import YawParams
from fusion.align.plot import plot_yaw_histogram
from fusion.atomic import write_json_atomic
from fusion.errors import InputError
from fusion.io import read_cloud, write_cloud
from fusion.parallel import DaskExecutor, LocalExecutor
from fusion.types import Sim3

log = logging.getLogger(__name__)


@dataclass
class AlignOutputs:
    """What :func:`align_axes` produced."""

    estimate: YawEstimate
    T_aligned_input: Sim3
    pivot: np.ndarray
    cloud: Path | None
    yaw_json: Path
    histogram_png: Path
    report: dict[str, Any]


def align_axes(
    src: str | Path,
    dst: str | Path | None,
    side_dir: str | Path,
    executor: LocalExecutor | DaskExecutor,
    *,
    params: YawParams | None = None,
    chunk_points: int = 1_000_000,
    min_confidence: float = 0.3,
    min_wall_cells: int = 20,
    pivot: tuple[float, float, float] | None = None,
) -> AlignOutputs:
    """Find the building's yaw in ``src`` and (unless ``dst`` is None) write the rotated cloud.

    Writes ``yaw.json`` and ``yaw_histogram.png`` into ``side_dir``. On a failure nothing is
    written; the exception's message and ``diagnostics`` carry the figures.

    Raises:
        InputError: malformed input.
        AlignmentFailed: no walls, or confidence below ``min_confidence``.
    """
    src_p = Path(src)
    if dst is not None and Path(dst).resolve() == src_p.resolve():
        raise InputError(src_p, "output would overwrite the input; inputs are never modified")
    side = Path(side_dir)
    side.mkdir(parents=True, exist_ok=True)
    params = params or YawParams()
    is_las = src_p.suffix.lower() in (".las", ".laz")
    cloud = None
    if is_las:
        est = analyse_file(src_p, params, executor, chunk_points=chunk_points)
        centre = header_centre(src_p) if pivot is None else np.asarray(pivot, dtype=np.float64)
    else:  # a smaller cloud in another format: read whole, analysed in this process
        cloud = read_cloud(src_p)
        est = analyse_cloud(cloud.xyz, params, name=str(src_p), chunk_points=chunk_points)
        finite = cloud.xyz[np.all(np.isfinite(cloud.xyz), axis=1)]
        box_centre = (finite.min(axis=0) + finite.max(axis=0)) / 2
        centre = box_centre if pivot is None else np.asarray(pivot, dtype=np.float64)
    T = Sim3.from_yaw(np.radians(est.rotation_deg), centre)
    report: dict[str, Any] = {
        "input": str(src_p),
        "output": str(dst) if dst is not None else None,
        **est.to_dict(),
        "pivot": centre.tolist(),
        "T_aligned_input": T.to_dict(),
        "min_confidence": min_confidence,
        "min_wall_cells": min_wall_cells,
        "parameters": params.__dict__,
        "chunk_points": chunk_points,
    }
    check_estimate(src_p, est, min_confidence, min_wall_cells)
    png = plot_yaw_histogram(est, side / "yaw_histogram.png", title=src_p.name)
    yaw_json = side / "yaw.json"
    if dst is not None and Path(dst).parent.resolve() == Path(side).resolve():
        # Beside yaw.json (a stage's folder, written under a temporary name): relative.
        report["output"] = Path(dst).name
    out = None
    if dst is not None:
        t0 = time.perf_counter()
        meta = {
            "yaw_deg": est.yaw_deg,
            "rotation_deg": est.rotation_deg,
            "pivot": centre.tolist(),
            "T_aligned_input": T.matrix.tolist(),
            "confidence": est.peak.confidence,
        }
        if cloud is None:
            written = write_rotated(src_p, dst, T, chunk_points=chunk_points, metadata=meta)
        else:
            write_cloud(dst, cloud.transformed(T))
            written = len(cloud)
        report["timings_s"]["write_wall"] = time.perf_counter() - t0
        report["points_written"] = written
        out = Path(dst)
    report["status"] = "ok"
    write_json_atomic(yaw_json, report)
    return AlignOutputs(est, T, centre, out, yaw_json, png, report)
