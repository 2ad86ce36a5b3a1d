"""The per-chunk work of the axis-alignment analysis: read → cells/voxels → planes → histogram.

Runs in a worker process: the task carries only the file path and an index range, the result
is a small :class:`ChunkStats` (a 9,000-bin histogram and counts), so memory stays bounded by
the chunk size whatever the file size.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fusion.align.cells import cell_moments, planar_cells
from fusion.align.histogram import accumulate, n_bins
from fusion.io.las import read_xyz_range


@dataclass(frozen=True)
class YawParams:
    """Parameters of the yaw analysis (documented in :class:`fusion.align.stage.AlignConfig`)."""

    voxel_size_m: float = 0.02
    cell_voxels: int = 16
    min_cell_points: int = 12
    max_flatness: float = 0.05
    wall_max_tilt_deg: float = 10.0
    floor_max_tilt_deg: float = 10.0
    bin_deg: float = 0.01
    sample_step: int = 1


@dataclass(frozen=True)
class ChunkTask:
    """One index range of one file.

    Attributes:
        path: the LAS/LAZ file.
        start: first point index.
        count: number of points.
        scale: (3,) the header's coordinate scale.
        params: analysis parameters.
        origin: (3,) the file's minimum in integer units: anchors one cell grid for all chunks.
    """

    path: str
    start: int
    count: int
    scale: tuple[float, float, float]
    params: YawParams
    origin: tuple[int, int, int] | None = None

    def describe(self) -> str:
        """``file.las[start:end]`` for messages."""
        return f"{self.path}[{self.start}:{self.start + self.count}]"


@dataclass
class ChunkStats:
    """What one chunk contributes: a folded wall-normal histogram and counts."""

    start: int
    count: int
    voxels: int = 0
    cells: int = 0
    wall_cells: int = 0
    wall_weight: int = 0
    floor_weight: int = 0
    hist: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    timings_s: dict[str, float] = field(default_factory=dict)


def voxel_units(scale: NDArray[np.float64], voxel_size_m: float) -> int:
    """The voxel edge in file units; the file's scale must divide the voxel size.

    Raises:
        ValueError: anisotropic scales, or a voxel that is not a whole number of units.
    """
    if not np.allclose(scale, scale[0], rtol=1e-9):
        raise ValueError(f"the analysis needs equal x/y/z scales, got {scale.tolist()}")
    units = voxel_size_m / float(scale[0])
    if abs(units - round(units)) > 1e-6 or round(units) < 1:
        raise ValueError(
            f"voxel_size_m={voxel_size_m} is not a whole multiple of the file's scale {scale[0]}"
        )
    return round(units)


def analyse_xyz_int(
    xyz_int: NDArray[np.int32],
    scale: NDArray[np.float64],
    params: YawParams,
    start: int = 0,
    origin: NDArray[np.int64] | None = None,
) -> ChunkStats:
    """Analyse (3, n) integer LAS coordinates with per-axis ``scale`` (metres per unit)."""
    t0 = time.perf_counter()
    stats = ChunkStats(
        start=start, count=xyz_int.shape[1], hist=np.zeros(n_bins(params.bin_deg), np.int64)
    )
    if params.sample_step > 1:
        xyz_int = np.ascontiguousarray(xyz_int[:, :: params.sample_step])
    if xyz_int.shape[1] == 0:
        return stats
    moments = cell_moments(
        xyz_int, voxel_units(scale, params.voxel_size_m), params.cell_voxels, origin
    )
    t1 = time.perf_counter()
    planes = planar_cells(
        moments, scale, min_points=params.min_cell_points, max_flatness=params.max_flatness
    )
    nz = np.abs(planes.normals[:, 2])
    wall = nz < math.sin(math.radians(params.wall_max_tilt_deg))
    floor = nz > math.cos(math.radians(params.floor_max_tilt_deg))
    stats.voxels = int(moments.voxels.sum())
    stats.cells = len(moments.voxels)
    stats.wall_cells = int(wall.sum())
    stats.wall_weight = int(planes.weights[wall].sum())
    stats.floor_weight = int(planes.weights[floor].sum())
    stats.hist = accumulate(planes.normals[wall], planes.weights[wall], params.bin_deg)
    t2 = time.perf_counter()
    stats.timings_s = {"cells": t1 - t0, "planes": t2 - t1}
    return stats


def analyse_chunk(task: ChunkTask) -> ChunkStats:
    """Read the task's index range and analyse it (the worker-process entry point)."""
    t0 = time.perf_counter()
    xyz_int = read_xyz_range(task.path, task.start, task.count)
    t1 = time.perf_counter()
    origin = None if task.origin is None else np.asarray(task.origin, np.int64)
    stats = analyse_xyz_int(
        xyz_int, np.asarray(task.scale, np.float64), task.params, task.start, origin
    )
    stats.count = task.count
    stats.timings_s["read"] = t1 - t0
    return stats
