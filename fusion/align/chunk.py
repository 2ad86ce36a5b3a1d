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
from pydantic import ConfigDict, Field, field_validator

from fusion.align.cells import CellMoments, cell_moments
from fusion.config import StrictModel
from fusion.io.las import read_xyz_range


class YawParams(StrictModel):
    """Parameters of the yaw analysis (the `align_axes` stage's config extends this model)."""

    model_config = ConfigDict(frozen=True)

    voxel_size_m: float = Field(default=0.02, gt=0)
    """Voxel edge of the density normalisation, m: a planar cell's weight is its number of
    occupied voxels, so densely scanned areas near a station do not dominate."""
    cell_voxels: int = Field(default=32, gt=0)
    """Edge of the grid cells whose points define one plane normal, in voxels (a power of two;
    32 × 2 cm = 64 cm). Normals come from PCA of all points inside each cell's inscribed
    sphere (grid neighbourhoods: one sort per chunk, no KD-tree)."""
    min_cell_points: int = Field(default=12, gt=2)
    """Cells with fewer points are not used."""
    max_flatness: float = Field(default=0.05, gt=0, lt=1)
    """A cell is planar when λ_min / λ_mid of its covariance is below this."""
    wall_max_tilt_deg: float = Field(default=10.0, gt=0, lt=90)
    """Planar cells whose normal is within this of horizontal count as walls."""
    bin_deg: float = Field(default=0.01, gt=0, le=1)
    """Histogram bin width, degrees (must divide 90)."""
    floor_max_tilt_deg: float = Field(default=10.0, gt=0, lt=90)
    """Planar cells whose normal is within this of vertical count as floor or ceiling."""
    sample_step: int = Field(default=1, gt=0)
    """Analyse every n-th point only (a faster, approximate mode; 1 = every point)."""

    @field_validator("bin_deg")
    @classmethod
    def _divides_90(cls, v: float) -> float:
        n = round(90.0 / v)
        if abs(n * v - 90.0) > 1e-9:
            raise ValueError(f"bin_deg must divide 90, got {v}")
        return v

    @field_validator("cell_voxels")
    @classmethod
    def _power_of_two(cls, v: int) -> int:
        if v & (v - 1):
            raise ValueError(f"cell_voxels must be a power of two, got {v}")
        return v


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
