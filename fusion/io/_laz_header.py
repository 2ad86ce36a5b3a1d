"""Strict checks of a LAZ file's laszip VLR, chunk table and chunk headers, run before lazrs.

lazrs trusts these fields and allocates what they say before it reads a byte of point data:
a garbage layer size in a LAS 1.4 chunk, a chunk size of 2^31 points (the parallel decompressor
allocates a whole chunk) or a chunk count of 2^32 make it abort the whole process (a failed
allocation is not a catchable panic). Each field is checked here against what the file can
hold, and a malformed one is refused with an :class:`InputError` naming it.
"""

from __future__ import annotations

import functools
import io
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from fusion.errors import InputError

LASZIP_USER_ID = b"laszip encoded"
LASZIP_RECORD_ID = 22204
VARIABLE_CHUNKS = 0xFFFFFFFF
MAX_CHUNK_BYTES = 1 << 30
"""Most decompressed bytes one chunk may hold (lazrs's parallel decompressor allocates a whole
chunk at once; the writers' default is 50,000 points, a few MB)."""

_VLR_FIXED_BYTES = 34  # compressor .. number of items (LASzip VLR payload)
# LASzip item types: POINT10, GPSTIME11, RGB12, WAVEPACKET13 (formats 0-5, pointwise) and
# POINT14, RGB14, RGBNIR14, WAVEPACKET14 (formats 6-10, layered); BYTE/BYTE14 have any size.
_ITEM_SIZES = {6: 20, 7: 8, 8: 6, 9: 29, 10: 30, 11: 6, 12: 8, 13: 29}
_BYTE_ITEMS = {0, 14}
# Layers per item in a layered (LAS 1.4) chunk; BYTE14 has one layer per byte.
_LAYERS = {10: 9, 11: 1, 12: 2, 13: 1}


@dataclass(frozen=True)
class LazLayout:
    """Where a LAZ file's compressed chunks lie and what each holds.

    Attributes:
        data_start: byte offset of the first chunk (after the 8-byte chunk-table offset).
        table_offset: byte offset of the chunk table (the end of the compressed data).
        chunk_bytes: compressed bytes of each chunk, in file order.
        chunk_points: points in each chunk, in file order.
    """

    data_start: int
    table_offset: int
    chunk_bytes: tuple[int, ...]
    chunk_points: tuple[int, ...]


def find_laszip_vlr(path: Path, vlrs: list[tuple[bytes, int, int, int]], compressed: bool) -> bytes:
    """The payload of the laszip VLR among ``(user_id, record_id, data_offset, length)``.

    Raises:
        InputError: a compressed file without one.
    """
    for user_id, record_id, at, length in vlrs:
        if user_id.rstrip(b"\0") == LASZIP_USER_ID and record_id == LASZIP_RECORD_ID:
            with path.open("rb") as f:
                f.seek(at)
                return f.read(length)
    raise InputError(
        path,
        "compressed point format without a laszip VLR",
        field="vlr.laszip",
        expected=f"a '{LASZIP_USER_ID.decode()}' VLR with record id {LASZIP_RECORD_ID}",
    )


def check_laz(
    path: Path,
    vlr: bytes,
    *,
    point_format: int,
    record_length: int,
    offset_to_points: int,
    point_count: int,
    size: int,
) -> LazLayout:
    """Check the laszip VLR, the chunk table and (LAS 1.4 formats) every chunk's layer sizes.

    Checked, in order: the VLR's item list matches the point format and record length; its
    chunk size is a count of at most :data:`MAX_CHUNK_BYTES` of records (or variable); the
    chunk table lies in the file and has no more chunks than the compressed data can hold
    (each chunk starts with one raw point record); its per-chunk byte sizes fit the compressed
    data; its per-chunk point counts (variable chunks) or the chunk size (fixed chunks) account
    for exactly the header's point count; each layered chunk's layer sizes fit the chunk.

    The result is cached per file (path, size, modification time): chunked readers call this
    once per chunk range.

    Raises:
        InputError: naming the field (``laz.vlr.items``, ``laz.vlr.chunk_size``,
            ``laz.chunk_table``, ``laz.chunk[i].layers``, ...) and what was expected.
    """
    stat = path.stat()
    return _check_laz_cached(
        str(path),
        stat.st_mtime_ns,
        vlr,
        point_format,
        record_length,
        offset_to_points,
        point_count,
        size,
    )


@functools.lru_cache(maxsize=64)
def _check_laz_cached(
    path_str: str,
    _mtime_ns: int,
    vlr: bytes,
    point_format: int,
    record_length: int,
    offset_to_points: int,
    point_count: int,
    size: int,
) -> LazLayout:
    path = Path(path_str)
    items = _check_vlr_items(path, vlr, point_format, record_length)
    chunk_size = _check_chunk_size(path, vlr, record_length)
    try:
        with path.open("rb") as f:
            table, chunks = _chunk_table_position(path, f, offset_to_points, point_count, size)
            data = table - (offset_to_points + 8)
            if chunks * record_length > data:
                raise InputError(
                    path,
                    f"chunk table lists {chunks} chunks but the {data} bytes of compressed data "
                    f"hold at most {data // record_length} (each starts with a "
                    f"{record_length}-byte point record)",
                    field="laz.chunk_table.number_of_chunks",
                    expected=f"at most {data // record_length}",
                )
            entries = _read_entries(path, f, vlr, table)
            layout = _layout(path, entries, chunk_size, offset_to_points, table, point_count)
            _check_chunk_entries(path, layout, record_length)
            if point_format >= 6:
                _check_layers(path, f, layout, items, record_length)
    except OSError as exc:
        raise InputError(path, f"cannot read file: {exc.strerror or exc}") from exc
    return layout


def _check_vlr_items(
    path: Path, vlr: bytes, point_format: int, record_length: int
) -> list[tuple[int, int]]:
    """The VLR's ``(type, size)`` items, after checking them against the point format."""
    if len(vlr) < _VLR_FIXED_BYTES:
        raise InputError(
            path,
            f"laszip VLR of {len(vlr)} bytes",
            field="laz.vlr",
            expected=f"at least {_VLR_FIXED_BYTES} bytes",
        )
    compressor, coder = struct.unpack_from("<HH", vlr, 0)
    (count,) = struct.unpack_from("<H", vlr, 32)
    want = 3 if point_format >= 6 else 2
    if compressor != want or coder != 0:
        raise InputError(
            path,
            f"laszip compressor {compressor}, coder {coder} for point format {point_format}",
            field="laz.vlr.compressor",
            expected=f"the chunked compressor {want} with the arithmetic coder 0",
        )
    if len(vlr) != _VLR_FIXED_BYTES + 6 * count:
        raise InputError(
            path,
            f"laszip VLR of {len(vlr)} bytes lists {count} items",
            field="laz.vlr.items",
            expected=f"{(len(vlr) - _VLR_FIXED_BYTES) // 6} items of 6 bytes",
        )
    items = [struct.unpack_from("<HH", vlr, _VLR_FIXED_BYTES + 6 * i) for i in range(count)]
    first = 10 if point_format >= 6 else 6
    bad = [
        (t, s)
        for t, s in items
        if (t not in _BYTE_ITEMS and _ITEM_SIZES.get(t) != s)
        or s == 0
        or (t >= 10) != (first == 10)
    ]
    total = sum(s for _, s in items)
    if not items or items[0][0] != first or bad or total != record_length:
        raise InputError(
            path,
            f"laszip items (type, size) {items} ({total} bytes) for point format "
            f"{point_format} with {record_length}-byte records",
            field="laz.vlr.items",
            expected=f"items of the point format, starting with type {first}, whose sizes "
            f"add up to the record length",
        )
    return items


def _check_chunk_size(path: Path, vlr: bytes, record_length: int) -> int:
    (chunk_size,) = struct.unpack_from("<I", vlr, 12)
    most = MAX_CHUNK_BYTES // record_length
    if chunk_size != VARIABLE_CHUNKS and not 1 <= chunk_size <= most:
        raise InputError(
            path,
            f"chunk size {chunk_size} points of {record_length} bytes",
            field="laz.vlr.chunk_size",
            expected=f"1..{most} points (at most {MAX_CHUNK_BYTES >> 20} MiB a chunk), or "
            f"{VARIABLE_CHUNKS} for variable-size chunks",
        )
    return int(chunk_size)


def _chunk_table_position(
    path: Path, f: BinaryIO, offset_to_points: int, point_count: int, size: int
) -> tuple[int, int]:
    """The chunk table's offset and chunk count, checked to lie within the file."""
    f.seek(offset_to_points)
    raw = f.read(8)
    if len(raw) < 8:
        raise InputError(path, "chunk table offset truncated", field="laz.chunk_table")
    (table,) = struct.unpack("<q", raw)
    if table == -1:  # written by a non-seeking writer: the offset is the last 8 bytes
        f.seek(max(size - 8, 0))
        (table,) = struct.unpack("<q", f.read(8).rjust(8, b"\0"))
    if not offset_to_points + 8 <= table <= size - 8:
        raise InputError(
            path,
            f"chunk table offset {table} is outside the compressed data",
            field="laz.chunk_table",
            expected=f"{offset_to_points + 8}..{size - 8}",
        )
    f.seek(table)
    version, chunks = struct.unpack("<II", f.read(8))
    if version != 0 or chunks > point_count:
        raise InputError(
            path,
            f"chunk table version {version} with {chunks} chunks for {point_count} points",
            field="laz.chunk_table",
            expected="version 0 and at most one chunk per point",
        )
    return int(table), int(chunks)


def _read_entries(path: Path, f: BinaryIO, vlr: bytes, table: int) -> list[tuple[int, int]]:
    """The chunk table's ``(points, bytes)`` entries, decoded by lazrs (points are 0 for
    fixed-size chunks). Its chunk count has been bounded by the file size before this."""
    import lazrs

    f.seek(table)
    raw = f.read()
    try:
        return [
            (int(p), int(b))
            for p, b in lazrs.read_chunk_table_only(io.BytesIO(raw), lazrs.LazVlr(vlr))
        ]
    except (KeyboardInterrupt, SystemExit, GeneratorExit):
        raise
    except BaseException as exc:  # lazrs raises LazrsError or a Rust PanicException
        raise InputError(
            path, f"chunk table cannot be decoded: {exc}", field="laz.chunk_table"
        ) from exc


def _layout(
    path: Path,
    entries: list[tuple[int, int]],
    chunk_size: int,
    offset_to_points: int,
    table: int,
    point_count: int,
) -> LazLayout:
    """The per-chunk point counts, checked to add up to the header's point count."""
    if chunk_size == VARIABLE_CHUNKS:
        points = [p for p, _ in entries]
        if sum(points) != point_count:
            raise InputError(
                path,
                f"the chunk table's {len(entries)} per-chunk point counts add up to "
                f"{sum(points)}, the header says {point_count} points",
                field="laz.chunk_table.point_counts",
                expected=f"counts adding up to {point_count}",
            )
    else:
        want = -(-point_count // chunk_size)
        if len(entries) != want:
            raise InputError(
                path,
                f"chunk size {chunk_size} with {point_count} points makes {want} chunks, the "
                f"chunk table lists {len(entries)}",
                field="laz.vlr.chunk_size",
                expected=f"a chunk size splitting {point_count} points into {len(entries)} chunks",
            )
        points = [chunk_size] * (want - 1) + [point_count - chunk_size * (want - 1)]
    return LazLayout(
        data_start=offset_to_points + 8,
        table_offset=table,
        chunk_bytes=tuple(b for _, b in entries),
        chunk_points=tuple(points),
    )


def _check_chunk_entries(path: Path, layout: LazLayout, record_length: int) -> None:
    """Byte sizes that fit the compressed data; chunks of at most MAX_CHUNK_BYTES of records."""
    data = layout.table_offset - layout.data_start
    total = sum(layout.chunk_bytes)
    if total > data:
        raise InputError(
            path,
            f"the chunk table's per-chunk byte sizes add up to {total} bytes, the compressed "
            f"data has {data}",
            field="laz.chunk_table.byte_counts",
            expected=f"sizes adding up to at most {data} bytes",
        )
    biggest = max(layout.chunk_points, default=0)
    if biggest * record_length > MAX_CHUNK_BYTES:
        raise InputError(
            path,
            f"a chunk of {biggest} points of {record_length} bytes",
            field="laz.chunk_table.point_counts",
            expected=f"at most {MAX_CHUNK_BYTES // record_length} points a chunk",
        )


def _check_layers(
    path: Path, f: BinaryIO, layout: LazLayout, items: list[tuple[int, int]], record_length: int
) -> None:
    """Each layered chunk: one raw point, its point count (u32), one u32 size per layer, then
    the layers; the sizes must fit the chunk's bytes (lazrs allocates each layer whole)."""
    n_layers = sum(size if kind == 14 else _LAYERS[kind] for kind, size in items)
    head = record_length + 4 + 4 * n_layers
    pos = layout.data_start
    for i, (nbytes, npoints) in enumerate(
        zip(layout.chunk_bytes, layout.chunk_points, strict=True)
    ):
        if npoints == 0:
            pos += nbytes
            continue
        f.seek(pos)
        raw = f.read(head)
        sizes = (
            struct.unpack_from(f"<{n_layers}I", raw, record_length + 4) if len(raw) == head else ()
        )
        if len(raw) < head or nbytes < head or sum(sizes) > nbytes - head:
            raise InputError(
                path,
                f"chunk {i} of {nbytes} bytes at byte {pos} has a {head}-byte header and layers "
                f"of {sum(sizes)} bytes",
                field=f"laz.chunk[{i}].layers",
                expected=f"layer sizes adding up to at most {max(nbytes - head, 0)} bytes",
            )
        pos += nbytes
