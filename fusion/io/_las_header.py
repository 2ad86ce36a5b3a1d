"""A strict reader of the LAS public header block and VLR headers, run before laspy.

laspy trusts header counts (a garbage VLR count made it allocate tens of GB); this check reads
only the fixed-size header and walks the VLR headers within their stated region (and, for LAZ,
the laszip VLR, chunk table and chunk headers: :mod:`fusion.io._laz_header`), so a malformed
file is refused in microseconds with an :class:`InputError` naming the field. It also gives the
byte layout (offset to point data, record length) that chunked index-range reading needs.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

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


def read_raw_header(path: Path) -> RawLasHeader:
    """Parse and sanity-check the header and VLR headers of a LAS/LAZ file.

    Raises:
        InputError: not a LAS file, truncated header, counts or sizes inconsistent with the
            file, unknown point format, zero or non-finite scale, non-finite offset.
    """
    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            head = f.read(375)
            if head[:4] != b"LASF":
                raise InputError(
                    path, "not a LAS/LAZ file", field="header.signature", expected="'LASF'"
                )
            if len(head) < 227:
                raise InputError(
                    path,
                    f"header truncated ({len(head)} bytes)",
                    field="header",
                    expected="at least 227 bytes",
                )
            major, minor = head[24], head[25]
            header_size, offset_to_points, vlr_count = struct.unpack_from("<HII", head, 94)
            fmt_byte, record_length, legacy_count = struct.unpack_from("<BHI", head, 104)
            scale = struct.unpack_from("<3d", head, 131)
            offset = struct.unpack_from("<3d", head, 155)
            point_count = legacy_count
            evlr_start, evlr_count = 0, 0
            if (major, minor) >= (1, 4):
                if len(head) < 375 or header_size < 375:
                    raise InputError(
                        path,
                        f"LAS 1.4 header of {header_size} bytes",
                        field="header.header_size",
                        expected="375 bytes",
                    )
                (point_count,) = struct.unpack_from("<Q", head, 247)
                evlr_start, evlr_count = struct.unpack_from("<QI", head, 235)
                if point_count == 0:
                    point_count = legacy_count
            vlrs = _check_vlrs(path, f, header_size, offset_to_points, vlr_count, size)
    except OSError as exc:
        raise InputError(path, f"cannot read file: {exc.strerror or exc}") from exc
    if major != 1 or minor > 4:
        raise InputError(
            path,
            f"unsupported LAS version {major}.{minor}",
            field="header.version",
            expected="1.0 to 1.4",
        )
    if header_size < 227 or header_size > offset_to_points:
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
    compressed = bool(fmt_byte & 0xC0)
    fmt = fmt_byte & 0x3F
    if fmt not in POINT_FORMAT_MIN_BYTES:
        raise InputError(
            path, f"unknown point format {fmt}", field="header.point_format", expected="0 to 10"
        )
    if record_length < POINT_FORMAT_MIN_BYTES[fmt]:
        raise InputError(
            path,
            f"point record length {record_length} is too small for point format {fmt}",
            field="header.point_record_length",
            expected=f"at least {POINT_FORMAT_MIN_BYTES[fmt]} bytes",
        )
    for axis, s in zip("xyz", scale, strict=True):
        if not (s == s) or s in (0.0, float("inf"), float("-inf")):
            raise InputError(
                path,
                f"scale {s}",
                field=f"header.scale.{axis}",
                expected="a finite non-zero number",
            )
    for axis, o in zip("xyz", offset, strict=True):
        if not (o == o) or o in (float("inf"), float("-inf")):
            raise InputError(
                path, f"offset {o}", field=f"header.offset.{axis}", expected="a finite number"
            )
    if not compressed:
        need = offset_to_points + point_count * record_length
        if need > size:
            raise InputError(
                path,
                f"header says {point_count} points of {record_length} bytes from byte "
                f"{offset_to_points} ({need} bytes) but the file has {size} bytes",
                field="header.point_count",
                expected="point data within the file (truncated file or wrong count)",
            )
    elif point_count > 0 and offset_to_points >= size:
        raise InputError(path, "compressed point data is missing", field="points")
    elif point_count > 0:
        check_laz(
            path,
            find_laszip_vlr(path, vlrs, compressed),
            point_format=fmt,
            record_length=record_length,
            offset_to_points=offset_to_points,
            point_count=point_count,
            size=size,
        )
    if evlr_count:
        points_end = offset_to_points + (8 if compressed else point_count * record_length)
        _check_evlrs(path, evlr_start, evlr_count, points_end, size)
    return RawLasHeader(
        version=(major, minor),
        header_size=header_size,
        offset_to_point_data=offset_to_points,
        vlr_count=vlr_count,
        point_format=fmt,
        compressed=compressed,
        record_length=record_length,
        point_count=int(point_count),
        scale=(float(scale[0]), float(scale[1]), float(scale[2])),
        offset=(float(offset[0]), float(offset[1]), float(offset[2])),
        file_size=size,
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
