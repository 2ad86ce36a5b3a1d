"""LAS / LAZ reading and writing through laspy (+ lazrs for LAZ), whole or in chunks.

Coordinates in a :class:`Cloud` are absolute float64 (``X * scale + offset``); the file's scale
and offset travel in ``Cloud.scale`` / ``Cloud.offset`` so that a round-trip re-quantises to the
same integers. Every LAS dimension other than X, Y, Z and colour becomes ``Cloud.attributes``
under its laspy name; extra-bytes dimensions likewise. Colours are 16-bit in LAS and 8-bit in a
Cloud: reading keeps the high byte (or the value itself when the file stores 8-bit values),
writing multiplies by 257. The CRS is read from the WKT VLR (or, with pyproj, from GeoTIFF keys)
and written as a WKT VLR; all other VLRs are carried through ``Cloud.meta["las_vlrs"]``.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import laspy
import numpy as np
from numpy.typing import ArrayLike, DTypeLike

from fusion.atomic import temp_name
from fusion.errors import InputError
from fusion.io._common import to_uint8_colour
from fusion.io._las_header import RawLasHeader, read_raw_header
from fusion.io._registry import register_reader, register_writer
from fusion.types import Cloud

log = logging.getLogger(__name__)

_XYZ = ("X", "Y", "Z")
_RGB = ("red", "green", "blue")
_WKT_USER_ID = "LASF_Projection"
_WKT_RECORD_ID = 2112
_EXTRA_BYTES_RECORD_ID = 4
DEFAULT_SCALE_M = 0.001
"""Default coordinate quantum for new files: 1 mm."""


@dataclass(frozen=True)
class LasInfo:
    """What a LAS/LAZ header says, read without touching the points.

    Attributes:
        path: the file.
        point_count: number of point records.
        point_format: LAS point data record format id (0–10).
        version: LAS version, e.g. ``"1.4"``.
        scale: (3,) coordinate quantum per axis.
        offset: (3,) coordinate offset per axis.
        mins: (3,) header minimum coordinates.
        maxs: (3,) header maximum coordinates.
        compressed: whether the points are LAZ-compressed.
        offset_to_point_data: byte offset of the first point record.
        point_record_length: bytes per point record (uncompressed size).
        crs_wkt: the CRS as WKT when the file carries one.
        extra_dims: names of the extra-bytes dimensions.
    """

    path: Path
    point_count: int
    point_format: int
    version: str
    scale: np.ndarray
    offset: np.ndarray
    mins: np.ndarray
    maxs: np.ndarray
    compressed: bool
    offset_to_point_data: int
    point_record_length: int
    crs_wkt: str | None
    extra_dims: tuple[str, ...]


def open_las_reader(
    path: Path,
    selection: laspy.DecompressionSelection | None = None,
    backends: tuple[laspy.LazBackend, ...] | None = None,
) -> laspy.LasReader:
    """Open with laspy after the strict header check (which laspy's own parsing lacks).

    ``selection`` limits LAZ decompression to some fields (LAS 1.4 point formats 6–10 store
    fields in separately compressed layers, so skipping them saves most of the work).
    """
    if not path.exists():
        raise InputError(path, "file does not exist")
    read_raw_header(path)
    kwargs: dict[str, Any] = {}
    if selection is not None:
        kwargs["decompression_selection"] = selection
    try:
        return laspy.open(path, mode="r", laz_backend=backends or laz_backends(), **kwargs)
    except _PASS_THROUGH:
        raise
    except BaseException as exc:  # lazrs raises a Rust PanicException (a BaseException)
        raise InputError(path, f"not a readable LAS/LAZ file: {exc}", field="header") from exc


_PASS_THROUGH = (KeyboardInterrupt, SystemExit, GeneratorExit, InputError, MemoryError)


_FORKED = False


def _mark_forked() -> None:
    global _FORKED
    _FORKED = True


os.register_at_fork(after_in_child=_mark_forked)


def laz_backends() -> tuple[laspy.LazBackend, ...]:
    """Available LAZ backends, best first. In a forked worker the multi-threaded lazrs backend
    is left out: its thread pool, once started in the parent, does not survive a fork and a
    child that uses it waits forever (parallelism there comes from the workers)."""
    backends = tuple(laspy.LazBackend.detect_available())
    if _FORKED:
        backends = tuple(b for b in backends if b is not laspy.LazBackend.LazrsParallel)
    return backends


def _crs_wkt(header: laspy.LasHeader) -> str | None:
    for vlr in list(header.vlrs) + list(getattr(header, "evlrs", None) or []):
        if vlr.user_id == _WKT_USER_ID and vlr.record_id == _WKT_RECORD_ID:
            raw = getattr(vlr, "string", None)
            if raw is None:
                raw = vlr.record_data_bytes() if hasattr(vlr, "record_data_bytes") else b""
            text = raw.decode("utf-8", "replace") if isinstance(raw, bytes) else str(raw)
            return text.rstrip("\x00").strip() or None
    try:
        crs = header.parse_crs()
    except Exception:  # pyproj missing or unparsable keys: the raw VLRs still round-trip
        return None
    return None if crs is None else str(crs.to_wkt())


def las_info(path: str | os.PathLike[str]) -> LasInfo:
    """Read and validate a LAS/LAZ header.

    Raises:
        InputError: missing file, unreadable header, or a header that disagrees with the file.
    """
    p = Path(path)
    with open_las_reader(p) as reader:
        h = reader.header
        return LasInfo(
            path=p,
            point_count=int(h.point_count),
            point_format=int(h.point_format.id),
            version=str(h.version),
            scale=np.asarray(h.scales, dtype=np.float64),
            offset=np.asarray(h.offsets, dtype=np.float64),
            mins=np.asarray(h.mins, dtype=np.float64),
            maxs=np.asarray(h.maxs, dtype=np.float64),
            compressed=bool(h.are_points_compressed),
            offset_to_point_data=int(h.offset_to_point_data),
            point_record_length=int(h.point_format.size),
            crs_wkt=_crs_wkt(h),
            extra_dims=tuple(h.point_format.extra_dimension_names),
        )


def _records_to_cloud(
    path: Path, points: laspy.ScaleAwarePointRecord, header: laspy.LasHeader, crs: str | None
) -> Cloud:
    xyz = np.empty((len(points), 3), dtype=np.float64)
    for i, dim in enumerate(_XYZ):
        xyz[:, i] = np.asarray(points[dim], dtype=np.float64) * header.scales[i] + header.offsets[i]
    names = list(header.point_format.dimension_names)
    rgb = None
    if all(c in names for c in _RGB):
        rgb = to_uint8_colour([np.asarray(points[c]) for c in _RGB])
    attributes: dict[str, np.ndarray] = {}
    for name in names:
        if name in _XYZ or name in _RGB:
            continue
        values = np.asarray(points[name])
        if values.ndim != 1:  # multi-element extra bytes (e.g. 3-vectors): split per component
            for k in range(values.shape[1]):
                attributes[f"{name}_{k}"] = np.ascontiguousarray(values[:, k])
            continue
        attributes[name] = np.ascontiguousarray(values)
    if not np.all(np.isfinite(xyz)):
        raise InputError(path, "non-finite coordinates", field="points.xyz", expected="finite")
    return Cloud(
        xyz=xyz,
        rgb=rgb,
        attributes=attributes,
        crs=crs,
        offset=np.asarray(header.offsets, dtype=np.float64),
        scale=np.asarray(header.scales, dtype=np.float64),
        meta=_header_meta(header),
    )


def _header_meta(header: laspy.LasHeader) -> dict[str, Any]:
    vlrs = [
        v
        for v in header.vlrs
        if not (v.user_id == "LASF_Spec" and v.record_id == _EXTRA_BYTES_RECORD_ID)
        and not (v.user_id == _WKT_USER_ID and v.record_id == _WKT_RECORD_ID)
    ]
    extra = {
        name: header.point_format.dimension_by_name(name).dtype
        for name in header.point_format.extra_dimension_names
    }
    return {
        "las_point_format": int(header.point_format.id),
        "las_version": str(header.version),
        "las_vlrs": vlrs,
        "las_extra_dims": extra,
    }


def read_las(path: str | os.PathLike[str], **_: Any) -> Cloud:
    """Read a whole LAS/LAZ file into a Cloud (absolute float64 coordinates).

    Use :func:`iter_las_chunks` for files that may not fit in memory.

    Raises:
        InputError: missing, truncated or malformed file.
    """
    p = Path(path)
    parts = list(iter_las_chunks(p, chunk_points=max(1, las_info(p).point_count)))
    if not parts:
        with open_las_reader(p) as reader:
            header = reader.header
            empty = Cloud(
                xyz=np.empty((0, 3)),
                crs=_crs_wkt(header),
                offset=np.asarray(header.offsets),
                scale=np.asarray(header.scales),
                meta=_header_meta(header),
            )
            return empty
    return parts[0] if len(parts) == 1 else Cloud.concat(parts)


def iter_las_chunks(path: str | os.PathLike[str], chunk_points: int = 1_000_000) -> Iterator[Cloud]:
    """Yield the points of a LAS/LAZ file as Clouds of at most ``chunk_points`` points.

    Memory stays bounded by the chunk size. The concatenation of the chunks equals
    :func:`read_las`.

    Raises:
        InputError: missing, truncated or malformed file (raised at the chunk where it shows).
    """
    if chunk_points <= 0:
        raise ValueError(f"chunk_points must be positive, got {chunk_points}")
    p = Path(path)
    with open_las_reader(p) as reader:
        crs = _crs_wkt(reader.header)
        for points in iter_records(p, reader, chunk_points):
            yield _records_to_cloud(p, points, reader.header, crs)


def iter_records(
    path: Path, reader: laspy.LasReader, chunk_points: int
) -> Iterator[laspy.ScaleAwarePointRecord]:
    """Yield the point records of an open reader, at most ``chunk_points`` at a time.

    A failure inside the decoder (truncated or corrupt point data) is the file's fault and
    becomes an :class:`InputError` naming it; errors raised by the caller's own processing of a
    chunk are not touched, since they happen outside this generator.
    """
    remaining = int(reader.header.point_count)
    while remaining > 0:
        want = min(chunk_points, remaining)
        try:
            points = reader.read_points(want)
        except _PASS_THROUGH:
            raise
        except BaseException as exc:  # lazrs raises a Rust PanicException (a BaseException)
            raise InputError(
                path, f"could not read points: {exc}", field="points", expected="valid point data"
            ) from exc
        if len(points) == 0:
            raise InputError(
                path,
                f"file ended with {remaining} of {reader.header.point_count} points unread",
                field="header.point_count",
            )
        remaining -= len(points)
        yield points


def _wkt_vlr(wkt: str) -> laspy.VLR:
    return laspy.VLR(
        user_id=_WKT_USER_ID,
        record_id=_WKT_RECORD_ID,
        description="OGC COORDINATE SYSTEM WKT",
        record_data=wkt.encode("utf-8") + b"\x00",
    )


def _default_point_format(has_rgb: bool) -> int:
    return 7 if has_rgb else 6


class LasChunkWriter:
    """Write a LAS/LAZ file chunk by chunk, atomically (temp name, renamed on success).

    Args:
        path: output path; ``.laz`` compresses with lazrs.
        point_format: LAS point format id (default 7 with colour, else 6; LAS 1.4).
        scale: (3,) coordinate quantum in metres (default 1 mm).
        offset: (3,) coordinate offset; choose it near the data (e.g. its minimum) so that
            ``(x - offset) / scale`` fits in int32.
        crs_wkt: CRS to record as a WKT VLR.
        extra_dims: name → numpy dtype of each extra-bytes dimension to create.
        vlrs: further VLRs to carry (e.g. from ``Cloud.meta["las_vlrs"]``).
        version: LAS version string.

    Every chunk written is a :class:`Cloud` with absolute coordinates; its attributes named
    like LAS standard dimensions or declared extra dims are stored, others are ignored with a
    warning once.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        point_format: int | None = None,
        has_rgb: bool = True,
        scale: ArrayLike = (DEFAULT_SCALE_M,) * 3,
        offset: ArrayLike = (0.0, 0.0, 0.0),
        crs_wkt: str | None = None,
        extra_dims: Mapping[str, DTypeLike] | None = None,
        vlrs: Sequence[laspy.VLR] = (),
        version: str = "1.4",
    ) -> None:
        self.path = Path(path)
        fmt = _default_point_format(has_rgb) if point_format is None else int(point_format)
        if fmt >= 6 and version < "1.4":
            version = "1.4"
        header = laspy.LasHeader(point_format=fmt, version=version)
        header.scales = np.asarray(scale, dtype=np.float64)
        header.offsets = np.asarray(offset, dtype=np.float64)
        if np.any(header.scales <= 0) or not np.all(np.isfinite(header.offsets)):
            raise ValueError(f"invalid LAS scale {header.scales} or offset {header.offsets}")
        for name, dtype in (extra_dims or {}).items():
            header.add_extra_dim(laspy.ExtraBytesParams(name=name, type=np.dtype(dtype)))
        for vlr in vlrs:
            header.vlrs.append(vlr)
        if crs_wkt:
            header.vlrs.append(_wkt_vlr(crs_wkt))
            if hasattr(header, "global_encoding") and header.version.minor >= 4:
                header.global_encoding.wkt = True
        self.header = header
        self._dims = set(header.point_format.dimension_names)
        self._warned: set[str] = set()
        self._tmp = temp_name(self.path)
        self._writer: laspy.LasWriter | None = None
        self.points_written = 0

    def __enter__(self) -> LasChunkWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        compress = self.path.suffix.lower() == ".laz"
        self._writer = laspy.open(
            self._tmp,
            mode="w",
            header=self.header,
            do_compress=compress,
            laz_backend=laz_backends() if compress else None,
        )
        return self

    def write(self, cloud: Cloud) -> None:
        """Append the points of ``cloud`` (absolute coordinates)."""
        if self._writer is None:
            raise RuntimeError("LasChunkWriter.write() outside of its `with` block")
        n = len(cloud)
        if n == 0:
            return
        h = self.header
        rec = laspy.ScaleAwarePointRecord.zeros(n, header=h)
        q = np.round((cloud.xyz - h.offsets) / h.scales)
        if np.any(np.abs(q) > np.iinfo(np.int32).max) or not np.all(np.isfinite(q)):
            raise ValueError(
                f"{self.path}: coordinates do not fit LAS int32 with scale {h.scales.tolist()} "
                f"and offset {h.offsets.tolist()}; choose an offset near the data"
            )
        for i, dim in enumerate(_XYZ):
            rec[dim] = q[:, i].astype(np.int32)
        if cloud.rgb is not None and "red" in self._dims:
            rgb16 = cloud.rgb.astype(np.uint16) * 257
            for i, c in enumerate(_RGB):
                rec[c] = rgb16[:, i]
        for name, values in cloud.attributes.items():
            if name in self._dims and name not in _XYZ and name not in _RGB:
                rec[name] = values
            elif name not in self._warned:
                self._warned.add(name)
                log.warning("%s: attribute %r has no LAS dimension; not written", self.path, name)
        self._writer.write_points(rec)
        self.points_written += n

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        writer, self._writer = self._writer, None
        try:
            if writer is not None:
                writer.close()
        finally:
            if exc_type is None:
                os.replace(self._tmp, self.path)
            else:
                self._tmp.unlink(missing_ok=True)


def writer_for_cloud(
    path: str | os.PathLike[str], cloud: Cloud, **overrides: Any
) -> LasChunkWriter:
    """A :class:`LasChunkWriter` configured from a Cloud's scale, offset, CRS and LAS metadata.

    Attributes of ``cloud`` that are not LAS standard dimensions become extra dims.
    """
    meta = cloud.meta
    has_rgb = cloud.rgb is not None
    fmt = overrides.pop("point_format", meta.get("las_point_format"))
    if fmt is not None and has_rgb and "red" not in laspy.PointFormat(int(fmt)).dimension_names:
        fmt = None  # the old format cannot hold colour: pick one that can
    standard = set(
        laspy.PointFormat(
            fmt if fmt is not None else _default_point_format(has_rgb)
        ).dimension_names
    )
    extra: dict[str, Any] = dict(meta.get("las_extra_dims", {}))
    for name, values in cloud.attributes.items():
        if name not in standard and name not in extra:
            dtype = np.asarray(values).dtype
            extra[name] = np.uint8 if dtype == np.bool_ else dtype
    offset = cloud.offset
    if offset is None:
        offset = np.floor(cloud.xyz.min(axis=0)) if len(cloud) else np.zeros(3)
    kwargs: dict[str, Any] = {
        "point_format": fmt,
        "has_rgb": has_rgb,
        "scale": cloud.scale if cloud.scale is not None else (DEFAULT_SCALE_M,) * 3,
        "offset": offset,
        "crs_wkt": cloud.crs,
        "extra_dims": extra,
        "vlrs": meta.get("las_vlrs", ()),
        "version": meta.get("las_version", "1.4"),
    }
    kwargs.update(overrides)
    return LasChunkWriter(path, **kwargs)


def write_las(path: str | os.PathLike[str], cloud: Cloud, **overrides: Any) -> None:
    """Write a whole Cloud as LAS/LAZ (atomically), keeping its LAS metadata when present."""
    with writer_for_cloud(path, cloud, **overrides) as w:
        w.write(cloud)


register_reader("las", read_las)
register_reader("laz", read_las)
register_writer("las", write_las)
register_writer("laz", write_las)


# --------------------------------------------------------------------------- index-range access


def _checked_range(p: Path, start: int, count: int) -> RawLasHeader:
    raw = read_raw_header(p)
    if start < 0 or count < 0 or start + count > raw.point_count:
        raise InputError(
            p,
            f"point range [{start}, {start + count}) is outside the file's "
            f"{raw.point_count} points",
            field="points",
        )
    return raw


def raw_record_dtype(record_length: int) -> np.dtype:
    """A structured dtype exposing the int32 ``X, Y, Z`` of LAS point records of any format.

    Every LAS point format starts with X, Y, Z as little-endian int32 at bytes 0, 4, 8.
    """
    return np.dtype(
        {
            "names": ["X", "Y", "Z"],
            "formats": ["<i4"] * 3,
            "offsets": [0, 4, 8],
            "itemsize": record_length,
        }
    )


def read_xyz_range(path: str | os.PathLike[str], start: int, count: int) -> np.ndarray:
    """The raw integer coordinates of points ``[start, start + count)`` as a (3, n) int32 array
    (one contiguous row per axis).

    Uncompressed LAS is memory-mapped (only the requested records are touched); LAZ is seeked
    to the chunk holding ``start`` through its chunk table and decompressed from there.
    Multiply by the header scale and add the offset for coordinates.

    Raises:
        InputError: malformed file or a range outside the file's points.
    """
    p = Path(path)
    raw = _checked_range(p, start, count)
    if not raw.compressed:
        mm = np.memmap(
            p,
            dtype=raw_record_dtype(raw.record_length),
            mode="r",
            offset=raw.offset_to_point_data,
            shape=(raw.point_count,),
        )
        block = mm[start : start + count]
        out = np.empty((3, count), dtype=np.int32)
        out[0] = block["X"]
        out[1] = block["Y"]
        out[2] = block["Z"]
        del mm
        return out
    xyz_only = laspy.DecompressionSelection.XY_RETURNS_CHANNEL | laspy.DecompressionSelection.Z
    # One decompression thread per worker: the executor already runs one worker per core.
    records = read_records_range(
        p, start, count, selection=xyz_only, backends=(laspy.LazBackend.Lazrs,)
    )
    return np.stack([records["X"], records["Y"], records["Z"]]).astype(np.int32)


def read_records_range(
    path: str | os.PathLike[str],
    start: int,
    count: int,
    *,
    selection: laspy.DecompressionSelection | None = None,
    backends: tuple[laspy.LazBackend, ...] | None = None,
) -> np.ndarray:
    """Points ``[start, start + count)`` as laspy's structured record array (every field;
    with a LAZ ``selection``, fields outside it are left zero).

    Raises:
        InputError: malformed file, corrupt compressed data, or a range outside the file.
    """
    p = Path(path)
    _checked_range(p, start, count)
    with open_las_reader(p, selection, backends) as reader:
        try:
            if start:
                reader.seek(start)
            points = reader.read_points(count)
        except _PASS_THROUGH:
            raise
        except BaseException as exc:
            raise InputError(
                p, f"could not read points [{start}, {start + count}): {exc}", field="points"
            ) from exc
    if len(points) != count:
        raise InputError(
            p, f"expected {count} points from index {start}, read {len(points)}", field="points"
        )
    return np.asarray(points.array)


def chunk_ranges(point_count: int, chunk_points: int) -> list[tuple[int, int]]:
    """Split ``point_count`` points into consecutive ``(start, count)`` ranges."""
    if chunk_points <= 0:
        raise ValueError(f"chunk_points must be positive, got {chunk_points}")
    return [(s, min(chunk_points, point_count - s)) for s in range(0, point_count, chunk_points)]
