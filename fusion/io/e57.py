"""E57 reading through pye57 (optional extra ``fusion[e57]``).

Every scan (``data3D`` entry) is read and mapped into the file's world frame with its own pose
(``x_world = R @ x_scan + t``, quaternion ``w x y z``; a missing rotation or translation is the
identity); the scans are then concatenated. Spherical scans are converted to Cartesian first.
Points flagged by ``cartesianInvalidState`` / ``sphericalInvalidState`` (direction-only or
invalid) are dropped. Colours are scaled to 0..255 from the scan's ``colorLimits`` (or the
field's integer range); intensity is kept as stored; ``nor:normalX..Z`` become normals.
Writing E57 is not supported.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from fusion.errors import InputError
from fusion.geometry import rotation_from_quaternion
from fusion.io._common import to_uint8_colour
from fusion.io._registry import register_reader
from fusion.optional import optional_import
from fusion.types import F64, U8, Cloud

log = logging.getLogger(__name__)

_CARTESIAN = ("cartesianX", "cartesianY", "cartesianZ")
_SPHERICAL = ("sphericalRange", "sphericalAzimuth", "sphericalElevation")
_COLOURS = ("colorRed", "colorGreen", "colorBlue")
_NORMALS = ("nor:normalX", "nor:normalY", "nor:normalZ")


def read_e57(path: str | os.PathLike[str]) -> Cloud:
    """Read every scan of an E57 file into one :class:`Cloud` in the file's world frame.

    Returns:
        A Cloud with ``xyz`` (N, 3) float64 in metres (world frame: each scan's pose applied),
        ``rgb`` (N, 3) uint8 when every scan has colours, ``normals`` (N, 3) float32 when every
        scan has the normals extension, attributes ``intensity`` (float32, as stored, when every
        scan has it) and ``scan_index`` (int32, which ``data3D`` entry a point came from).
        ``meta["e57"]`` lists the scan names and point counts.

    Raises:
        MissingDependency: pye57 is not installed.
        InputError: the file is corrupt, has no scans, or has no valid points.
    """
    pye57 = optional_import("pye57", "e57", "reading E57 files")
    libe57 = optional_import("pye57.libe57", "e57", "reading E57 files")
    p = Path(path)
    if not p.is_file():
        raise InputError(p, "file does not exist")
    errors = (libe57.E57Exception, RuntimeError)
    try:
        e57 = pye57.E57(str(p), mode="r")
    except errors as exc:
        raise InputError(p, f"not a readable E57 file: {_message(exc)}") from exc
    try:
        with e57:
            n_scans = e57.scan_count
            if n_scans == 0:
                raise InputError(p, "the file holds no scans", field="data3D", expected="1+ scans")
            size = p.stat().st_size
            parts = [_read_scan(p, e57, i, size, libe57) for i in range(n_scans)]
    except errors as exc:
        raise InputError(p, f"cannot read the E57 point data: {_message(exc)}") from exc
    clouds = [c for c in parts if c is not None and len(c)]
    if not clouds:
        raise InputError(p, "the file holds no valid points", field="data3D.points")
    cloud = Cloud.concat(clouds)
    cloud.meta = {
        "e57": {
            "scans": [c.meta["e57_scan"] for c in parts if c is not None],
        }
    }
    return cloud


def _message(exc: BaseException) -> str:
    """The first line of a libE57 error (its messages carry a long debug trailer)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _read_fields(
    e57: Any, header: Any, names: list[str], n: int, libe57: Any, path: Path
) -> dict[str, np.ndarray]:
    """Read ``names`` of a scan's compressed vector as float64 arrays (scaled, converted)."""
    data = {name: np.empty(n, dtype=np.float64) for name in names}
    buffers = libe57.VectorSourceDestBuffer()
    imf = e57.image_file
    for name in names:
        buffers.append(libe57.SourceDestBuffer(imf, name, data[name], n, True, True))
    reader = header.points.reader(buffers)
    try:
        got = reader.read()
    finally:
        reader.close()
    if got != n:
        raise InputError(
            path, f"scan declares {n} points but only {got} could be read", field="data3D.points"
        )
    return data


def _scan_pose(node: Any) -> tuple[F64, F64]:
    """(R (3, 3), t (3,)) of a scan node, identity where the pose is absent."""
    R = np.eye(3)
    t = np.zeros(3)
    if node.isDefined("pose"):
        pose = node["pose"]
        if pose.isDefined("rotation"):
            rot = pose["rotation"]
            w, x, y, z = (float(rot[k].value()) for k in "wxyz")
            R = rotation_from_quaternion((w, x, y, z))
        if pose.isDefined("translation"):
            tr = pose["translation"]
            t = np.array([float(tr[k].value()) for k in "xyz"])
    return R, t


def _colour_limits(node: Any, proto: Any, name: str, libe57: Any) -> tuple[float, float] | None:
    """(minimum, maximum) of a colour channel: scan ``colorLimits``, else the field's range."""
    if node.isDefined("colorLimits"):
        limits = node["colorLimits"]
        lo, hi = f"{name}Minimum", f"{name}Maximum"
        if limits.isDefined(lo) and limits.isDefined(hi):
            return float(limits[lo].value()), float(limits[hi].value())
    field = proto[name]
    if isinstance(field, libe57.IntegerNode | libe57.ScaledIntegerNode):
        if isinstance(field, libe57.ScaledIntegerNode):
            return field.scaledMinimum(), field.scaledMaximum()
        return float(field.minimum()), float(field.maximum())
    return None


def _colours(data: dict[str, np.ndarray], limits: list[tuple[float, float] | None]) -> U8:
    if any(lim is None or lim[1] <= lim[0] for lim in limits):
        return to_uint8_colour([data[c] for c in _COLOURS])
    scaled = [
        (data[c] - lim[0]) / (lim[1] - lim[0]) * 255.0
        for c, lim in zip(_COLOURS, limits)
        if lim is not None
    ]
    return np.clip(np.rint(np.column_stack(scaled)), 0, 255).astype(np.uint8)


def _read_scan(path: Path, e57: Any, index: int, file_size: int, libe57: Any) -> Cloud | None:
    header = e57.get_header(index)
    node = header.node
    n = int(header.point_count)
    name = str(node["name"].value()) if node.isDefined("name") else f"scan {index}"
    if n == 0:
        log.debug("%s: scan %d (%s) has no points", path, index, name)
        return None
    if n > 8 * file_size:
        raise InputError(
            path,
            f"scan {index} declares {n} points, more than a {file_size}-byte file can hold",
            field="data3D.points",
        )
    fields = set(header.point_fields)
    proto = header.points.prototype()
    if all(f in fields for f in _CARTESIAN):
        coords, invalid = list(_CARTESIAN), "cartesianInvalidState"
    elif all(f in fields for f in _SPHERICAL):
        coords, invalid = list(_SPHERICAL), "sphericalInvalidState"
    else:
        raise InputError(
            path,
            f"scan {index} has neither Cartesian nor spherical coordinates",
            field="data3D.points",
            expected="cartesianX/Y/Z or sphericalRange/Azimuth/Elevation",
        )
    optional = [invalid, "intensity", *_COLOURS, *_NORMALS]
    names = coords + [f for f in optional if f in fields]
    data = _read_fields(e57, header, names, n, libe57, path)
    keep = data[invalid] == 0 if invalid in data else np.ones(n, dtype=bool)
    data = {k: v[keep] for k, v in data.items()}
    if coords[0] == "cartesianX":
        xyz = np.column_stack([data[c] for c in coords])
    else:
        r, az, el = (data[c] for c in coords)
        xyz = np.column_stack(
            [r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)]
        )
    R, t = _scan_pose(node)
    rgb = None
    if all(c in data for c in _COLOURS):
        limits = [_colour_limits(node, libe57.StructureNode(proto), c, libe57) for c in _COLOURS]
        rgb = _colours(data, limits)
    normals = None
    if all(c in data for c in _NORMALS):
        normals = (np.column_stack([data[c] for c in _NORMALS]) @ R.T).astype(np.float32)
    attributes = {"scan_index": np.full(len(xyz), index, dtype=np.int32)}
    if "intensity" in data:
        attributes["intensity"] = data["intensity"].astype(np.float32)
    meta = {"e57_scan": {"name": name, "points": n, "valid_points": len(xyz)}}
    return Cloud(xyz=xyz @ R.T + t, rgb=rgb, normals=normals, attributes=attributes, meta=meta)


register_reader("e57", read_e57)
