"""COLMAP sparse reconstructions: ``cameras``, ``images`` and ``points3D`` as ``.bin`` or ``.txt``.

Own parsers of COLMAP's documented formats (no pycolmap needed). A model folder holds the three
files, each either binary (preferred when both exist) or text; COLMAP >= 3.12 adds ``rigs`` and
``frames`` files, which are not needed here (``images`` still carries each image's pose).

* :func:`read_colmap_cloud` → the sparse points as a :class:`Cloud` (``xyz``, ``rgb``,
  attributes ``track_length`` and ``reprojection_error``), in COLMAP's arbitrary world frame.
* :func:`read_colmap_cameras` → one :class:`ColmapCameraView` per registered image, with
  pinhole intrinsics in ``K`` and the world → camera pose; lens distortion is not applied by
  :meth:`CameraView.project` but is kept in ``distortion``.

The folder is registered as the ``colmap`` format: ``read_cloud("sparse/0")`` works.
"""

from __future__ import annotations

import logging
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fusion.errors import InputError
from fusion.geometry import rotation_from_quaternion
from fusion.io._registry import register_reader
from fusion.types import F64, CameraView, Cloud

log = logging.getLogger(__name__)

CAMERA_MODELS: dict[int, tuple[str, int]] = {
    0: ("SIMPLE_PINHOLE", 3),
    1: ("PINHOLE", 4),
    2: ("SIMPLE_RADIAL", 4),
    3: ("RADIAL", 5),
    4: ("OPENCV", 8),
    5: ("OPENCV_FISHEYE", 8),
    6: ("FULL_OPENCV", 12),
    7: ("FOV", 5),
    8: ("SIMPLE_RADIAL_FISHEYE", 4),
    9: ("RADIAL_FISHEYE", 5),
    10: ("THIN_PRISM_FISHEYE", 12),
    11: ("RAD_TAN_THIN_PRISM_FISHEYE", 16),
    12: ("SIMPLE_DIVISION", 4),
    13: ("DIVISION", 5),
    14: ("SIMPLE_FISHEYE", 3),
    15: ("FISHEYE", 4),
    16: ("EUCM", 6),
    17: ("EQUIRECTANGULAR", 2),
}
"""COLMAP camera model id → (name, number of parameters), as in COLMAP 3.12 / pycolmap 4."""

PINHOLE_MODELS: dict[str, tuple[str, ...]] = {
    "SIMPLE_PINHOLE": ("f", "cx", "cy"),
    "PINHOLE": ("fx", "fy", "cx", "cy"),
    "SIMPLE_RADIAL": ("f", "cx", "cy", "k"),
    "RADIAL": ("f", "cx", "cy", "k1", "k2"),
    "OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"),
}
"""Models :func:`read_colmap_cameras` turns into views, with their parameter names."""

_MODEL_IDS = {name: (mid, n) for mid, (name, n) in CAMERA_MODELS.items()}
_FILES = ("cameras", "images", "points3D")
_POINT_HEAD = np.dtype(
    [("id", "<u8"), ("xyz", "<f8", (3,)), ("rgb", "u1", (3,)), ("error", "<f8"), ("track", "<u8")]
)
"""The fixed 51-byte head of a points3D.bin record (the track of 8-byte pairs follows)."""


@dataclass
class ColmapCameraView(CameraView):
    """A :class:`CameraView` with what COLMAP knows beyond a pinhole.

    Attributes:
        model: COLMAP camera model name, e.g. ``"OPENCV"``.
        distortion: the model's parameters after focal length and principal point
            (``k`` / ``k1 k2`` / ``k1 k2 p1 p2``), empty for pinhole models.
        camera_id: COLMAP camera id.
        image_id: COLMAP image id.
    """

    model: str = "PINHOLE"
    distortion: tuple[float, ...] = field(default_factory=tuple)
    camera_id: int = 0
    image_id: int = 0


@dataclass(frozen=True)
class _Camera:
    model: str
    width: int
    height: int
    params: tuple[float, ...]


@dataclass(frozen=True)
class _Image:
    image_id: int
    qvec: tuple[float, float, float, float]
    tvec: tuple[float, float, float]
    camera_id: int
    name: str


# ---------------------------------------------------------------------------------------------
# Folder handling


def _model_file(folder: Path, stem: str) -> Path | None:
    for ext in (".bin", ".txt"):
        p = folder / f"{stem}{ext}"
        if p.is_file():
            return p
    return None


def is_colmap_model(path: str | os.PathLike[str]) -> bool:
    """True when ``path`` is a folder with COLMAP ``cameras``, ``images`` and ``points3D``."""
    folder = Path(path)
    return folder.is_dir() and all(_model_file(folder, s) is not None for s in _FILES)


def _require(folder: Path, stem: str) -> Path:
    if not folder.is_dir():
        raise InputError(folder, "not a folder", expected="a COLMAP model folder")
    p = _model_file(folder, stem)
    if p is None:
        raise InputError(
            folder,
            f"no {stem}.bin or {stem}.txt in the folder",
            field=stem,
            expected="a COLMAP model folder (cameras, images, points3D)",
        )
    return p


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(path, f"cannot read file: {exc.strerror or exc}") from exc


def _text_lines(path: Path) -> list[str]:
    """The file's lines without comments (blank lines kept: images.txt needs them)."""
    try:
        text = _read_bytes(path).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(path, f"not a text file (byte {exc.start} is not UTF-8)") from exc
    return [line for line in text.splitlines() if not line.lstrip().startswith("#")]


class _Cursor:
    """Bounds-checked little-endian reads from a binary model file."""

    def __init__(self, path: Path, data: bytes) -> None:
        self.path = path
        self.data = data
        self.pos = 0

    def unpack(self, fmt: str, what: str) -> tuple[Any, ...]:
        s = struct.Struct("<" + fmt)
        if self.pos + s.size > len(self.data):
            raise InputError(self.path, f"file ends inside {what}", expected="a complete record")
        values = s.unpack_from(self.data, self.pos)
        self.pos += s.size
        return values

    def skip(self, n: int, what: str) -> None:
        if n < 0 or self.pos + n > len(self.data):
            raise InputError(self.path, f"file ends inside {what}", expected="a complete record")
        self.pos += n

    def cstring(self, what: str) -> str:
        end = self.data.find(b"\0", self.pos)
        if end < 0:
            raise InputError(self.path, f"unterminated {what}")
        raw = self.data[self.pos : end]
        self.pos = end + 1
        return raw.decode("utf-8", errors="replace")

    def count(self, record_min: int, what: str) -> int:
        """A uint64 record count, checked against the bytes left (``record_min`` each)."""
        (n,) = self.unpack("Q", f"the {what} count")
        if n * record_min > len(self.data) - self.pos:
            raise InputError(
                self.path,
                f"header declares {n} {what}, more than the file's {len(self.data)} bytes hold",
                field=what,
            )
        return int(n)


# ---------------------------------------------------------------------------------------------
# points3D


def _points_bin(path: Path) -> tuple[F64, np.ndarray, np.ndarray, np.ndarray]:
    """(xyz (N, 3), rgb (N, 3) uint8, error (N,), track length (N,)) from points3D.bin."""
    data = _read_bytes(path)
    cur = _Cursor(path, data)
    n = cur.count(_POINT_HEAD.itemsize, "points3D")
    # Pass 1 (sequential by nature): the start of every record, from the track lengths.
    starts = np.empty(n, dtype=np.int64)
    track_at = struct.Struct("<Q").unpack_from
    pos = cur.pos
    end = len(data)
    head = _POINT_HEAD.itemsize
    for i in range(n):
        if pos + head > end:
            raise InputError(path, f"file ends inside point record {i} of {n}", field="points3D")
        starts[i] = pos
        pos += head + 8 * track_at(data, pos + head - 8)[0]
    if pos > end:
        raise InputError(path, f"file ends inside the track of point {n - 1}", field="points3D")
    if pos != end:
        log.warning("%s: %d bytes after the last point record", path, end - pos)
    # Pass 2 (vectorised): gather the fixed heads and decode them with one structured dtype.
    raw = np.frombuffer(data, dtype=np.uint8)
    heads = np.empty((n, head), dtype=np.uint8)
    chunk = 1 << 16
    offsets = np.arange(head)
    for lo in range(0, n, chunk):
        heads[lo : lo + chunk] = raw[starts[lo : lo + chunk, None] + offsets]
    rec = heads.reshape(-1).view(_POINT_HEAD)
    return rec["xyz"].astype(np.float64), rec["rgb"].copy(), rec["error"].copy(), rec["track"]


def _points_txt(path: Path) -> tuple[F64, np.ndarray, np.ndarray, np.ndarray]:
    """(xyz, rgb, error, track length) from points3D.txt."""
    lines = [line for line in _text_lines(path) if line.strip()]
    n = len(lines)
    head = np.empty((n, 7), dtype=np.float64)
    track = np.empty(n, dtype=np.int64)
    for i, line in enumerate(lines):
        parts = line.split()
        if len(parts) < 8 or (len(parts) - 8) % 2:
            raise InputError(
                path,
                f"point line {i + 1} has {len(parts)} values",
                field="points3D",
                expected="ID X Y Z R G B ERROR then (IMAGE_ID, POINT2D_IDX) pairs",
            )
        try:
            head[i] = [float(v) for v in parts[1:8]]
        except ValueError as exc:
            raise InputError(path, f"point line {i + 1}: {exc}", field="points3D") from exc
        track[i] = (len(parts) - 8) // 2
    rgb = head[:, 3:6]
    if n and (rgb.min() < 0 or rgb.max() > 255):
        raise InputError(path, "colour outside 0..255", field="points3D.RGB")
    return head[:, :3].copy(), rgb.astype(np.uint8), head[:, 6].copy(), track


def read_colmap_cloud(path: str | os.PathLike[str]) -> Cloud:
    """Read the sparse points of a COLMAP model folder.

    Args:
        path: the model folder (``sparse/0``) with ``points3D.bin`` or ``points3D.txt``.

    Returns:
        A Cloud with ``xyz`` (N, 3) float64 in the reconstruction's (arbitrary-scale) world
        frame, ``rgb`` (N, 3) uint8, attributes ``track_length`` (int64, images observing the
        point) and ``reprojection_error`` (float64, pixels; -1 where COLMAP did not compute it).

    Raises:
        InputError: not a model folder, or a truncated/malformed points3D file.
    """
    folder = Path(path)
    points = _require(folder, "points3D")
    if points.suffix == ".bin":
        xyz, rgb, error, track = _points_bin(points)
    else:
        xyz, rgb, error, track = _points_txt(points)
    return Cloud(
        xyz=xyz,
        rgb=rgb,
        attributes={
            "track_length": track.astype(np.int64),
            "reprojection_error": error.astype(np.float64),
        },
        meta={"colmap": {"model": str(folder), "points3D": points.name}},
    )


# ---------------------------------------------------------------------------------------------
# cameras and images


def _cameras_bin(path: Path) -> dict[int, _Camera]:
    cur = _Cursor(path, _read_bytes(path))
    n = cur.count(24, "cameras")
    cameras = {}
    for _ in range(n):
        camera_id, model_id, width, height = cur.unpack("iiQQ", "a camera record")
        if model_id not in CAMERA_MODELS:
            raise InputError(
                path,
                f"camera {camera_id} has unknown model id {model_id}",
                field="cameras.model_id",
                expected=f"0..{max(CAMERA_MODELS)}",
            )
        name, n_params = CAMERA_MODELS[model_id]
        params = cur.unpack(f"{n_params}d", f"the parameters of camera {camera_id}")
        cameras[camera_id] = _Camera(name, int(width), int(height), tuple(params))
    return cameras


def _cameras_txt(path: Path) -> dict[int, _Camera]:
    cameras = {}
    for i, line in enumerate(_text_lines(path)):
        parts = line.split()
        if not parts:
            continue
        if len(parts) < 4 or parts[1] not in _MODEL_IDS:
            raise InputError(
                path,
                f"camera line {i + 1} is not 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]'",
                field="cameras",
                expected="a known COLMAP model name",
            )
        _, n_params = _MODEL_IDS[parts[1]]
        try:
            camera_id, width, height = int(parts[0]), int(parts[2]), int(parts[3])
            params = tuple(float(v) for v in parts[4:])
        except ValueError as exc:
            raise InputError(path, f"camera line {i + 1}: {exc}", field="cameras") from exc
        if len(params) != n_params:
            raise InputError(
                path,
                f"camera {camera_id} ({parts[1]}) has {len(params)} parameters",
                field="cameras.params",
                expected=str(n_params),
            )
        cameras[camera_id] = _Camera(parts[1], width, height, params)
    return cameras


def _images_bin(path: Path) -> list[_Image]:
    cur = _Cursor(path, _read_bytes(path))
    n = cur.count(64 + 1 + 8, "images")
    images = []
    for _ in range(n):
        image_id, qw, qx, qy, qz, tx, ty, tz, camera_id = cur.unpack("I7dI", "an image record")
        name = cur.cstring(f"the name of image {image_id}")
        (n_points,) = cur.unpack("Q", f"the point count of image {image_id}")
        cur.skip(24 * n_points, f"the 2D points of image {image_id}")
        images.append(_Image(image_id, (qw, qx, qy, qz), (tx, ty, tz), camera_id, name))
    return images


def _images_txt(path: Path) -> list[_Image]:
    lines = _text_lines(path)
    images = []
    i = 0
    while i < len(lines):
        parts = lines[i].split(maxsplit=9)
        i += 1
        if not parts:
            continue
        if len(parts) < 10:
            raise InputError(
                path,
                f"image line has {len(parts)} values",
                field="images",
                expected="IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME",
            )
        try:
            image_id, camera_id = int(parts[0]), int(parts[8])
            q = tuple(float(v) for v in parts[1:5])
            t = tuple(float(v) for v in parts[5:8])
        except ValueError as exc:
            raise InputError(path, f"image line: {exc}", field="images") from exc
        images.append(
            _Image(image_id, (q[0], q[1], q[2], q[3]), (t[0], t[1], t[2]), camera_id, parts[9])
        )
        if i < len(lines) and not _looks_like_image_line(lines[i]):
            i += 1  # the POINTS2D line that follows every image line (possibly empty)
    return images


def _looks_like_image_line(line: str) -> bool:
    """True for 'IMAGE_ID ... CAMERA_ID NAME' (10+ tokens, the 10th not a number)."""
    parts = line.split(maxsplit=10)
    if len(parts) < 10:
        return False
    try:
        float(parts[9])
    except ValueError:
        return True
    return False


def _intrinsics(camera: _Camera) -> tuple[F64, tuple[float, ...]]:
    names = PINHOLE_MODELS[camera.model]
    p = dict(zip(names, camera.params))
    fx = p.get("fx", p.get("f"))
    fy = p.get("fy", p.get("f"))
    K = np.array([[fx, 0.0, p["cx"]], [0.0, fy, p["cy"]], [0.0, 0.0, 1.0]], dtype=np.float64)
    n_pinhole = 3 if "f" in p else 4
    return K, tuple(camera.params[n_pinhole:])


def read_colmap_cameras(path: str | os.PathLike[str]) -> list[CameraView]:
    """One view per image of a COLMAP model folder, ordered by image id.

    Args:
        path: the model folder with ``cameras`` and ``images`` (``.bin`` or ``.txt``).

    Returns:
        :class:`ColmapCameraView` objects: ``K`` (3, 3) in pixels from the camera's focal
        length(s) and principal point, ``R_cam_world`` / ``t_cam_world`` from the image's
        world → camera quaternion and translation (world units), distortion parameters kept in
        ``distortion``. Supported models: see :data:`PINHOLE_MODELS`.

    Raises:
        InputError: missing or malformed files, an image whose camera is missing, or a camera
            model that is not a (distorted) pinhole.
    """
    folder = Path(path)
    cam_file = _require(folder, "cameras")
    img_file = _require(folder, "images")
    cameras = _cameras_bin(cam_file) if cam_file.suffix == ".bin" else _cameras_txt(cam_file)
    images = _images_bin(img_file) if img_file.suffix == ".bin" else _images_txt(img_file)
    views: list[CameraView] = []
    for im in sorted(images, key=lambda im: im.image_id):
        camera = cameras.get(im.camera_id)
        if camera is None:
            raise InputError(
                img_file,
                f"image {im.name!r} uses camera {im.camera_id}, which is not in {cam_file.name}",
            )
        if camera.model not in PINHOLE_MODELS:
            raise InputError(
                cam_file,
                f"camera {im.camera_id} has model {camera.model}",
                field="cameras.model",
                expected="one of " + ", ".join(PINHOLE_MODELS),
            )
        try:
            R = rotation_from_quaternion(im.qvec)
        except ValueError as exc:
            raise InputError(img_file, f"image {im.name!r}: {exc}", field="images.QVEC") from exc
        K, distortion = _intrinsics(camera)
        views.append(
            ColmapCameraView(
                name=im.name,
                K=K,
                width=camera.width,
                height=camera.height,
                R_cam_world=R,
                t_cam_world=np.asarray(im.tvec),
                model=camera.model,
                distortion=distortion,
                camera_id=im.camera_id,
                image_id=im.image_id,
            )
        )
    return views


register_reader("colmap", read_colmap_cloud, folder_probe=is_colmap_model)
