"""Simulated terrestrial laser scanning: spherical ray patterns cast from stations, streamed.

Each station sweeps ``n_azimuth`` vertical columns of ``n_elevation`` rays (ray ``i`` is column
``i // n_elevation``, row ``i % n_elevation``). Rays are cast in chunks of at most
``lidar.chunk_rays``; range noise and dropouts are drawn per ray index from a counter-based hash
(:mod:`fusion.synth._random`), so the points do not depend on the chunk size. Rays are cast in
the lidar_local frame (float32 is exact enough there); the georeferenced offset is added in
float64 when a chunk becomes a :class:`Cloud`.

Point attributes: ``intensity`` (uint16, texture brightness × incidence), ``classification``
(uint8: 1 object, 2 floor/ground, 6 walls/ceiling), ``object_id`` (uint16: 0 building, 1.. the
objects in spec order), ``scanner_id`` (uint8, station index), ``gps_time`` (float64 s),
``return_number`` / ``number_of_returns`` (uint8, single returns).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm.auto import tqdm

from fusion.optional import optional_import
from fusion.synth._random import STREAM_LIDAR, hash_normal, hash_uniform
from fusion.synth.spec import LidarSpec, SceneSpec
from fusion.synth.texture import luma
from fusion.synth.world import SyntheticWorld, build_world
from fusion.types import Cloud

log = logging.getLogger(__name__)

LAS_SCALE = (0.001, 0.001, 0.001)
"""Coordinate quantum of the written LAS/LAZ file, m."""
EXTRA_DIMS: dict[str, type[np.generic]] = {"object_id": np.uint16, "scanner_id": np.uint8}
"""Extra-bytes dimensions of the written LAS/LAZ file."""
_PULSE_RATE_HZ = 1.0e6
_STATION_TIME_S = 1000.0
_PILOT_RESOLUTION_DEG = 1.0


@dataclass(frozen=True)
class ScanPattern:
    """The spherical ray pattern of one station.

    Attributes:
        n_azimuth: columns over 360°.
        n_elevation: rays per column between the elevation limits.
        elevation_min_deg: lower elevation limit, degrees.
        elevation_max_deg: upper elevation limit, degrees.
    """

    n_azimuth: int
    n_elevation: int
    elevation_min_deg: float
    elevation_max_deg: float

    @property
    def n_rays(self) -> int:
        """Rays per station."""
        return self.n_azimuth * self.n_elevation

    def directions(self, index: NDArray[np.integer]) -> NDArray[np.float64]:
        """Unit directions (N, 3), lidar_local frame, of the rays with indices ``index`` (N,)."""
        i = np.asarray(index, dtype=np.int64)
        az = (i // self.n_elevation) * (2.0 * math.pi / self.n_azimuth)
        span = math.radians(self.elevation_max_deg - self.elevation_min_deg)
        el = math.radians(self.elevation_min_deg) + (i % self.n_elevation + 0.5) * (
            span / self.n_elevation
        )
        cos_el = np.cos(el)
        return np.stack([cos_el * np.cos(az), cos_el * np.sin(az), np.sin(el)], axis=1)


def scan_pattern(lidar: LidarSpec, resolution_deg: float) -> ScanPattern:
    """The pattern of ``lidar`` at an angular step of ``resolution_deg`` degrees."""
    if not resolution_deg > 0:
        raise ValueError(f"resolution_deg must be positive, got {resolution_deg}")
    span = lidar.elevation_max_deg - lidar.elevation_min_deg
    return ScanPattern(
        n_azimuth=max(1, round(360.0 / resolution_deg)),
        n_elevation=max(1, round(span / resolution_deg)),
        elevation_min_deg=lidar.elevation_min_deg,
        elevation_max_deg=lidar.elevation_max_deg,
    )


def station_origins(world: SyntheticWorld) -> NDArray[np.float64]:
    """(S, 3) scanner centres in the lidar_local frame, m."""
    R = world.geometry.R_local_building
    pos = np.array([s.position for s in world.spec.lidar.stations], dtype=np.float64)
    return pos @ R.T


@lru_cache(maxsize=8)
def crs_wkt(epsg: int) -> str:
    """WKT of an EPSG code (needs pyproj, the ``geo`` extra)."""
    pyproj = optional_import("pyproj", "geo", "writing a CRS into the LiDAR file")
    return str(pyproj.CRS.from_epsg(epsg).to_wkt())


def _world(scene: SceneSpec | SyntheticWorld) -> SyntheticWorld:
    return scene if isinstance(scene, SyntheticWorld) else build_world(scene)


def _cast_chunk(
    world: SyntheticWorld,
    station: int,
    origin: NDArray[np.float64],
    pattern: ScanPattern,
    start: int,
    stop: int,
    crs: str | None,
) -> Cloud:
    """Cast rays ``start..stop`` of one station; returns the returns as a Cloud."""
    spec = world.spec
    lidar = spec.lidar
    index = np.arange(start, stop, dtype=np.int64)
    dirs = pattern.directions(index)
    hits = world.caster.cast(origin, dirs)
    t = hits.t.astype(np.float64)
    keys = (STREAM_LIDAR, station)
    keep = hits.hit & (t >= lidar.min_range) & (t <= lidar.max_range)
    if lidar.dropout > 0:
        keep &= hash_uniform(spec.seed, (*keys, 1), index) >= lidar.dropout
    sel = np.flatnonzero(keep)
    dirs, t, part = dirs[sel], t[sel], hits.part[sel]
    if lidar.range_noise_sigma > 0:
        t = t + lidar.range_noise_sigma * hash_normal(spec.seed, (*keys, 2), index[sel])
    xyz_local = origin + t[:, None] * dirs
    surface = origin + hits.t[sel].astype(np.float64)[:, None] * dirs
    rgb = world.texture.colour(surface, part)
    lum = luma(rgb)
    normal = hits.normal[sel].astype(np.float64)
    cos_inc = np.abs(
        normal[:, 0] * dirs[:, 0] + normal[:, 1] * dirs[:, 1] + normal[:, 2] * dirs[:, 2]
    )
    intensity = np.clip(lum * (0.25 + 0.75 * cos_inc), 0.0, 1.0) * 65535.0
    n = len(sel)
    attributes: dict[str, np.ndarray] = {
        "intensity": np.round(intensity).astype(np.uint16),
        "classification": world.part_classification[part],
        "object_id": world.part_object_id[part],
        "scanner_id": np.full(n, station, dtype=np.uint8),
        "gps_time": station * _STATION_TIME_S + index[sel] / _PULSE_RATE_HZ,
        "return_number": np.ones(n, dtype=np.uint8),
        "number_of_returns": np.ones(n, dtype=np.uint8),
    }
    return Cloud(
        xyz=xyz_local + world.offset,
        rgb=np.round(rgb * 255.0).astype(np.uint8) if lidar.rgb else None,
        attributes=attributes,
        crs=crs,
        offset=world.offset,
        scale=np.asarray(LAS_SCALE),
        meta={"las_point_format": 7 if lidar.rgb else 6},
    )


def _iter_chunks(
    world: SyntheticWorld, resolution_deg: float, chunk_rays: int, progress: bool
) -> Iterator[Cloud]:
    lidar = world.spec.lidar
    pattern = scan_pattern(lidar, resolution_deg)
    origins = station_origins(world)
    epsg = world.spec.georef.epsg
    crs = crs_wkt(epsg) if epsg is not None else None
    total = pattern.n_rays * len(origins)
    with tqdm(
        total=total, desc="LiDAR", unit="ray", unit_scale=True, disable=not progress, leave=False
    ) as bar:
        for s, origin in enumerate(origins):
            for start in range(0, pattern.n_rays, chunk_rays):
                stop = min(start + chunk_rays, pattern.n_rays)
                yield _cast_chunk(world, s, origin, pattern, start, stop, crs)
                bar.update(stop - start)


def resolution_for_point_count(scene: SceneSpec | SyntheticWorld, n_points: int) -> float:
    """The angular step (degrees) at which the scan has about ``n_points`` points.

    A pilot scan at 1° measures each station's share of rays that return; the step is then
    solved from the pattern's ray count (to within a few per cent of ``n_points``).
    """
    if n_points <= 0:
        raise ValueError(f"n_points must be positive, got {n_points}")
    world = _world(scene)
    lidar = world.spec.lidar
    pilot = scan_pattern(lidar, _PILOT_RESOLUTION_DEG)
    returned = sum(len(c) for c in _iter_chunks(world, _PILOT_RESOLUTION_DEG, 4_000_000, False))
    share = returned / (pilot.n_rays * len(lidar.stations))
    if share <= 0:
        raise ValueError("no ray of the pilot scan returns: check the stations and ranges")
    span = lidar.elevation_max_deg - lidar.elevation_min_deg
    res = math.sqrt(360.0 * span * share * len(lidar.stations) / n_points)
    for _ in range(3):  # correct for the rounding of the pattern's ray counts
        expected = scan_pattern(lidar, res).n_rays * len(lidar.stations) * share
        res *= math.sqrt(expected / n_points)
    return res


def scan_resolution(scene: SceneSpec | SyntheticWorld) -> float:
    """The angular step (degrees) the scan uses: from ``target_points`` when that is set."""
    world = _world(scene)
    lidar = world.spec.lidar
    if lidar.target_points is not None:
        return resolution_for_point_count(world, lidar.target_points)
    return lidar.angular_resolution_deg


def with_point_count(spec: SceneSpec, n_points: int) -> SceneSpec:
    """A copy of ``spec`` whose LiDAR scan has about ``n_points`` points."""
    lidar = spec.lidar.model_copy(update={"target_points": n_points})
    return spec.model_copy(update={"lidar": lidar})


def iter_lidar_chunks(
    scene: SceneSpec | SyntheticWorld,
    *,
    chunk_rays: int | None = None,
    resolution_deg: float | None = None,
    progress: bool = False,
) -> Iterator[Cloud]:
    """Stream the scan as Clouds, station by station, one per chunk of rays.

    Args:
        scene: the spec (the world is built from it) or an already built world.
        chunk_rays: rays per chunk (default ``lidar.chunk_rays``); the points do not depend on
            it, only how they are split.
        resolution_deg: angular step; default :func:`scan_resolution`.
        progress: show a progress bar.

    Yields:
        Clouds with absolute float64 coordinates (lidar_local + ``georef.offset``, m), the
        attributes listed in the module docstring, ``offset``/``scale``/``crs`` of the file to
        write. Memory is bounded by the chunk size.
    """
    world = _world(scene)
    rays = world.spec.lidar.chunk_rays if chunk_rays is None else chunk_rays
    if rays <= 0:
        raise ValueError(f"chunk_rays must be positive, got {rays}")
    res = scan_resolution(world) if resolution_deg is None else resolution_deg
    yield from _iter_chunks(world, res, rays, progress)


@dataclass
class LidarStats:
    """What a written scan holds.

    Attributes:
        path: the LAS/LAZ file.
        points: points written.
        rays: rays cast.
        resolution_deg: angular step used.
        station_points: points per station.
        object_points: points per object_id (0 = building/ground).
    """

    path: Path
    points: int
    rays: int
    resolution_deg: float
    station_points: list[int] = field(default_factory=list)
    object_points: dict[int, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (file name only)."""
        return {
            "file": self.path.name,
            "points": self.points,
            "rays": self.rays,
            "angular_resolution_deg": self.resolution_deg,
            "station_points": list(self.station_points),
            "object_points": {str(k): v for k, v in sorted(self.object_points.items())},
        }


def write_lidar(
    scene: SceneSpec | SyntheticWorld, path: str | Path, *, progress: bool = False
) -> LidarStats:
    """Scan the scene and stream the points to a LAS/LAZ file (atomically).

    The file has point format 6 (7 with ``lidar.rgb``), scale 1 mm, offset ``georef.offset``,
    the CRS of ``georef.epsg`` as WKT and the extra dims ``object_id`` (uint16) and
    ``scanner_id`` (uint8).
    """
    from fusion.io.las import LasChunkWriter

    world = _world(scene)
    lidar = world.spec.lidar
    res = scan_resolution(world)
    pattern = scan_pattern(lidar, res)
    epsg = world.spec.georef.epsg
    stats = LidarStats(
        Path(path), 0, pattern.n_rays * len(lidar.stations), res, [0] * len(lidar.stations)
    )
    with LasChunkWriter(
        path,
        point_format=7 if lidar.rgb else 6,
        scale=LAS_SCALE,
        offset=world.offset,
        crs_wkt=crs_wkt(epsg) if epsg is not None else None,
        extra_dims=EXTRA_DIMS,
    ) as writer:
        for chunk in _iter_chunks(world, res, lidar.chunk_rays, progress):
            writer.write(chunk)
            stats.points += len(chunk)
            sid = int(chunk.attributes["scanner_id"][0]) if len(chunk) else 0
            stats.station_points[sid] += len(chunk)
            ids, counts = np.unique(chunk.attributes["object_id"], return_counts=True)
            for i, c in zip(ids.tolist(), counts.tolist()):
                stats.object_points[i] = stats.object_points.get(i, 0) + c
    log.info(
        "LiDAR: %d points from %d stations at %.3f° → %s",
        stats.points,
        len(lidar.stations),
        res,
        path,
    )
    return stats
