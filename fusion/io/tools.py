"""Whole-file tools: `fusion info` and `fusion convert`, and point counts for memory plans."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fusion.errors import ConfigError, InputError
from fusion.io import cloud_format, read_cloud, write_cloud
from fusion.io.las import iter_las_chunks, las_info, writer_for_cloud
from fusion.progress import track


def describe_cloud(path: Path) -> dict[str, Any]:
    """JSON-ready facts of a point-cloud file: a LAS/LAZ header (read without the points), or
    the count, bounds and fields of another format (read whole).

    Raises:
        InputError: missing, unknown or malformed file.
    """
    fmt = cloud_format(path)
    info: dict[str, Any] = {"file": str(path), "format": fmt}
    if fmt in ("las", "laz"):
        h = las_info(path)
        crs = h.crs_wkt[:80] + "..." if h.crs_wkt and len(h.crs_wkt) > 80 else h.crs_wkt
        return info | {
            "points": h.point_count,
            "point_format": h.point_format,
            "version": h.version,
            "scale": h.scale.tolist(),
            "offset": h.offset.tolist(),
            "mins": h.mins.tolist(),
            "maxs": h.maxs.tolist(),
            "compressed": h.compressed,
            "extra_dims": list(h.extra_dims),
            "crs": crs,
        }
    cloud = read_cloud(path)
    return info | {
        "points": len(cloud),
        "mins": cloud.xyz.min(axis=0).tolist() if len(cloud) else None,
        "maxs": cloud.xyz.max(axis=0).tolist() if len(cloud) else None,
        "colours": cloud.rgb is not None,
        "normals": cloud.normals is not None,
        "attributes": sorted(cloud.attributes),
    }


def convert_cloud(src: Path, dst: Path, chunk_points: int) -> Path:
    """Write ``src`` in the format of ``dst``'s extension: LAS/LAZ to LAS/LAZ streamed in
    chunks of ``chunk_points`` (every field kept), anything else read whole.

    Raises:
        ConfigError: ``dst`` is ``src``. InputError: unreadable or empty input.
    """
    if src.resolve() == dst.resolve():
        raise ConfigError("input and output are the same file; inputs are never modified")
    if cloud_format(src) not in ("las", "laz") or dst.suffix.lower() not in (".las", ".laz"):
        return write_cloud(dst, read_cloud(src))
    chunks = iter_las_chunks(src, chunk_points)
    first = next(chunks, None)
    if first is None:
        raise InputError(src, "has no points to convert", field="points")
    with writer_for_cloud(dst, first) as w:
        w.write(first)
        for chunk in track(chunks, desc="convert", unit="chunk"):
            w.write(chunk)
    return dst


def cloud_points(path: Path) -> int:
    """The number of points of a cloud file: the LAS/LAZ header's count, else an upper bound
    from the file size (12 bytes a point: three float32)."""
    if path.suffix.lower() in (".las", ".laz"):
        return int(las_info(path).point_count)
    return max(path.stat().st_size // 12, 1)


def whole_cloud_bytes(path: Path, bytes_per_point: int = 100) -> int:
    """Memory of a cloud read whole (xyz float64, colour, a few attributes, temporaries)."""
    return cloud_points(path) * bytes_per_point
