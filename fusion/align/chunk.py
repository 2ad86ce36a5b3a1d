"""The per-chunk work of the axis-alignment analysis: read an index range → cell moments.

Runs in a worker process: the task carries only the file path and an index range; the result
is small (one row of integer moments per occupied 64 cm cell), so memory stays bounded by the
chunk size whatever the file size. The parent adds the moments of all chunks and turns them
into planes, the histogram and its peak.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fusion.align.cells import CellMoments, cell_moments
from fusion.io.las import read_xyz_range


@dataclass(frozen=True)
class YawParams:
    """Parameters of the yaw analysis (documented in :class:`fusion.align.stage.AlignConfig`)."""

    voxel_size_m: float = 0.02
    cell_voxels: int = 32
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
        origin: (3,) one point of the file in integer units: anchors the cell grid of all chunks.
    """

    path: str
    start: int
    count: int
    scale: tuple[float, float, float]
    params: YawParams
    origin: tuple[int, int, int]

    def describe(self) -> str:
        """``file.las[start:end]`` for messages."""
        return f"{self.path}[{self.start}:{self.start + self.count}]"


@dataclass
class ChunkStats:
    """What one chunk contributes: its cells' moments (added across chunks) and timings."""

    start: int
    count: int
    moments: CellMoments = field(default_factory=CellMoments.empty)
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
    origin: Sequence[int],
    start: int = 0,
) -> ChunkStats:
    """Cell moments of (3, n) integer LAS coordinates with per-axis ``scale`` (m per unit)."""
    t0 = time.perf_counter()
    stats = ChunkStats(start=start, count=xyz_int.shape[1])
    if params.sample_step > 1:
        xyz_int = np.ascontiguousarray(xyz_int[:, :: params.sample_step])
    stats.moments = cell_moments(
        xyz_int, voxel_units(scale, params.voxel_size_m), params.cell_voxels, origin
    )
    stats.timings_s = {"cells": time.perf_counter() - t0}
    return stats


def analyse_chunk(task: ChunkTask) -> ChunkStats:
    """Read the task's index range and analyse it (the worker-process entry point)."""
    t0 = time.perf_counter()
    xyz_int = read_xyz_range(task.path, task.start, task.count)
    t1 = time.perf_counter()
    stats = analyse_xyz_int(
        xyz_int, np.asarray(task.scale, np.float64), task.params, task.origin, task.start
    )
    stats.count = task.count
    stats.timings_s["read"] = t1 - t0
    return stats
