"""Axis alignment of very large LAS/LAZ files: the chunked analysis pass and the rotated write.

Analysis: the file is split into index ranges; each range is analysed by a worker
(:func:`fusion.align.chunk.analyse_chunk`) with at most ``max_in_flight`` ranges outstanding;
the small per-chunk histograms are summed here and the peak gives the building's yaw.

Write: the points are streamed through laspy in chunks, rotated about the z axis through a
pivot (the header's centre by default) so the walls line up with x and y, re-quantised with
the input's scale, and written with every field, extra dimension and VLR of the input. The
output is written to a temporary name and renamed when complete; the input is never modified.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import laspy
import numpy as np
from numpy.typing import NDArray

from fusion.align.cells import CellMoments, merge_moments, planar_cells
from fusion.align.chunk import ChunkStats, ChunkTask, YawParams, analyse_xyz_int, voxel_units
from fusion.align.chunk import analyse_chunk as _analyse_chunk
from fusion.align.histogram import Peak, accumulate, find_peak
from fusion.atomic import atomic_path
from fusion.errors import AlignmentFailed, InputError
from fusion.io._las_header import read_raw_header
from fusion.io.las import (
    chunk_ranges,
    iter_records,
    laz_backends,
    open_las_reader,
    read_xyz_range,
)
from fusion.parallel import DaskExecutor, LocalExecutor
from fusion.progress import track
from fusion.resources import check_disk_space
from fusion.types import Sim3

log = logging.getLogger(__name__)
FUSION_VLR_USER_ID = "fusion"
FUSION_VLR_ALIGN_RECORD = 1


@dataclass
class YawEstimate:
    """The outcome of the analysis pass.

    Attributes:
        yaw_deg: the walls' horizontal normal angle folded into [0°, 90°).
        rotation_deg: the rotation about +z (counter-clockwise) that aligns the walls with the
            axes, in (−45°, 45°].
        peak: the histogram peak and its confidence figures.
        hist: (bins,) the merged folded histogram (see :func:`fusion.align.cells.planar_cells`
            for the weights).
        bin_deg: histogram bin width.
        points: points read.
        voxels: occupied voxels (summed over chunks).
        cells: grid cells with points.
        wall_cells: planar cells accepted as walls.
        wall_weight: their total weight.
        floor_weight: total weight of horizontal planar cells (floors, ceilings).
        chunks: number of chunks.
        timings_s: wall time of the pass and summed per-step worker times.
    """

    yaw_deg: float
    rotation_deg: float
    peak: Peak
    hist: NDArray[np.float64]
    bin_deg: float
    points: int
    voxels: int
    cells: int
    wall_cells: int
    wall_weight: float
    floor_weight: float
    chunks: int
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def horizontal_share(self) -> float:
        """Weight of horizontal planes over that of horizontal plus vertical planes."""
        total = self.floor_weight + self.wall_weight
        return self.floor_weight / total if total else 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (without the histogram itself)."""
        p = self.peak
        return {
            "yaw_deg": self.yaw_deg,
            "rotation_deg": self.rotation_deg,
            "confidence": p.confidence,
            "share_within_1deg": p.share,
            "second_peak_deg": None if math.isnan(p.second_angle_deg) else p.second_angle_deg,
            "second_peak_ratio": p.second_ratio,
            "prominence": p.prominence,
            "counts": {
                "points": self.points,
                "voxels": self.voxels,
                "cells": self.cells,
                "wall_cells": self.wall_cells,
                "wall_weight": self.wall_weight,
                "floor_weight": self.floor_weight,
                "chunks": self.chunks,
            },
            "horizontal_share": self.horizontal_share,
            "bin_deg": self.bin_deg,
            "timings_s": self.timings_s,
        }


def rotation_for_yaw(yaw_deg: float) -> float:
    """The rotation about +z (degrees, in (−45°, 45°]) that brings walls at ``yaw_deg`` onto
    the axes."""
    r = -yaw_deg % 90.0
    return r - 90.0 if r > 45.0 else r


def _tasks(path: Path, params: YawParams, chunk_points: int) -> list[ChunkTask]:
    raw = read_raw_header(path)
    if raw.point_count == 0:
        raise InputError(
            path,
            "the file has no points",
            field="header.point_count",
            expected="at least one point",
        )
    scale = np.asarray(raw.scale)
    try:
        voxel_units(scale, params.voxel_size_m)
    except ValueError as exc:
        raise InputError(path, str(exc), field="header.scale") from exc
    origin = _grid_origin(path, raw.scale, raw.offset)
    return [
        ChunkTask(str(path), s, c, raw.scale, params, origin)
        for s, c in chunk_ranges(raw.point_count, chunk_points)
    ]


def _grid_origin(
    path: Path, scale: tuple[float, float, float], offset: tuple[float, float, float]
) -> tuple[int, int, int]:
    """The anchor of the one cell grid every chunk uses, in integer file units: the header's
    minimum, or the file's first point when the header bounds are not usable."""
    with laspy.open(path) as r:
        mins = np.asarray(r.header.mins, dtype=np.float64)
    q = np.floor((mins - np.asarray(offset)) / np.asarray(scale))
    if np.all(np.isfinite(q)) and np.all(np.abs(q) < np.iinfo(np.int32).max):
        return (int(q[0]), int(q[1]), int(q[2]))
    first = read_xyz_range(path, 0, 1)[:, 0]
    return (int(first[0]), int(first[1]), int(first[2]))


def analyse_file(
    path: str | os.PathLike[str],
    params: YawParams,
    executor: LocalExecutor | DaskExecutor,
    *,
    chunk_points: int = 1_000_000,
) -> YawEstimate:
    """The analysis pass over a whole LAS/LAZ file, in chunks on ``executor``.

    Raises:
        InputError: malformed file, no points, or a scale that does not divide the voxel.
        AlignmentFailed: no wall surfaces were found.
    """
    p = Path(path)
    t0 = time.perf_counter()
    tasks = _tasks(p, params, chunk_points)
    results = executor.map(_analyse_chunk, tasks, describe=ChunkTask.describe)
    return _estimate(p, results, len(tasks), params, t0, np.asarray(tasks[0].scale))


def analyse_cloud(
    cloud_xyz: NDArray[np.float64],
    params: YawParams,
    *,
    name: str = "cloud",
    chunk_points: int = 1_000_000,
    quantum_m: float = 0.001,
) -> YawEstimate:
    """The analysis of an in-memory (n, 3) cloud (e.g. read from PLY/PCD), in this process.

    Coordinates are quantised to ``quantum_m`` (1 mm) like a LAS file; non-finite points are
    dropped.

    Raises:
        InputError: no finite points, or an extent too large for 32-bit integers.
        AlignmentFailed: no wall surfaces were found.
    """
    t0 = time.perf_counter()
    finite = np.all(np.isfinite(cloud_xyz), axis=1)
    xyz = cloud_xyz[finite]
    if len(xyz) == 0:
        raise InputError(
            name,
            f"no finite points (of {len(cloud_xyz)})",
            field="points.xyz",
            expected="finite coordinates",
        )
    q = np.round((xyz - xyz.min(axis=0)) / quantum_m)
    if q.max() >= np.iinfo(np.int32).max:
        raise InputError(name, "extent too large for 1 mm integer coordinates", field="points")
    xyz_int = np.ascontiguousarray(q.astype(np.int32).T)
    scale = np.full(3, quantum_m)
    ranges = chunk_ranges(xyz_int.shape[1], chunk_points)
    stats = (
        analyse_xyz_int(np.ascontiguousarray(xyz_int[:, s : s + c]), scale, params, (0, 0, 0), s)
        for s, c in ranges
    )
    return _estimate(Path(name), stats, len(ranges), params, t0, scale)


def _estimate(
    p: Path,
    results: Iterable[ChunkStats],
    n_tasks: int,
    params: YawParams,
    t0: float,
    scale: NDArray[np.float64],
) -> YawEstimate:
    merged = CellMoments.empty()
    pending: list[CellMoments] = []
    pending_rows = 0
    points = 0
    steps: dict[str, float] = {}
    for stats in track(results, desc="align-axes: analyse", total=n_tasks, unit="chunk"):
        points += stats.count
        pending.append(stats.moments)
        pending_rows += len(stats.moments)
        if pending_rows > _MERGE_ROWS:  # keep the parent's memory bounded by distinct cells
            merged = merge_moments([merged, *pending])
            pending, pending_rows = [], 0
        for k, v in stats.timings_s.items():
            steps[f"worker_{k}"] = steps.get(f"worker_{k}", 0.0) + v
    t_merge = time.perf_counter()
    merged = merge_moments([merged, *pending])
    planes = planar_cells(
        merged,
        scale,
        params.voxel_size_m * params.cell_voxels,
        min_points=params.min_cell_points,
        min_voxels=params.min_cell_points,
        max_flatness=params.max_flatness,
    )
    nz = np.abs(planes.normals[:, 2])
    wall = nz < math.sin(math.radians(params.wall_max_tilt_deg))
    floor = nz > math.cos(math.radians(params.floor_max_tilt_deg))
    wall_weight = float(planes.weights[wall].sum())
    hist = accumulate(planes.normals[wall], planes.weights[wall], params.bin_deg)
    steps["merge_and_planes"] = time.perf_counter() - t_merge
    diagnostics = {"points": points, "cells": len(merged), "wall_cells": int(wall.sum())}
    if wall_weight <= 0:
        raise AlignmentFailed(
            f"{p}: found no wall surfaces (vertical planar patches) among {points} points "
            f"and {len(merged)} cells of {params.cell_voxels * params.voxel_size_m:.2f} m; the "
            f"cloud may be flat, empty of structure, or not z-up",
            diagnostics,
        )
    peak = find_peak(hist, params.bin_deg)
    steps["analysis_wall"] = time.perf_counter() - t0
    return YawEstimate(
        yaw_deg=peak.angle_deg,
        rotation_deg=rotation_for_yaw(peak.angle_deg),
        peak=peak,
        hist=hist,
        bin_deg=params.bin_deg,
        points=points,
        voxels=int(merged.voxels.sum()),
        cells=len(merged),
        wall_cells=int(wall.sum()),
        wall_weight=wall_weight,
        floor_weight=float(planes.weights[floor].sum()),
        chunks=n_tasks,
        timings_s=steps,
    )


_MERGE_ROWS = 2_000_000


def check_estimate(
    path: Path, est: YawEstimate, min_confidence: float, min_wall_cells: int = 20
) -> None:
    """Refuse a yaw with too little evidence or low confidence; warn when z may not be up.

    Raises:
        AlignmentFailed: fewer than ``min_wall_cells`` wall cells, or confidence below
            ``min_confidence``, with the figures in the message.
    """
    p = est.peak
    if est.wall_cells < min_wall_cells:
        raise AlignmentFailed(
            f"{path}: only {est.wall_cells} wall cells (planar vertical patches) were found, "
            f"fewer than min_wall_cells={min_wall_cells}: too little evidence for a yaw; for a "
            f"small or sparse cloud use smaller cells (cell_voxels=8 or 16)",
            est.to_dict(),
        )
    if p.confidence < min_confidence:
        second = (
            ""
            if math.isnan(p.second_angle_deg)
            else (
                f"; a second peak at {p.second_angle_deg:.2f}° reaches {p.second_ratio:.0%} of the "
                "main one"
            )
        )
        raise AlignmentFailed(
            f"{path}: no dominant pair of orthogonal wall directions (confidence "
            f"{p.confidence:.2f} < min_confidence {min_confidence:.2f}: only {p.share:.0%} of "
            f"the wall normals lie within ±1° of the peak at {p.angle_deg:.2f}°{second}); the "
            f"building may be round or not Manhattan-aligned, so it is not rotated",
            est.to_dict(),
        )
    if est.horizontal_share < 0.02:
        log.warning(
            "%s: almost no horizontal surfaces (floor/ceiling) found (%.1f%% of planar weight):"
            " is z up?",
            path,
            100 * est.horizontal_share,
        )


def header_centre(path: Path) -> NDArray[np.float64]:
    """(3,) centre of the LAS header's bounding box."""
    with laspy.open(path) as r:
        return (np.asarray(r.header.mins) + np.asarray(r.header.maxs)) / 2.0


def write_rotated(
    src: str | os.PathLike[str],
    dst: str | os.PathLike[str],
    T_out_in: Sim3,
    *,
    chunk_points: int = 1_000_000,
    metadata: dict[str, Any] | None = None,
) -> int:
    """Stream ``src`` through ``T_out_in`` (a rotation about z) into ``dst``, atomically.

    Every field, extra dimension and VLR of the input is kept; the scale is kept; the offset is
    kept when the rotated coordinates still fit int32, otherwise moved to the rotated data's
    minimum. ``metadata`` is stored as JSON in a ``fusion`` VLR. Returns the points written.

    Raises:
        InputError: unreadable or malformed input (header or point data).
    """
    src_p, dst_p = Path(src), Path(dst)
    if src_p.resolve() == dst_p.resolve():
        raise InputError(src_p, "output would overwrite the input; inputs are never modified")
    raw = read_raw_header(src_p)
    # The output has the input's records (compressed LAZ output is smaller: the bound holds).
    check_disk_space(
        dst_p.parent,
        raw.point_count * raw.record_length + raw.offset_to_point_data,
        what=f"writing {dst_p}",
    )
    with atomic_path(dst_p) as tmp, open_las_reader(src_p) as reader:
        header = _output_header(reader.header, T_out_in, metadata)
        compress = dst_p.suffix.lower() == ".laz"
        written = 0
        with laspy.open(
            tmp,
            mode="w",
            header=header,
            do_compress=compress,
            laz_backend=laz_backends() if compress else None,
        ) as writer:
            n_chunks = math.ceil(reader.header.point_count / chunk_points)
            chunks = iter_records(src_p, reader, chunk_points)
            for points in track(chunks, desc="align-axes: write", total=n_chunks, unit="chunk"):
                _rotate_records(points, reader.header, header, T_out_in)
                writer.write_points(points)
                written += len(points)
    return written


def _output_header(
    h_in: laspy.LasHeader, T: Sim3, metadata: dict[str, Any] | None
) -> laspy.LasHeader:
    h = copy.deepcopy(h_in)
    corners = np.array(
        [[x, y, 0.0] for x in (h_in.mins[0], h_in.maxs[0]) for y in (h_in.mins[1], h_in.maxs[1])]
    )
    rotated = T.apply(corners)
    lo, hi = rotated.min(axis=0), rotated.max(axis=0)
    limit = np.iinfo(np.int32).max * np.asarray(h_in.scales[:2]) * 0.99
    offsets = np.asarray(h_in.offsets, dtype=np.float64).copy()
    for k in range(2):
        if max(abs(lo[k] - offsets[k]), abs(hi[k] - offsets[k])) > limit[k]:
            offsets[k] = math.floor(lo[k])
    h.offsets = offsets
    stale = [
        v
        for v in h.vlrs
        if v.user_id == FUSION_VLR_USER_ID and v.record_id == FUSION_VLR_ALIGN_RECORD
    ]
    for v in stale:
        h.vlrs.remove(v)
    if metadata is not None:
        h.vlrs.append(
            laspy.VLR(
                user_id=FUSION_VLR_USER_ID,
                record_id=FUSION_VLR_ALIGN_RECORD,
                description="fusion align-axes",
                record_data=json.dumps(metadata).encode(),
            )
        )
    return h


def _rotate_records(
    points: laspy.ScaleAwarePointRecord, h_in: laspy.LasHeader, h_out: laspy.LasHeader, T: Sim3
) -> None:
    """Rotate the X/Y integers of ``points`` in place (z and every other field untouched).

    Works in file units: ``X' = round(a·X + b·Y + c)`` with the rotation, the scales and both
    offsets folded into the constants, so a chunk costs a few vectorised passes.
    """
    sx, sy = float(h_in.scales[0]), float(h_in.scales[1])
    ox, oy = float(h_in.offsets[0]), float(h_in.offsets[1])
    px, py = float(h_out.offsets[0]), float(h_out.offsets[1])
    R, t = T.R, T.t
    # x' = R00 (X sx + ox) + R01 (Y sy + oy) + t0 ;  X' = (x' - px) / sx
    a00, a01 = R[0, 0], R[0, 1] * sy / sx
    a10, a11 = R[1, 0] * sx / sy, R[1, 1]
    c0 = (R[0, 0] * ox + R[0, 1] * oy + t[0] - px) / sx
    c1 = (R[1, 0] * ox + R[1, 1] * oy + t[1] - py) / sy
    arr = points.array
    X = arr["X"].astype(np.float64)
    Y = arr["Y"].astype(np.float64)
    out = np.multiply(X, a00)
    out += Y * a01
    out += c0
    Y *= a11
    Y += X * a10
    Y += c1
    arr["X"] = np.rint(out, out=out)
    arr["Y"] = np.rint(Y, out=Y)
    points.offsets = h_out.offsets
