"""PLY reading and writing (ASCII and binary), including 3D Gaussian Splatting PLYs.

Own numpy implementation: the header is parsed line by line, binary bodies are decoded with
one structured dtype per element and ``np.frombuffer`` (no per-point Python loop), ASCII bodies
with ``np.loadtxt``. Only the ``vertex`` element becomes a :class:`Cloud`; elements after it
(faces, edges) are ignored, elements before it are skipped record by record when they carry
list properties (fast path when every list has the same length).

Vertex properties map to a Cloud as follows: ``x, y, z`` → ``xyz`` (float64);
``red, green, blue`` (or ``diffuse_*``) → ``rgb`` (uint8; float colours in 0..1 are scaled by
255, 16-bit colours keep their high byte); ``nx, ny, nz`` (or ``normal_*``) → ``normals``;
every other scalar property → ``attributes[name]`` with its own dtype.

A vertex element with ``f_dc_0..2`` and ``opacity`` is read as a 3D Gaussian Splatting model:
colour from the degree-0 spherical-harmonic coefficient, ``opacity`` = sigmoid of the stored
logit, ``scale_max`` = exp of the largest log-scale; higher-order SH (``f_rest_*``), rotations
and per-axis scales are dropped, and Gaussians below ``min_opacity`` are discarded.
"""

from __future__ import annotations

import logging
import os
import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Literal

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

SH_C0 = 0.28209479177387814
"""Degree-0 real spherical-harmonic constant, 1 / (2 sqrt(pi))."""

FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")
"""The three PLY body encodings."""

_PLY_TYPES: dict[str, str] = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
    # Not in the PLY specification, but written by some tools.
    "int64": "i8",
    "uint64": "u8",
}
_WRITE_TYPES: dict[str, str] = {
    "i1": "char",
    "u1": "uchar",
    "i2": "short",
    "u2": "ushort",
    "i4": "int",
    "u4": "uint",
    "f4": "float",
    "f8": "double",
}
Endian = Literal["<", ">"]
_STRUCT_INT = {1: "b", 2: "h", 4: "i", 8: "q"}
_MAX_HEADER_BYTES = 1 << 20
_RGB_NAMES = (("red", "green", "blue"), ("diffuse_red", "diffuse_green", "diffuse_blue"))
_NORMAL_NAMES = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))
_SPLAT_KEYS = ("f_dc_0", "f_dc_1", "f_dc_2", "opacity")
_SPLAT_DROP = re.compile(r"^(f_rest_\d+|scale_\d+|rot_\d+)$")


@dataclass(frozen=True)
class PlyProperty:
    """One property of a PLY element.

    Attributes:
        name: property name.
        dtype: native-endian numpy dtype of the value (of each item, for a list).
        count_dtype: for a list property, the integer dtype of its length prefix; else None.
    """

    name: str
    dtype: np.dtype[Any]
    count_dtype: np.dtype[Any] | None = None

    @property
    def is_list(self) -> bool:
        """True for a list property (variable-length, length-prefixed)."""
        return self.count_dtype is not None


@dataclass(frozen=True)
class PlyElement:
    """One element of a PLY file (``vertex``, ``face``, ...) and its declared record count."""

    name: str
    count: int
    properties: tuple[PlyProperty, ...]

    @property
    def has_lists(self) -> bool:
        """True when a record's size depends on its content."""
        return any(p.is_list for p in self.properties)

    def record_dtype(self, endian: Endian) -> np.dtype[Any]:
        """The structured dtype of one record (scalar properties only), ``endian`` '<' or '>'."""
        return np.dtype([(p.name, p.dtype.newbyteorder(endian)) for p in self.properties])


@dataclass(frozen=True)
class PlyHeader:
    """A parsed PLY header.

    Attributes:
        format: one of :data:`FORMATS`.
        version: format version string (``"1.0"``).
        elements: the elements in file order.
        comments: ``comment`` lines, without the keyword.
        obj_info: ``obj_info`` lines, without the keyword.
        body_offset: byte offset of the first body byte (just after ``end_header``).
    """

    format: str
    version: str
    elements: tuple[PlyElement, ...]
    comments: tuple[str, ...]
    obj_info: tuple[str, ...]
    body_offset: int

    def element(self, name: str) -> PlyElement | None:
        """The element called ``name``, or None."""
        for el in self.elements:
            if el.name == name:
                return el
        return None


# ---------------------------------------------------------------------------------------------
# Header


def read_ply_header(path: str | os.PathLike[str]) -> PlyHeader:
    """Parse the header of a PLY file without reading its body.

    Raises:
        InputError: not a PLY file, or a malformed header.
    """
    p = Path(path)
    with open_binary(p) as f:
        return _parse_header(p, f)


def _ply_dtype(path: Path, type_name: str, where: str) -> np.dtype[Any]:
    code = _PLY_TYPES.get(type_name)
    if code is None:
        raise InputError(
            path,
            f"unknown property type {type_name!r}",
            field=where,
            expected="one of " + ", ".join(_PLY_TYPES),
        )
    return np.dtype(code)


def _parse_property(path: Path, tokens: list[str], element: str) -> PlyProperty:
    where = f"header.element {element}"
    if tokens and tokens[0] == "list":
        _expect_tokens(path, tokens, where, 4, "list <count type> <item type> <name>")
        count_dtype = _ply_dtype(path, tokens[1], where)
        if count_dtype.kind not in "iu":
            raise InputError(
                path, f"list length type {tokens[1]!r} is not an integer type", field=where
            )
        return PlyProperty(tokens[3], _ply_dtype(path, tokens[2], where), count_dtype)
    _expect_tokens(path, tokens, where, 2, "<type> <name>")
    return PlyProperty(tokens[1], _ply_dtype(path, tokens[0], where))


def _expect_tokens(path: Path, tokens: list[str], where: str, n: int, form: str) -> None:
    """Refuse a property line that has not the ``n`` words after ``property`` of ``form``."""
    if len(tokens) != n:
        what = "list property" if tokens[:1] == ["list"] else "property"
        raise InputError(
            path,
            f"malformed {what} 'property {' '.join(tokens)}'",
            field=where,
            expected=f"'property {form}'",
        )


class _HeaderBuilder:
    """Accumulates header lines into a :class:`PlyHeader`."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.format: str | None = None
        self.version = ""
        self.elements: list[tuple[str, int, list[PlyProperty]]] = []
        self.comments: list[str] = []
        self.obj_info: list[str] = []

    def add(self, keyword: str, rest: str) -> None:
        path = self.path
        tokens = rest.split()
        if keyword == "comment":
            self.comments.append(rest)
        elif keyword == "obj_info":
            self.obj_info.append(rest)
        elif keyword == "format":
            if len(tokens) != 2 or tokens[0] not in FORMATS:
                raise InputError(
                    path,
                    f"bad format line 'format {rest}'",
                    field="header.format",
                    expected="'format <ascii|binary_little_endian|binary_big_endian> 1.0'",
                )
            self.format, self.version = tokens
            if self.version != "1.0":
                log.warning("%s: PLY version %s, reading it as 1.0", path, self.version)
        elif keyword == "element":
            if len(tokens) != 2 or not tokens[1].isdigit():
                raise InputError(
                    path,
                    f"bad element line 'element {rest}'",
                    field="header.element",
                    expected="'element <name> <non-negative count>'",
                )
            self.elements.append((tokens[0], int(tokens[1]), []))
        elif keyword == "property":
            if not self.elements:
                raise InputError(path, "property line before any element line", field="header")
            name, _, props = self.elements[-1]
            prop = _parse_property(path, tokens, name)
            if any(q.name == prop.name for q in props):
                raise InputError(
                    path, f"duplicate property {prop.name!r}", field=f"header.element {name}"
                )
            props.append(prop)
        else:
            raise InputError(
                path,
                f"unknown header keyword {keyword!r}",
                field="header",
                expected="format, element, property, comment, obj_info or end_header",
            )

    def build(self, body_offset: int) -> PlyHeader:
        if self.format is None:
            raise InputError(self.path, "header has no format line", field="header.format")
        return PlyHeader(
            format=self.format,
            version=self.version,
            elements=tuple(PlyElement(n, c, tuple(p)) for n, c, p in self.elements),
            comments=tuple(self.comments),
            obj_info=tuple(self.obj_info),
            body_offset=body_offset,
        )


def _parse_header(path: Path, f: IO[bytes]) -> PlyHeader:
    magic = f.readline(64)
    if magic.strip() != b"ply":
        raise InputError(path, "not a PLY file", field="header", expected="first line 'ply'")
    builder = _HeaderBuilder(path)
    consumed = len(magic)
    while True:
        raw = f.readline(_MAX_HEADER_BYTES)
        consumed += len(raw)
        if not raw or consumed > _MAX_HEADER_BYTES:
            raise InputError(
                path,
                "no end_header line" + (" in the first 1 MiB" if raw else ""),
                field="header",
            )
        line = raw.decode("utf-8", errors="replace").strip()
        if not line:
            continue
        keyword, _, rest = line.partition(" ")
        keyword, rest = keyword.strip(), rest.strip()
        if keyword == "end_header":
            return builder.build(f.tell())
        builder.add(keyword, rest)


# ---------------------------------------------------------------------------------------------
# Reading


def read_ply(path: str | os.PathLike[str], *, min_opacity: float = 0.1) -> Cloud:
    """Read the vertex element of a PLY file into a :class:`Cloud`.

    Args:
        path: the ``.ply`` file (ASCII, binary little- or big-endian).
        min_opacity: for 3D Gaussian Splatting files only, Gaussians whose opacity
            (sigmoid of the stored logit, 0..1) is below this are dropped.

    Returns:
        A Cloud with ``xyz`` (N, 3) float64 in the file's units, ``rgb`` (N, 3) uint8 and
        ``normals`` (N, 3) float32 when present, other vertex properties as (N,) attributes.
        ``meta["ply"]`` holds the format, comments, obj_info and element counts; splat files
        also get ``meta["gaussian_splat"]`` (SH degree, Gaussians read and kept).

    Raises:
        InputError: not a PLY file, malformed header, no vertex element or no x/y/z, a body
            shorter than the header declares, or unparsable ASCII values.
    """
    if not 0.0 <= min_opacity <= 1.0:
        raise ValueError(f"min_opacity must be in [0, 1], got {min_opacity}")
    p = Path(path)
    with open_binary(p) as f:
        header = _parse_header(p, f)
        vertex = _vertex_element(p, header)
        size = os.fstat(f.fileno()).st_size
        if header.format == "ascii":
            columns = _read_ascii_vertices(p, f, header, vertex, size)
        else:
            columns = _read_binary_vertices(p, f, header, vertex, size)
    return _cloud_from_columns(header, columns, min_opacity)


def _vertex_element(path: Path, header: PlyHeader) -> PlyElement:
    vertex = header.element("vertex")
    if vertex is None:
        raise InputError(
            path, "no vertex element", field="header.element vertex", expected="'element vertex N'"
        )
    names = {p.name for p in vertex.properties}
    for axis in ("x", "y", "z"):
        if axis not in names:
            raise InputError(
                path,
                f"vertex element has no '{axis}' property",
                field=f"vertex.{axis}",
                expected="x, y and z properties",
            )
    for prop in vertex.properties:
        if prop.is_list:
            raise InputError(
                path,
                f"list property {prop.name!r} in the vertex element is not supported",
                field=f"vertex.{prop.name}",
                expected="scalar vertex properties",
            )
    return vertex


def _read_binary_vertices(
    path: Path, f: IO[bytes], header: PlyHeader, vertex: PlyElement, size: int
) -> dict[str, np.ndarray]:
    endian: Endian = "<" if header.format == "binary_little_endian" else ">"
    dtype = vertex.record_dtype(endian)
    before = header.elements[: header.elements.index(vertex)]
    if any(el.has_lists for el in before):
        # Record sizes depend on content: walk the preceding elements in memory.
        f.seek(header.body_offset)
        body = f.read()
        pos = 0
        for el in before:
            pos = _element_end(path, body, pos, el, endian)
        offset = header.body_offset + pos
    else:
        offset = header.body_offset + sum(
            el.count * el.record_dtype(endian).itemsize for el in before
        )
    need = vertex.count * dtype.itemsize
    avail = max(size - offset, 0)
    if need > avail:
        raise InputError(
            path,
            f"header declares {vertex.count} vertices ({need} bytes) but only {avail} bytes of "
            "body remain: file truncated or vertex count wrong",
            field="element vertex",
            expected=f"{need} bytes of vertex records",
        )
    f.seek(offset)
    buf = f.read(need)
    if len(buf) != need:
        raise InputError(path, "file ended inside the vertex records", field="element vertex")
    records = np.frombuffer(buf, dtype=dtype, count=vertex.count)
    return {p.name: records[p.name].astype(p.dtype) for p in vertex.properties}


def _element_end(path: Path, body: bytes, pos: int, el: PlyElement, endian: Endian) -> int:
    """Byte position just after element ``el`` whose records start at ``body[pos]``."""
    if not el.has_lists:
        end = pos + el.count * el.record_dtype(endian).itemsize
        if end > len(body):
            raise InputError(
                path,
                f"element {el.name!r} runs past the end of the file",
                field=f"element {el.name}",
            )
        return end
    if el.count == 0:
        return pos
    fixed = _fixed_layout_end(body, pos, el, endian)
    if fixed is not None:
        return fixed
    return _walk_records(path, body, pos, el, endian)


def _fixed_layout_end(body: bytes, pos: int, el: PlyElement, endian: Endian) -> int | None:
    """Fast path: if every record has the first record's list lengths, the element's end."""
    fields: list[tuple[str, np.dtype[Any], tuple[int, ...]]] = []
    lengths: dict[str, int] = {}
    p = pos
    for i, prop in enumerate(el.properties):
        if prop.count_dtype is None:
            fields.append((f"s{i}", prop.dtype.newbyteorder(endian), ()))
            p += prop.dtype.itemsize
            continue
        cdt = prop.count_dtype.newbyteorder(endian)
        if p + cdt.itemsize > len(body):
            return None
        n = int(np.frombuffer(body, dtype=cdt, count=1, offset=p)[0])
        if n < 0:
            return None
        fields.append((f"n{i}", cdt, ()))
        fields.append((f"v{i}", prop.dtype.newbyteorder(endian), (n,)))
        lengths[f"n{i}"] = n
        p += cdt.itemsize + n * prop.dtype.itemsize
    rec = np.dtype([(name, dt, shape) if shape else (name, dt) for name, dt, shape in fields])
    if rec.itemsize == 0 or pos + el.count * rec.itemsize > len(body):
        return None
    records = np.frombuffer(body, dtype=rec, count=el.count, offset=pos)
    if all(np.all(records[name] == n) for name, n in lengths.items()):
        return pos + el.count * rec.itemsize
    return None


def _walk_records(path: Path, body: bytes, pos: int, el: PlyElement, endian: Endian) -> int:
    """Slow path for mixed-length lists: one step per record, bounded by the body size."""
    min_size = sum((p.count_dtype or p.dtype).itemsize for p in el.properties)
    if pos + el.count * min_size > len(body):
        raise InputError(
            path,
            f"element {el.name!r} declares {el.count} records, more than the file can hold",
            field=f"element {el.name}",
        )
    steps: list[tuple[int, struct.Struct | None, int]] = []
    for prop in el.properties:
        if prop.count_dtype is None:
            steps.append((prop.dtype.itemsize, None, 0))
        else:
            fmt = _STRUCT_INT[prop.count_dtype.itemsize]
            if prop.count_dtype.kind == "u":
                fmt = fmt.upper()
            length = struct.Struct(endian + fmt)
            steps.append((length.size, length, prop.dtype.itemsize))
    end = len(body)
    for _ in range(el.count):
        for size, counter, item in steps:
            if counter is None:
                pos += size
                continue
            if pos + size > end:
                raise InputError(
                    path,
                    f"element {el.name!r} runs past the end of the file",
                    field=f"element {el.name}",
                )
            (n,) = counter.unpack_from(body, pos)
            if n < 0:
                raise InputError(path, f"negative list length in element {el.name!r}")
            pos += size + n * item
        if pos > end:
            raise InputError(
                path,
                f"element {el.name!r} runs past the end of the file",
                field=f"element {el.name}",
            )
    return pos


def _read_ascii_vertices(
    path: Path, f: IO[bytes], header: PlyHeader, vertex: PlyElement, size: int
) -> dict[str, np.ndarray]:
    n_props = len(vertex.properties)
    body_bytes = size - header.body_offset
    if vertex.count and vertex.count * 2 * n_props - 1 > body_bytes:
        raise InputError(
            path,
            f"header declares {vertex.count} vertices but the body has only {body_bytes} bytes",
            field="element vertex",
            expected=f"at least {vertex.count * 2 * n_props - 1} bytes of ASCII records",
        )
    if vertex.count == 0:
        return {p.name: np.empty(0, dtype=p.dtype) for p in vertex.properties}
    f.seek(header.body_offset)
    try:
        text = f.read().decode("ascii")
    except UnicodeDecodeError as exc:
        raise InputError(path, f"ASCII body has a non-ASCII byte at {exc.start}") from exc
    lines = [line for line in text.splitlines() if line.strip()]
    skip = sum(el.count for el in header.elements[: header.elements.index(vertex)])
    rows = lines[skip : skip + vertex.count]
    if len(rows) < vertex.count:
        raise InputError(
            path,
            f"header declares {vertex.count} vertices but the body holds only {len(rows)} "
            "vertex lines",
            field="element vertex",
        )
    try:
        values = np.loadtxt(rows, dtype=np.float64, comments=None, ndmin=2)
    except ValueError as exc:
        raise InputError(path, f"bad ASCII vertex record: {exc}", field="element vertex") from exc
    if values.shape[1] != n_props:
        raise InputError(
            path,
            f"vertex lines have {values.shape[1]} values",
            field="element vertex",
            expected=f"{n_props} values per line",
        )
    return {p.name: values[:, i].astype(p.dtype) for i, p in enumerate(vertex.properties)}


def _pop_triplet(
    columns: dict[str, np.ndarray], candidates: tuple[tuple[str, str, str], ...]
) -> list[np.ndarray] | None:
    for names in candidates:
        if all(n in columns for n in names):
            return [columns.pop(n) for n in names]
    return None


def _cloud_from_columns(
    header: PlyHeader, columns: dict[str, np.ndarray], min_opacity: float
) -> Cloud:
    xyz = np.column_stack([columns.pop(a).astype(np.float64) for a in ("x", "y", "z")])
    meta: dict[str, Any] = {
        "ply": {
            "format": header.format,
            "comments": list(header.comments),
            "obj_info": list(header.obj_info),
            "elements": {el.name: el.count for el in header.elements},
        }
    }
    normals_cols = _pop_triplet(columns, _NORMAL_NAMES)
    normals = None if normals_cols is None else np.column_stack(normals_cols).astype(np.float32)
    if all(k in columns for k in _SPLAT_KEYS):
        return _splat_cloud(xyz, normals, columns, meta, min_opacity)
    rgb_cols = _pop_triplet(columns, _RGB_NAMES)
    rgb = None if rgb_cols is None else to_uint8_colour(rgb_cols)
    return Cloud(xyz=xyz, rgb=rgb, normals=normals, attributes=columns, meta=meta)


def _splat_cloud(
    xyz: np.ndarray,
    normals: np.ndarray | None,
    columns: dict[str, np.ndarray],
    meta: dict[str, Any],
    min_opacity: float,
) -> Cloud:
    f_dc = np.column_stack([columns.pop(f"f_dc_{i}") for i in range(3)]).astype(np.float64)
    rgb = np.rint(np.clip(0.5 + SH_C0 * f_dc, 0.0, 1.0) * 255.0).astype(np.uint8)
    with np.errstate(over="ignore"):
        opacity = 1.0 / (1.0 + np.exp(-columns.pop("opacity").astype(np.float64)))
    scale_names = sorted(
        (n for n in columns if re.fullmatch(r"scale_\d+", n)), key=lambda n: int(n[6:])
    )
    n_rest = sum(1 for n in columns if n.startswith("f_rest_"))
    attributes = {n: v for n, v in columns.items() if not _SPLAT_DROP.match(n)}
    attributes["opacity"] = opacity.astype(np.float32)
    if scale_names:
        log_scales = np.column_stack([columns[n].astype(np.float64) for n in scale_names])
        with np.errstate(over="ignore"):
            attributes["scale_max"] = np.exp(log_scales.max(axis=1)).astype(np.float32)
    if normals is not None and not np.any(normals):
        normals = None  # 3DGS trainers write all-zero placeholder normals
    keep = opacity >= min_opacity
    meta["gaussian_splat"] = {
        "sh_degree": round(float(np.sqrt(n_rest / 3 + 1))) - 1,
        "gaussians": len(xyz),
        "kept": int(keep.sum()),
        "min_opacity": min_opacity,
    }
    log.debug("3DGS PLY: kept %d of %d Gaussians", int(keep.sum()), len(xyz))
    cloud = Cloud(xyz=xyz, rgb=rgb, normals=normals, attributes=attributes, meta=meta)
    return cloud if keep.all() else cloud.select(keep)


# ---------------------------------------------------------------------------------------------
# Writing


def _attribute_code(path: Path, name: str, values: np.ndarray) -> tuple[str, np.ndarray]:
    """The numpy type code written for an attribute, and the values cast to it."""
    values = storable_values(values)
    dt = values.dtype
    if dt.kind in "iu" and dt.itemsize == 8:
        small = np.dtype(f"{dt.kind}4")
        info = np.iinfo(small)
        if values.size == 0 or (values.min() >= info.min and values.max() <= info.max):
            return small.str[1:], values.astype(small)
        log.warning("%s: attribute %r exceeds 32 bits, written as double", path, name)
        return "f8", values.astype(np.float64)
    code = f"{dt.kind}{dt.itemsize}"
    if code not in _WRITE_TYPES:
        raise unstorable_attribute(path, name, dt, "PLY")
    return code, values


def _output_columns(path: Path, cloud: Cloud, float32: bool) -> list[tuple[str, str, np.ndarray]]:
    """(name, numpy type code, values) for every vertex property to write."""
    xyz_code = "f4" if float32 else "f8"
    cols: list[tuple[str, str, np.ndarray]] = [
        (a, xyz_code, cloud.xyz[:, i]) for i, a in enumerate(("x", "y", "z"))
    ]
    if cloud.rgb is not None:
        cols += [(c, "u1", cloud.rgb[:, i]) for i, c in enumerate(("red", "green", "blue"))]
    if cloud.normals is not None:
        cols += [(c, "f4", cloud.normals[:, i]) for i, c in enumerate(("nx", "ny", "nz"))]
    taken = {c[0] for c in cols}
    for name, raw in cloud.attributes.items():
        check_attribute_name(path, name, taken, "a PLY property")
        code, values = _attribute_code(path, name, np.asarray(raw))
        cols.append((name, code, values))
        taken.add(name)
    return cols


def _header_text(
    fmt: str, n: int, cols: list[tuple[str, str, np.ndarray]], comments: Sequence[str]
) -> str:
    lines = ["ply", f"format {fmt} 1.0", "comment written by fusion"]
    lines += [f"comment {' '.join(str(c).split())}" for c in comments]
    lines.append(f"element vertex {n}")
    lines += [f"property {_WRITE_TYPES[code]} {name}" for name, code, _ in cols]
    lines.append("end_header")
    return "\n".join(lines) + "\n"


def write_ply(
    path: str | os.PathLike[str],
    cloud: Cloud,
    *,
    ascii: bool = False,
    float32: bool = False,
    comments: Sequence[str] = (),
) -> None:
    """Write ``cloud`` as a PLY vertex element, atomically (temporary name, then rename).

    Properties: ``x y z`` (double, or float with ``float32=True``), ``red green blue``
    (uchar), ``nx ny nz`` (float), then each attribute with its own dtype (bool as uchar,
    64-bit integers as 32-bit when they fit, else double).

    Args:
        path: the output ``.ply``.
        cloud: the points.
        ascii: write ``format ascii 1.0`` instead of binary little-endian.
        float32: store coordinates as 32-bit floats (halves the size, ~7 significant digits).
        comments: extra ``comment`` lines for the header.

    Raises:
        InputError: an attribute name or dtype that PLY cannot represent.
    """
    p = Path(path)
    cols = _output_columns(p, cloud, float32)
    fmt = "ascii" if ascii else "binary_little_endian"
    header = _header_text(fmt, len(cloud), cols, comments).encode("ascii")
    records = np.empty(len(cloud), dtype=[(name, "<" + code) for name, code, _ in cols])
    for name, _, values in cols:
        records[name] = values
    with atomic_path(p) as tmp, tmp.open("wb") as f:
        f.write(header)
        if not ascii:
            f.write(records.tobytes())
        elif len(records):
            fmts = ["%.17g" if c == "f8" else "%.9g" if c == "f4" else "%d" for _, c, _ in cols]
            np.savetxt(f, records, fmt=fmts, delimiter=" ")


register_reader("ply", read_ply)
register_writer("ply", write_ply)
