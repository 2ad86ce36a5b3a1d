"""A strict reader of the LAS public header block and VLR headers, run before laspy.

laspy trusts header counts (a garbage VLR count made it allocate tens of GB); this check reads
only the fixed-size header and walks the VLR headers within their stated region (and, for LAZ,
the laszip VLR, chunk table and chunk headers: :mod:`fusion.io._laz_header`), so a malformed
file is refused in microseconds with an :class:`InputError` naming the field. It also gives the
byte layout (offset to point data, record length) that chunked index-range reading needs.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fusion.errors import InputError
from fusion.io._laz_header import check_laz, find_laszip_vlr

_VLR_HEADER_BYTES = 54
_EVLR_HEADER_BYTES = 60
# Minimum record length of each LAS point format (ASPRS LAS 1.4 R15, table per format).
POINT_FORMAT_MIN_BYTES = {
    0: 20,
    1: 28,
    2: 26,
    3: 34,
    4: 57,
    5: 63,
    6: 30,
    7: 36,
    8: 38,
    9: 59,
    10: 67,
}


@dataclass(frozen=True)
class RawLasHeader:
    """The fields of a LAS header that locate and size the point records.

    Attributes:
        version: (major, minor).
        header_size: bytes of the public header block.
        offset_to_point_data: byte offset of the first point record.
        vlr_count: number of VLRs.
        point_format: point data record format id (compression bits masked off).
        compressed: LAZ (the format id's bit 7 or bit 6 set).
        record_length: bytes per point record.
        point_count: number of point records (64-bit count for LAS 1.4).
        scale: (sx, sy, sz).
        offset: (ox, oy, oz).
        file_size: size of the file in bytes.
    """

    version: tuple[int, int]
    header_size: int
    offset_to_point_data: int
    vlr_count: int
    point_format: int
    compressed: bool
    record_length: int
    point_count: int
    scale: tuple[float, float, float]
    offset: tuple[float, float, float]
    file_size: int


# The public header block, field by field in file order (ASPRS LAS 1.0–1.5), as
# ``(name, struct format)``; each later version appends fields to the earlier ones.
_HEADER_FIELDS: tuple[tuple[int, tuple[tuple[str, str], ...]], ...] = (
    (
        0,
        (
            ("signature", "4s"),
            ("file_source_id", "H"),
            ("global_encoding", "H"),
            ("project_guid", "16s"),
            ("version_major", "B"),
            ("version_minor", "B"),
            ("system_identifier", "32s"),
            ("generating_software", "32s"),
            ("creation_day", "H"),
            ("creation_year", "H"),
            ("header_size", "H"),
            ("offset_to_point_data", "I"),
            ("number_of_vlrs", "I"),
            ("point_format", "B"),
            ("point_record_length", "H"),
            ("legacy_point_count", "I"),
            ("legacy_points_by_return", "5I"),
            ("scale", "3d"),
            ("offset", "3d"),
            ("bounds", "6d"),
        ),
    ),
    (3, (("start_of_waveform_data", "Q"),)),
    (
        4,
        (
            ("start_of_first_evlr", "Q"),
            ("number_of_evlrs", "I"),
            ("point_count", "Q"),
            ("points_by_return", "15Q"),
        ),
    ),
    (5, (("max_gps_time", "d"), ("min_gps_time", "d"), ("gps_time_offset", "H"))),
)
SUPPORTED_MINOR_VERSIONS = range(0, 6)
"""LAS 1.0 to 1.5."""


def _header_bytes(minor: int) -> int:
    """Bytes of the public header block of LAS 1.``minor`` (227, 235, 375, 393)."""
    fmt = "".join(f for since, group in _HEADER_FIELDS if minor >= since for _, f in group)
    return struct.calcsize("<" + fmt)


def _read_fields(head: bytes, minor: int) -> dict[str, Any]:
    """The header's fields by name, read in order up to those of version 1.``minor`` (single
    values unpacked; ``head`` must hold them all)."""
    fields: dict[str, Any] = {}
    pos = 0
    for since, group in _HEADER_FIELDS:
        if minor < since:
            break
        for name, fmt in group:
            values = struct.unpack_from("<" + fmt, head, pos)
            fields[name] = values[0] if len(values) == 1 else values
            pos += struct.calcsize("<" + fmt)
    return fields


def _parse_header(path: Path, head: bytes) -> dict[str, Any]:
    """Read the fields of the public header block, refusing a wrong signature, a truncated
    block or an unsupported version."""
    if head[:4] != b"LASF":
        raise InputError(path, "not a LAS/LAZ file", field="header.signature", expected="'LASF'")
    if len(head) < _header_bytes(0):
        raise InputError(
            path,
            f"header truncated ({len(head)} bytes)",
            field="header",
            expected=f"at least {_header_bytes(0)} bytes",
        )
    fields = _read_fields(head, 0)
    major, minor = fields["version_major"], fields["version_minor"]
    if major != 1 or minor not in SUPPORTED_MINOR_VERSIONS:
        raise InputError(
            path,
            f"unsupported LAS version {major}.{minor}",
            field="header.version",
            expected="1.0 to 1.5",
        )
    if minor >= 4:  # the 64-bit point count and the EVLRs live in the 1.4 part
        need = _header_bytes(minor)
        if len(head) < need or fields["header_size"] < need:
            raise InputError(
                path,
                f"LAS 1.{minor} header of {fields['header_size']} bytes",
                field="header.header_size",
                expected=f"{need} bytes",
            )
        fields = _read_fields(head, minor)
        if fields["point_count"] == 0:
            fields["point_count"] = fields["legacy_point_count"]
    else:
        fields.update(point_count=fields["legacy_point_count"], number_of_evlrs=0)
        fields["start_of_first_evlr"] = 0
    return fields


def read_raw_header(path: Path) -> RawLasHeader:
    """Parse and sanity-check the header and VLR headers of a LAS/LAZ file.

    Raises:
        InputError: not a LAS file, truncated header, counts or sizes inconsistent with the
            file, unknown point format, zero or non-finite scale, non-finite offset.
    """
    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            head = f.read(_header_bytes(SUPPORTED_MINOR_VERSIONS[-1]))
            h = _parse_header(path, head)
            vlrs = _check_vlrs(
                path, f, h["header_size"], h["offset_to_point_data"], h["number_of_vlrs"], size
            )
    except OSError as exc:
        raise InputError(path, f"cannot read file: {exc.strerror or exc}") from exc
    header_size, offset_to_points = h["header_size"], h["offset_to_point_data"]
    if header_size < _header_bytes(0) or header_size > offset_to_points:
        raise InputError(
            path,
            f"header size {header_size} with point data at {offset_to_points}",
            field="header.header_size",
            expected="227..offset_to_point_data",
        )
    if offset_to_points > size:
        raise InputError(
            path,
            f"point data offset {offset_to_points} is past the end of the file ({size} bytes)",
            field="header.offset_to_point_data",
        )
    raw = RawLasHeader(
        version=(h["version_major"], h["version_minor"]),
        header_size=header_size,
        offset_to_point_data=offset_to_points,
        vlr_count=h["number_of_vlrs"],
        point_format=h["point_format"] & 0x3F,
        compressed=bool(h["point_format"] & 0xC0),
        record_length=h["point_record_length"],
        point_count=int(h["point_count"]),
        scale=tuple(float(v) for v in h["scale"]),  # type: ignore[arg-type]
        offset=tuple(float(v) for v in h["offset"]),  # type: ignore[arg-type]
        file_size=size,
    )
    _check_record_and_quanta(path, raw)
    _check_point_data(path, raw, vlrs)
    if h["number_of_evlrs"]:
        points_end = offset_to_points + (
            8 if raw.compressed else raw.point_count * raw.record_length
        )
        _check_evlrs(path, h["start_of_first_evlr"], h["number_of_evlrs"], points_end, size)
    return raw


def _check_record_and_quanta(path: Path, raw: RawLasHeader) -> None:
    """A known point format with a long enough record; finite non-zero scales, finite offsets."""
    fmt = raw.point_format
    if fmt not in POINT_FORMAT_MIN_BYTES:
        raise InputError(
            path, f"unknown point format {fmt}", field="header.point_format", expected="0 to 10"
        )
    if raw.record_length < POINT_FORMAT_MIN_BYTES[fmt]:
        raise InputError(
            path,
            f"point record length {raw.record_length} is too small for point format {fmt}",
            field="header.point_record_length",
            expected=f"at least {POINT_FORMAT_MIN_BYTES[fmt]} bytes",
        )
    for axis, s in zip("xyz", raw.scale, strict=True):
        if not math.isfinite(s) or s == 0.0:
            raise InputError(
                path,
                f"scale {s}",
                field=f"header.scale.{axis}",
                expected="a finite non-zero number",
            )
    for axis, o in zip("xyz", raw.offset, strict=True):
        if not math.isfinite(o):
            raise InputError(
                path, f"offset {o}", field=f"header.offset.{axis}", expected="a finite number"
            )


def _check_point_data(
    path: Path, raw: RawLasHeader, vlrs: list[tuple[bytes, int, int, int]]
) -> None:
    """The point records lie within the file (LAS), or the LAZ chunk table says so (LAZ)."""
    offset_to_points, size = raw.offset_to_point_data, raw.file_size
    if not raw.compressed:
        need = offset_to_points + raw.point_count * raw.record_length
        if need > size:
            raise InputError(
                path,
                f"header says {raw.point_count} points of {raw.record_length} bytes from byte "
                f"{offset_to_points} ({need} bytes) but the file has {size} bytes",
                field="header.point_count",
                expected="point data within the file (truncated file or wrong count)",
            )
    elif raw.point_count > 0 and offset_to_points >= size:
        raise InputError(path, "compressed point data is missing", field="points")
    elif raw.point_count > 0:
        check_laz(
            path,
            find_laszip_vlr(path, vlrs, raw.compressed),
            point_format=raw.point_format,
            record_length=raw.record_length,
            offset_to_points=offset_to_points,
            point_count=raw.point_count,
            size=size,
        )


def _check_vlrs(
    path: Path, f: object, header_size: int, offset_to_points: int, vlr_count: int, size: int
) -> list[tuple[bytes, int, int, int]]:
    """Walk the VLR headers within their region; ``(user_id, record_id, data_offset, length)``
    of each."""
    region = offset_to_points - header_size
    if vlr_count * _VLR_HEADER_BYTES > max(region, 0):
        raise InputError(
            path,
            f"header claims {vlr_count} VLRs but only {max(region, 0)} bytes lie between the "
            f"header and the point data",
            field="header.number_of_vlrs",
            expected=f"at most {max(region, 0) // _VLR_HEADER_BYTES}",
        )
    pos = header_size
    assert hasattr(f, "seek") and hasattr(f, "read")
    found = []
    for i in range(vlr_count):
        f.seek(pos)
        raw = f.read(_VLR_HEADER_BYTES)
        if len(raw) < _VLR_HEADER_BYTES:
            raise InputError(path, f"VLR {i} header truncated", field=f"vlr[{i}]")
        record_id, length = struct.unpack_from("<HH", raw, 18)
        found.append((raw[2:18], record_id, pos + _VLR_HEADER_BYTES, length))
        pos += _VLR_HEADER_BYTES + length
        if pos > offset_to_points or pos > size:
            raise InputError(
                path,
                f"VLR {i} ({length} bytes) runs past the start of the point data "
                f"({offset_to_points})",
                field=f"vlr[{i}].record_length",
                expected="VLRs that end before the point data",
            )
    return found


def _check_evlrs(path: Path, start: int, count: int, points_end: int, size: int) -> None:
    """Walk the LAS 1.4 extended VLR headers within the file (laspy trusts their count and
    loops over a garbage one for as long as it says)."""
    if not points_end <= start <= size or count * _EVLR_HEADER_BYTES > size - start:
        raise InputError(
            path,
            f"{count} extended VLRs from byte {start} do not fit between the end of the point "
            f"data ({points_end}) and the end of the file ({size})",
            field="header.start_of_first_evlr",
            expected="extended VLRs after the point data and within the file",
        )
    pos = start
    try:
        with path.open("rb") as f:
            for i in range(count):
                f.seek(pos)
                raw = f.read(_EVLR_HEADER_BYTES)
                if len(raw) < _EVLR_HEADER_BYTES:
                    raise InputError(path, f"extended VLR {i} header truncated", field=f"evlr[{i}]")
                (length,) = struct.unpack_from("<Q", raw, 20)
                pos += _EVLR_HEADER_BYTES + length
                if pos > size:
                    raise InputError(
                        path,
                        f"extended VLR {i} ({length} bytes) runs past the end of the file",
                        field=f"evlr[{i}].record_length",
                        expected=f"at most {size - pos + length} bytes",
                    )
    except OSError as exc:
        raise InputError(path, f"cannot read file: {exc.strerror or exc}") from exc
