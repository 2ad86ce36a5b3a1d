"""Streaming fusion of cloud files: LAS/LAZ read by point ranges on the executor's workers,
other formats read whole and cut into chunks; partial sums merged by key in this process."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from fusion.errors import InputError
from fusion.fuse.voxel import (
    FusedVoxels,
    VoxelGrid,
    VoxelSums,
    accumulate_columns,
    coarsen,
    finalise,
    merge,
)
from fusion.progress import track
from fusion.types import F64, Sim3

if TYPE_CHECKING:
    from fusion.io.las import LasInfo

CHUNK_POINTS = 2_000_000
MERGE_ROWS = 4_000_000
"""Partial sums are merged whenever this many rows are pending (bounds the parent's memory)."""


@dataclass(frozen=True)
class PointWeight:
    """A per-point weight factor.

    Attributes:
        mode: ``value`` (the attribute itself), ``inverse_square`` (``1 / (1 + (a / scale)²)``,
            e.g. of the SfM ``reprojection_error`` in px) or ``range`` (the same of the distance
            to ``origin`` in m, e.g. the LiDAR range from its station).
        attribute: the attribute read (``value``, ``inverse_square``).
        scale: the attribute value (or range, m) at which the weight halves.
        origin: (3,) station position in the cloud frame (``range``).
    """

    mode: Literal["value", "inverse_square", "range"]
    attribute: str | None = None
    scale: float = 1.0
    origin: tuple[float, float, float] | None = None

    def __call__(self, xyz: F64, attributes: dict[str, np.ndarray], name: str) -> F64:
        """(N,) float64 weights of a chunk's (N, 3) points."""
        if self.mode == "range":
            o = np.asarray(self.origin if self.origin is not None else (0.0, 0.0, 0.0))
            a = np.linalg.norm(xyz - o, axis=1)
        else:
            if self.attribute not in attributes:
                raise InputError(
                    name,
                    f"has no attribute {self.attribute!r} for the per-point weight",
                    field=f"attributes.{self.attribute}",
                    expected=f"one of {sorted(attributes)}",
                )
            a = np.asarray(attributes[self.attribute], dtype=np.float64)
        if self.mode == "value":
            return np.clip(a, 0.0, None)
        return 1.0 / (1.0 + (a / self.scale) ** 2)


@dataclass(frozen=True)
class Source:
    """One cloud to fuse.

    Attributes:
        path: the file (LAS/LAZ streamed; PLY/PCD/E57 read whole).
        name: short name (``lidar``, ``photo``) used in attribute names (``count_<name>``).
        weight: weight of each of its points.
        point_weight: optional per-point factor.
        T_cloud_file: optional transform applied to the file's points (e.g. a photo cloud in the
            photo frame mapped into the LiDAR frame).
    """

    path: Path
    name: str
    weight: float = 1.0
    point_weight: PointWeight | None = None
    T_cloud_file: Sim3 | None = None


@dataclass(frozen=True)
class _Task:
    source: Source
    index: int
    n_sources: int
    grid: VoxelGrid
    start: int
    count: int
    use_rgb: bool
    xyz: F64 | None = None
    rgb: NDArray[np.uint8] | None = None
    attributes: dict[str, np.ndarray] = field(default_factory=dict)


def _needed_fields(src: Source) -> list[str]:
    pw = src.point_weight
    return [pw.attribute] if pw is not None and pw.attribute and pw.mode != "range" else []


def _read_las_task(t: _Task) -> tuple[F64, NDArray[np.uint8] | None, dict[str, np.ndarray]]:
    """Read a task's point range: (3, n) float64 rows relative to the grid origin (m), colours,
    the attributes the per-point weight needs."""
    from fusion.io._common import to_uint8_colour
    from fusion.io.las import las_info, read_records_range, read_xyz_range

    info = las_info(t.source.path)
    fields = _needed_fields(t.source)
    if not t.use_rgb and not fields and not info.compressed:
        # Raw int32 X, Y, Z straight from the memory-mapped records: no laspy record objects.
        return _local_rows(read_xyz_range(t.source.path, t.start, t.count), info, t.grid), None, {}
    rec = read_records_range(t.source.path, t.start, t.count)
    cols = _local_rows([rec[dim] for dim in "XYZ"], info, t.grid)
    rgb = None
    if t.use_rgb:
        rgb = to_uint8_colour([rec[c] for c in ("red", "green", "blue")])
    return cols, rgb, {f: np.asarray(rec[f]) for f in fields}


def _local_rows(raw: np.ndarray | Sequence[np.ndarray], info: LasInfo, grid: VoxelGrid) -> F64:
    """(3, n) float64 ``raw · scale + offset − origin`` (m) of LAS integer coordinates ``raw``
    (3 rows of n), in the same order of operations as laspy's scaling then a subtraction, so
    results match fusion of the same points read whole."""
    n = len(raw[0])
    cols = np.empty((3, n))
    for a in range(3):
        np.multiply(raw[a], info.scale[a], out=cols[a])
        cols[a] += info.offset[a]
        cols[a] -= grid.origin[a]
    return cols


def _fuse_task(t: _Task) -> VoxelSums:
    """A worker's job: read (or take) one chunk and reduce it to per-voxel sums; only the sums
    travel back to the parent."""
    if t.xyz is None:
        cols, rgb, attrs = _read_las_task(t)
    else:
        cols = np.empty((3, len(t.xyz)))
        np.subtract(t.xyz.T, t.grid.origin[:, None], out=cols)
        rgb, attrs = t.rgb, t.attributes
    if t.source.T_cloud_file is not None:
        # The transform acts on absolute coordinates.
        moved = t.source.T_cloud_file.apply(cols.T + t.grid.origin) - t.grid.origin
        cols = np.ascontiguousarray(moved.T)
    w: F64 | float = t.source.weight
    if t.source.point_weight is not None:
        xyz = (cols + t.grid.origin[:, None]).T
        w = t.source.weight * t.source.point_weight(xyz, attrs, str(t.source.path))
    return accumulate_columns(t.grid, cols, w, t.index, t.n_sources, rgb)


def _is_las(path: Path) -> bool:
    return path.suffix.lower() in (".las", ".laz")


@dataclass
class _Prepared:
    source: Source
    points: int
    lo: F64
    hi: F64
    has_rgb: bool
    whole: Any = None  # a Cloud when the file is read whole
    crs: str | None = None


def _prepare(src: Source) -> _Prepared:
    from fusion.clip.run import read_whole

    if _is_las(src.path):
        import laspy

        from fusion.io.las import las_info

        info = las_info(src.path)
        if info.point_count == 0:
            raise InputError(src.path, "the cloud has no points", expected="a non-empty cloud")
        lo, hi = info.mins, info.maxs
        if src.T_cloud_file is not None:
            corners = np.array(
                [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
            )
            moved = src.T_cloud_file.apply(corners)
            lo, hi = moved.min(axis=0), moved.max(axis=0)
        dims = [*laspy.PointFormat(info.point_format).dimension_names, *info.extra_dims]
        _check_weight_attribute(src, dims)
        return _Prepared(src, info.point_count, lo, hi, "red" in dims, None, info.crs_wkt)
    cloud = read_whole(src.path)
    _check_weight_attribute(src, list(cloud.attributes))
    if src.T_cloud_file is not None:
        cloud = cloud.transformed(src.T_cloud_file)
        src = Source(src.path, src.name, src.weight, src.point_weight, None)
    return _Prepared(
        src,
        len(cloud),
        cloud.xyz.min(axis=0),
        cloud.xyz.max(axis=0),
        cloud.rgb is not None,
        cloud,
        cloud.crs,
    )


def _check_weight_attribute(src: Source, names: list[str]) -> None:
    """Raise before any chunk is read when the per-point weight's attribute is missing.

    Raises:
        InputError: naming the file, the attribute and the attributes the file has.
    """
    for f in _needed_fields(src):
        if f not in names:
            raise InputError(
                src.path,
                f"has no attribute {f!r} for the per-point weight",
                field=f"attributes.{f}",
                expected=f"one of {sorted(names)}",
            )


def _check_overlap(prepared: list[_Prepared]) -> None:
    from fusion.clip.run import check_overlap

    first = prepared[0]
    for other in prepared[1:]:
        check_overlap(
            (first.lo, first.hi),
            (other.lo, other.hi),
            str(first.source.path),
            str(other.source.path),
            slack=0.0,
        )


def _tasks(prepared: list[_Prepared], grid: VoxelGrid, chunk_points: int) -> list[_Task]:
    tasks: list[_Task] = []
    n = len(prepared)
    for i, p in enumerate(prepared):
        for start in range(0, p.points, chunk_points):
            count = min(chunk_points, p.points - start)
            if p.whole is None:
                tasks.append(_Task(p.source, i, n, grid, start, count, p.has_rgb))
                continue
            c = p.whole
            sl = slice(start, start + count)
            attrs = {
                f: np.asarray(c.attributes[f])[sl]
                for f in _needed_fields(p.source)
                if f in c.attributes
            }
            tasks.append(
                _Task(
                    p.source,
                    i,
                    n,
                    grid,
                    start,
                    count,
                    p.has_rgb,
                    c.xyz[sl],
                    None if c.rgb is None else c.rgb[sl],
                    attrs,
                )
            )
    return tasks


@dataclass
class FuseResult:
    """Fused voxels plus what produced them.

    Attributes:
        voxels: the fused cloud.
        grid: the voxel grid (finest level).
        sources: the sources, in index order.
        points_in: points read per source.
        crs: the CRS of the first source that has one.
    """

    voxels: FusedVoxels
    grid: VoxelGrid
    sources: list[Source]
    points_in: list[int]
    crs: str | None


def fuse_files(
    sources: list[Source],
    voxel_size_m: float,
    *,
    coarse_factor: int = 1,
    dense_min_points: int = 8,
    executor: Any = None,
    chunk_points: int = CHUNK_POINTS,
) -> FuseResult:
    """Fuse the clouds of ``sources`` into weighted voxel centroids (see :mod:`fusion.fuse.voxel`).

    All sources must be in one frame (after their ``T_cloud_file``). Memory: a few chunks in
    flight plus the merged voxel table.

    Raises:
        InputError: an empty cloud, clouds whose bounding boxes do not overlap (different
            frames), a missing per-point weight attribute, unreadable files.
    """
    from fusion.parallel import LocalExecutor

    if not sources:
        raise InputError(None, "no clouds to fuse", expected="at least one cloud")
    prepared = [_prepare(s) for s in sources]
    _check_overlap(prepared)
    lo = np.min([p.lo for p in prepared], axis=0)
    hi = np.max([p.hi for p in prepared], axis=0)
    grid = VoxelGrid.covering(lo, hi, voxel_size_m, str(sources[0].path))
    tasks = _tasks(prepared, grid, chunk_points)
    ex = executor if executor is not None else LocalExecutor(workers=0)
    pending: list[VoxelSums] = []
    rows, limit = 0, MERGE_ROWS
    results = ex.map(
        _fuse_task, tasks, describe=lambda t: f"{t.source.path} [{t.start}, {t.start + t.count})"
    )
    for part in track(results, desc="fuse", total=len(tasks), unit="chunk"):
        pending.append(part)
        rows += len(part)
        if rows > limit and len(pending) > 1:
            pending = [merge(pending)]
            rows = len(pending[0])
            limit = max(MERGE_ROWS, 2 * rows)
    sums = merge(pending)
    sums, level = coarsen(sums, coarse_factor, dense_min_points)
    crs = next((p.crs for p in prepared if p.crs), None)
    return FuseResult(
        finalise(sums, grid, level),
        grid,
        [p.source for p in prepared],
        [p.points for p in prepared],
        crs,
    )
