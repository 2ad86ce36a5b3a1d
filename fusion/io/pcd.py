"""PCD (Point Cloud Library) reading and writing: ``ascii``, ``binary``, ``binary_compressed``.

The header (``VERSION FIELDS SIZE TYPE COUNT WIDTH HEIGHT VIEWPOINT POINTS DATA``) is parsed
strictly: a missing required line is an :class:`InputError` naming it. Fields map to a Cloud:
``x y z`` (any case) → ``xyz``; ``rgb``/``rgba`` packed in 4 bytes (float or uint32 bits
``0xAARRGGBB``) or separate ``red green blue`` fields → ``rgb``; ``normal_x normal_y normal_z``
→ ``normals``; every other field → ``attributes`` (a field with COUNT k > 1 becomes k
attributes ``name_0 .. name_{k-1}``; PCL's ``_`` padding fields are dropped). Points with a
non-finite x, y or z (the holes of organized clouds) are dropped. The VIEWPOINT (sensor pose) is
kept in ``meta["pcd"]`` and not applied to the points, as PCL does.

``binary_compressed`` bodies are LZF-compressed, column by column; the decompressor here is plain
Python, correct but meant for files of a few million points at most.
"""

from __future__ import annotations

import io
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from fusion.atomic import atomic_path
from fusion.errors import InputError
from fusion.io._common import (
    check_attribute_name,
    open_binary,
    storable_values,
    to_uint8_colour,
    unstorable_attribute,
)
from fusion.io._registry import register_reader, register_writer
from fusion.types import Cloud

log = logging.getLogger(__name__)

DATA_KINDS = ("ascii", "binary", "binary_compressed")
"""The PCD body encodings."""

_KEYWORDS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT")
_REQUIRED = ("FIELDS", "SIZE", "TYPE", "WIDTH", "DATA")
_VALID_SIZES = {"F": (2, 4, 8), "I": (1, 2, 4, 8), "U": (1, 2, 4, 8)}
_MAX_HEADER_LINES = 1000
_IDENTITY_VIEWPOINT = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class PcdField:
    """One PCD field: ``name``, byte ``size`` per value, ``type`` F/I/U, values per point."""

    name: str
    size: int
    type: str
    count: int

    @property
    def dtype(self) -> np.dtype[Any]:
        """Little-endian numpy dtype of one value."""
        kind = {"F": "f", "I": "i", "U": "u"}[self.type]
        return np.dtype(f"<{kind}{self.size}")


@dataclass(frozen=True)
class PcdHeader:
    """A parsed PCD header.

    Attributes:
        version: the VERSION value (``"0.7"``, ``".5"``), or ``""`` when absent.
        fields: the fields in record order.
        width: WIDTH (points per row of an organized cloud, else the point count).
        height: HEIGHT (rows; 1 for unorganized clouds).
        viewpoint: VIEWPOINT ``tx ty tz qw qx qy qz`` (sensor pose, metres / unit quaternion).
        points: POINTS, the number of point records.
        data: one of :data:`DATA_KINDS`.
        body_offset: byte offset of the first body byte.
    """

    version: str
    fields: tuple[PcdField, ...]
    width: int
    height: int
    viewpoint: tuple[float, ...]
    points: int
    data: str
    body_offset: int

    @property
    def record_size(self) -> int:
        """Bytes per point record in the binary layout."""
        return sum(f.size * f.count for f in self.fields)

    def record_dtype(self) -> np.dtype[Any]:
        """Structured dtype of one binary record; field ``i`` is called ``f{i}``."""
        return np.dtype(
            [
                (f"f{i}", f.dtype, (f.count,)) if f.count > 1 else (f"f{i}", f.dtype)
                for i, f in enumerate(self.fields)
            ]
        )


# ---------------------------------------------------------------------------------------------
# Header


def read_pcd_header(path: str | os.PathLike[str]) -> PcdHeader:
    """Parse the header of a PCD file without reading its body.

    Raises:
        InputError: a missing or malformed header line.
    """
    p = Path(path)
    with open_binary(p) as f:
        return _parse_header(p, f)


def _ints(path: Path, key: str, values: list[str]) -> list[int]:
    try:
        out = [int(v) for v in values]
    except ValueError:
        out = [-1]
    if not out or min(out) < 0:
        raise InputError(
            path,
            f"bad value {' '.join(values)!r}",
            field=f"header.{key}",
            expected="non-negative integers",
        )
    return out


def _read_header_lines(path: Path, f: IO[bytes]) -> dict[str, list[str]]:
    """Header keyword → values, up to and including DATA (absent keywords are absent)."""
    seen: dict[str, list[str]] = {}
    for _ in range(_MAX_HEADER_LINES):
        raw = f.readline(1 << 16)
        if not raw:
            break
        line = raw.decode("utf-8", errors="replace").strip()
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        key = key.upper()
        if key == "DATA":
            seen["DATA"] = values
            return seen
        if key not in (*_KEYWORDS, "POINTS"):
            break  # data without a complete header (or not a PCD file at all)
        seen[key] = values
    for key in _REQUIRED:
        if key not in seen:
            raise InputError(
                path, f"missing header line {key}", field=f"header.{key}", expected="a PCD header"
            )
    raise InputError(path, "header has no DATA line", field="header.DATA")


def _parse_fields(path: Path, seen: dict[str, list[str]]) -> tuple[PcdField, ...]:
    for key in _REQUIRED:
        if key not in seen:
            raise InputError(path, f"missing header line {key}", field=f"header.{key}")
    names = seen["FIELDS"]
    sizes = _ints(path, "SIZE", seen["SIZE"])
    types = [t.upper() for t in seen["TYPE"]]
    counts = _ints(path, "COUNT", seen["COUNT"]) if "COUNT" in seen else [1] * len(names)
    for key, values in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(values) != len(names):
            raise InputError(
                path,
                f"{len(values)} values for {len(names)} fields",
                field=f"header.{key}",
                expected="one value per field in FIELDS",
            )
    fields = []
    for name, size, typ, count in zip(names, sizes, types, counts):
        if typ not in _VALID_SIZES or size not in _VALID_SIZES[typ]:
            raise InputError(
                path,
                f"field {name!r} has TYPE {typ} with SIZE {size}",
                field="header.TYPE",
                expected="F with size 2/4/8, or I/U with size 1/2/4/8",
            )
        if count < 1:
            raise InputError(path, f"field {name!r} has COUNT {count}", field="header.COUNT")
        fields.append(PcdField(name, size, typ, count))
    return tuple(fields)


def _parse_header(path: Path, f: IO[bytes]) -> PcdHeader:
    seen = _read_header_lines(path, f)
    fields = _parse_fields(path, seen)
    (width,) = _ints(path, "WIDTH", seen["WIDTH"][:1])
    height = _ints(path, "HEIGHT", seen["HEIGHT"][:1])[0] if "HEIGHT" in seen else 1
    points = _ints(path, "POINTS", seen["POINTS"][:1])[0] if "POINTS" in seen else width * height
    if points != width * height:
        raise InputError(
            path,
            f"POINTS {points} is not WIDTH x HEIGHT = {width} x {height}",
            field="header.POINTS",
            expected=str(width * height),
        )
    viewpoint: tuple[float, ...] = _IDENTITY_VIEWPOINT
    if "VIEWPOINT" in seen:
        try:
            viewpoint = tuple(float(v) for v in seen["VIEWPOINT"])
        except ValueError:
            viewpoint = ()
        if len(viewpoint) != 7:
            raise InputError(
                path,
                f"bad VIEWPOINT {' '.join(seen['VIEWPOINT'])!r}",
                field="header.VIEWPOINT",
                expected="7 numbers: tx ty tz qw qx qy qz",
            )
    data = seen["DATA"][0].lower() if seen["DATA"] else ""
    if data not in DATA_KINDS:
        raise InputError(
            path,
            f"unknown DATA kind {data!r}",
            field="header.DATA",
            expected="ascii, binary or binary_compressed",
        )
    version = seen.get("VERSION", [""])[0] if seen.get("VERSION") else ""
    return PcdHeader(version, fields, width, height, viewpoint, points, data, f.tell())


# ---------------------------------------------------------------------------------------------
# LZF


def lzf_decompress(data: bytes, expected_size: int) -> bytes:
    """Decompress an LZF stream (the liblzf format PCL uses) of known decompressed size.

    Raises:
        ValueError: a corrupt stream, or one that does not decompress to ``expected_size``.
    """
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        ctrl = data[i]
        i += 1
        if ctrl < 32:  # literal run of ctrl + 1 bytes
            end = i + ctrl + 1
            if end > n:
                raise ValueError("literal run past the end of the compressed data")
            out += data[i:end]
            i = end
        else:  # back-reference: length (3 high bits, maybe one more byte) and distance
            length = ctrl >> 5
            if length == 7:
                if i >= n:
                    raise ValueError("truncated back-reference")
                length += data[i]
                i += 1
            length += 2
            if i >= n:
                raise ValueError("truncated back-reference")
            start = len(out) - ((ctrl & 0x1F) << 8) - data[i] - 1
            i += 1
            if start < 0:
                raise ValueError("back-reference before the start of the output")
            stop = start + length
            if stop <= len(out):
                out += out[start:stop]
            else:  # overlapping copy: the last (len - start) bytes repeat
                pattern = bytes(out[start:])
                out += (pattern * (length // len(pattern) + 1))[:length]
        if len(out) > expected_size:
            raise ValueError(f"decompresses to more than the expected {expected_size} bytes")
    if len(out) != expected_size:
        raise ValueError(f"decompressed {len(out)} bytes, expected {expected_size}")
    return bytes(out)


# ---------------------------------------------------------------------------------------------
# Reading


def read_pcd(path: str | os.PathLike[str]) -> Cloud:
    """Read a PCD file into a :class:`Cloud`.

    Returns:
        A Cloud with ``xyz`` (N, 3) float64 (non-finite points dropped), ``rgb`` (N, 3) uint8 and
        ``normals`` (N, 3) float32 when present, other fields as (N,) attributes with their
        dtypes. ``meta["pcd"]`` holds version, width, height, viewpoint, data kind and the
        number of points in the file.

    Raises:
        InputError: missing/malformed header lines, no x/y/z field, a body shorter than
            POINTS records, a corrupt compressed body, or unparsable ASCII values.
    """
    p = Path(path)
    with open_binary(p) as f:
        header = _parse_header(p, f)
        size = os.fstat(f.fileno()).st_size
        if header.data == "ascii":
            columns = _read_ascii(p, f, header)
        elif header.data == "binary":
            columns = _read_binary(p, f, header, size)
        else:
            columns = _read_compressed(p, f, header, size)
    return _cloud_from_columns(p, header, columns)


def _body_too_short(path: Path, header: PcdHeader, need: int, avail: int) -> InputError:
    return InputError(
        path,
        f"header declares {header.points} points ({need} bytes) but only {avail} bytes of "
        "body remain: file truncated or POINTS wrong",
        field="header.POINTS",
        expected=f"{need} bytes of point data",
    )


def _read_binary(path: Path, f: IO[bytes], header: PcdHeader, size: int) -> list[np.ndarray]:
    need = header.points * header.record_size
    avail = max(size - header.body_offset, 0)
    if need > avail:
        raise _body_too_short(path, header, need, avail)
    buf = f.read(need)
    records = np.frombuffer(buf, dtype=header.record_dtype(), count=header.points)
    return [
        records[f"f{i}"].astype(fld.dtype.newbyteorder("=")) for i, fld in enumerate(header.fields)
    ]


def _read_compressed(path: Path, f: IO[bytes], header: PcdHeader, size: int) -> list[np.ndarray]:
    sizes = f.read(8)
    if len(sizes) != 8:
        raise InputError(path, "binary_compressed body has no size words", field="DATA")
    compressed_size, raw_size = (int(v) for v in np.frombuffer(sizes, dtype="<u4"))
    need = header.points * header.record_size
    if raw_size != need:
        raise InputError(
            path,
            f"compressed body unpacks to {raw_size} bytes, but POINTS x record size is {need}",
            field="header.POINTS",
            expected=str(need),
        )
    avail = max(size - header.body_offset - 8, 0)
    if compressed_size > avail:
        raise InputError(
            path,
            f"compressed body of {compressed_size} bytes but only {avail} bytes remain",
            field="DATA",
            expected="a complete binary_compressed body",
        )
    try:
        raw = lzf_decompress(f.read(compressed_size), raw_size)
    except ValueError as exc:
        raise InputError(path, f"corrupt LZF data: {exc}", field="DATA") from exc
    columns = []
    offset = 0
    for fld in header.fields:
        n = header.points * fld.count
        values = np.frombuffer(raw, dtype=fld.dtype, count=n, offset=offset)
        values = values.astype(fld.dtype.newbyteorder("="))
        columns.append(values.reshape(header.points, fld.count) if fld.count > 1 else values)
        offset += n * fld.size
    return columns


_TEXT_TYPES = {"F": np.float64, "I": np.int64, "U": np.uint64}


def _read_ascii(path: Path, f: IO[bytes], header: PcdHeader) -> list[np.ndarray]:
    if header.points == 0:
        return [
            np.empty((0, fld.count) if fld.count > 1 else 0, fld.dtype) for fld in header.fields
        ]
    try:
        text = f.read().decode("ascii")
    except UnicodeDecodeError as exc:
        raise InputError(path, f"ASCII body has a non-ASCII byte at {exc.start}") from exc
    if "," in text:
        text = text.replace(",", " ")
    n_values = sum(fld.count for fld in header.fields)
    first = next((line.split() for line in text.splitlines() if line.strip()), [])
    if len(first) != n_values:
        raise InputError(
            path,
            f"point lines have {len(first)} values",
            field="DATA",
            expected=f"{n_values} values per line (the sum of COUNT)",
        )
    # Integers are parsed as integers (exact beyond 2**53), floats as float64.
    text_dtype = [
        (f"c{i}_{k}", _TEXT_TYPES[fld.type])
        for i, fld in enumerate(header.fields)
        for k in range(fld.count)
    ]
    try:
        values = np.loadtxt(
            io.StringIO(text), dtype=text_dtype, comments=None, ndmin=1, max_rows=header.points
        )
    except ValueError as exc:
        raise InputError(path, f"bad ASCII point record: {exc}", field="DATA") from exc
    if len(values) < header.points:
        raise InputError(
            path,
            f"header declares {header.points} points but the body holds {len(values)} lines",
            field="header.POINTS",
        )
    columns = []
    for i, fld in enumerate(header.fields):
        parts = [values[f"c{i}_{k}"] for k in range(fld.count)]
        columns.append(_ascii_column(fld, np.column_stack(parts) if fld.count > 1 else parts[0]))
    return columns


def _ascii_column(fld: PcdField, values: np.ndarray) -> np.ndarray:
    """Text values of one field as its binary dtype (packed rgb written as either kind)."""
    if fld.name.lower() in ("rgb", "rgba") and fld.type == "F" and fld.size == 4:
        finite = values[np.isfinite(values)]
        integral = bool(finite.size and np.all(finite == np.rint(finite)) and finite.min() >= 0)
        if integral and finite.max() > 1.0:
            # PCL writes packed float rgb as the uint32 integer in ASCII files.
            return values.astype(np.uint32).view(np.float32)
        return values.astype(np.float32)
    return values.astype(fld.dtype.newbyteorder("="))


def _find(names: list[str], wanted: str) -> int | None:
    for i, name in enumerate(names):
        if name.lower() == wanted:
            return i
    return None


def _cloud_from_columns(path: Path, header: PcdHeader, columns: list[np.ndarray]) -> Cloud:
    names = [fld.name for fld in header.fields]
    used: set[int] = set()

    def take(wanted: tuple[str, ...]) -> list[np.ndarray] | None:
        idx = [_find(names, w) for w in wanted]
        if any(i is None or header.fields[i].count != 1 for i in idx):
            return None
        used.update(i for i in idx if i is not None)
        return [columns[i] for i in idx if i is not None]

    xyz_cols = take(("x", "y", "z"))
    if xyz_cols is None:
        raise InputError(
            path,
            f"no x, y, z fields (FIELDS {' '.join(names)})",
            field="header.FIELDS",
            expected="fields x, y and z",
        )
    xyz = np.column_stack(xyz_cols).astype(np.float64)
    rgb = None
    packed = _find(names, "rgb")
    packed = _find(names, "rgba") if packed is None else packed
    if packed is not None and header.fields[packed].size == 4 and header.fields[packed].count == 1:
        used.add(packed)
        bits = np.ascontiguousarray(columns[packed]).view(np.uint32)
        rgb = np.column_stack([(bits >> s) & 0xFF for s in (16, 8, 0)]).astype(np.uint8)
    else:
        channels = take(("red", "green", "blue"))
        rgb = None if channels is None else to_uint8_colour(channels)
    normal_cols = take(("normal_x", "normal_y", "normal_z"))
    normals = None if normal_cols is None else np.column_stack(normal_cols).astype(np.float32)
    attributes: dict[str, np.ndarray] = {}
    for i, fld in enumerate(header.fields):
        if i in used or fld.name == "_":
            continue
        if fld.count == 1:
            attributes[fld.name] = columns[i]
        else:
            for k in range(fld.count):
                attributes[f"{fld.name}_{k}"] = np.ascontiguousarray(columns[i][:, k])
    meta = {
        "pcd": {
            "version": header.version,
            "width": header.width,
            "height": header.height,
            "viewpoint": list(header.viewpoint),
            "data": header.data,
            "points_in_file": header.points,
        }
    }
    cloud = Cloud(xyz=xyz, rgb=rgb, normals=normals, attributes=attributes, meta=meta)
    finite = np.isfinite(xyz).all(axis=1)
    if finite.all():
        return cloud
    log.debug("%s: dropping %d non-finite points", path, int((~finite).sum()))
    return cloud.select(finite)


# ---------------------------------------------------------------------------------------------
# Writing


def _field_for(path: Path, name: str, values: np.ndarray) -> tuple[str, np.ndarray]:
    """PCD TYPE letter (with SIZE from the dtype) and the values to write for an attribute."""
    values = storable_values(values)
    dt = values.dtype
    if dt.kind in "iuf" and dt.itemsize in _VALID_SIZES[dt.kind.upper()]:
        return {"i": "I", "u": "U", "f": "F"}[dt.kind], values
    raise unstorable_attribute(path, name, dt, "PCD")


def _output_columns(path: Path, cloud: Cloud, float32: bool) -> list[tuple[str, str, np.ndarray]]:
    """(name, TYPE letter, values) per field, values already in the dtype to write."""
    xyz = cloud.xyz.astype(np.float32) if float32 else cloud.xyz
    cols: list[tuple[str, str, np.ndarray]] = [(a, "F", xyz[:, i]) for i, a in enumerate("xyz")]
    if cloud.rgb is not None:
        c = cloud.rgb.astype(np.uint32)
        cols.append(("rgb", "U", (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]))
    if cloud.normals is not None:
        cols += [(f"normal_{a}", "F", cloud.normals[:, i]) for i, a in enumerate("xyz")]
    taken = {c[0].lower() for c in cols}
    for name, raw in cloud.attributes.items():
        check_attribute_name(path, name, taken, "a PCD field", fold_case=True)
        typ, values = _field_for(path, name, np.asarray(raw))
        cols.append((name, typ, values))
        taken.add(name.lower())
    return cols


def write_pcd(
    path: str | os.PathLike[str], cloud: Cloud, *, ascii: bool = False, float32: bool = False
) -> None:
    """Write ``cloud`` as an unorganized PCD v0.7 file, atomically.

    Fields: ``x y z`` (F 8, or F 4 with ``float32=True``), ``rgb`` (U 4, ``0x00RRGGBB``),
    ``normal_x normal_y normal_z`` (F 4), then each attribute with its own dtype (bool as U 1).
    The VIEWPOINT of a cloud read from PCD (``meta["pcd"]["viewpoint"]``) is carried through.

    Args:
        path: the output ``.pcd``.
        cloud: the points.
        ascii: write ``DATA ascii`` instead of ``DATA binary``.
        float32: store coordinates as 32-bit floats (what PCL's ``PointXYZ`` expects).

    Raises:
        InputError: an attribute name or dtype that PCD cannot represent.
    """
    p = Path(path)
    cols = _output_columns(p, cloud, float32)
    viewpoint = cloud.meta.get("pcd", {}).get("viewpoint", _IDENTITY_VIEWPOINT)
    n = len(cloud)
    header = "\n".join(
        [
            "# .PCD v0.7 - Point Cloud Data file format (written by fusion)",
            "VERSION 0.7",
            "FIELDS " + " ".join(name for name, _, _ in cols),
            "SIZE " + " ".join(str(v.dtype.itemsize) for _, _, v in cols),
            "TYPE " + " ".join(t for _, t, _ in cols),
            "COUNT " + " ".join("1" for _ in cols),
            f"WIDTH {n}",
            "HEIGHT 1",
            "VIEWPOINT " + " ".join(f"{float(v):.17g}" for v in viewpoint),
            f"POINTS {n}",
            f"DATA {'ascii' if ascii else 'binary'}",
        ]
    )
    records = np.empty(
        n, dtype=[(f"f{i}", "<" + v.dtype.str[1:]) for i, (_, _, v) in enumerate(cols)]
    )
    for i, (_, _, values) in enumerate(cols):
        records[f"f{i}"] = values
    with atomic_path(p) as tmp, tmp.open("wb") as f:
        f.write((header + "\n").encode("ascii"))
        if not ascii:
            f.write(records.tobytes())
        elif n:
            fmts = [
                ("%.17g" if v.dtype.itemsize == 8 else "%.9g") if t == "F" else "%d"
                for _, t, v in cols
            ]
            np.savetxt(f, records, fmt=fmts, delimiter=" ")


register_reader("pcd", read_pcd)
register_writer("pcd", write_pcd)
