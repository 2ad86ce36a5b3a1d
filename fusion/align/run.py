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


@dataclass(frozen=True)
class SideOutputs:
    """Where :func:`align_axes` writes its report and its histogram figure."""

    yaw_json: Path
    histogram_png: Path

    @classmethod
    def named_after(cls, path: str | Path) -> SideOutputs:
        """``NAME.yaw.json`` and ``NAME.yaw_histogram.png`` beside ``path`` (``NAME`` its name
        without the extension; the output, or the input when only analysing), so alignments
        into one folder each keep their own (as the CLI's :func:`fusion.cli_options.place_beside`
        names a stage's side outputs)."""
        p = Path(path)
        return cls(p.with_name(f"{p.stem}.yaw.json"), p.with_name(f"{p.stem}.yaw_histogram.png"))

    @classmethod
    def in_folder(cls, folder: str | Path) -> SideOutputs:
        """``yaw.json`` and ``yaw_histogram.png`` in a folder that holds one alignment (a
        pipeline stage's own folder)."""
        f = Path(folder)
        return cls(f / "yaw.json", f / "yaw_histogram.png")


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
    executor: LocalExecutor | DaskExecutor,
    *,
    analyse_only: bool = False,
    side: SideOutputs | None = None,
    params: YawParams | None = None,
    chunk_points: int = 1_000_000,
    min_confidence: float = 0.3,
    min_wall_cells: int = 20,
    pivot: tuple[float, float, float] | None = None,
) -> AlignOutputs:
    """Find the building's yaw in ``src`` and write the rotated cloud to ``dst``.

    With ``analyse_only`` (or no ``dst``) only the yaw is estimated. The report and the
    histogram figure go to ``side``, by default named after ``dst`` (``aligned.las`` →
    ``aligned.yaw.json``, ``aligned.yaw_histogram.png``; after ``src`` when there is no
    ``dst``). On a failure nothing
    is written; the exception's message and ``diagnostics`` carry the figures.

    Raises:
        InputError: malformed input.
        AlignmentFailed: no walls, or confidence below ``min_confidence``.
    """
    src_p = Path(src)
    if dst is not None and Path(dst).resolve() == src_p.resolve():
        raise InputError(src_p, "output would overwrite the input; inputs are never modified")
    side = side or SideOutputs.named_after(src_p if dst is None else dst)
    side.yaw_json.parent.mkdir(parents=True, exist_ok=True)
    if analyse_only:
        dst = None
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
    png = plot_yaw_histogram(est, side.histogram_png, title=src_p.name)
    if dst is not None and Path(dst).parent.resolve() == side.yaw_json.parent.resolve():
        # Beside the report (e.g. a stage's folder, written under a temporary name): relative.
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
    write_json_atomic(side.yaw_json, report)
    return AlignOutputs(est, T, centre, out, side.yaw_json, png, report)
