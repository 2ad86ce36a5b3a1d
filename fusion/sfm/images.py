"""The image folder of a reconstruction: which files are images, their sizes and EXIF.

Only headers are read here (Pillow opens lazily): an image whose header claims an absurd size is
refused before any pixel is decoded, and files that are not images are skipped with a warning
that names them.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from fusion.errors import InputError

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".webp")
"""File name endings taken as images (case-insensitive)."""

_EXIF_IFD = 0x8769
_GPS_IFD = 0x8825
_TAG_MAKE, _TAG_MODEL = 0x010F, 0x0110
_TAG_FOCAL, _TAG_FOCAL_35 = 0x920A, 0xA405


@dataclass(frozen=True)
class ImageInfo:
    """One image of the folder, from its header only.

    Attributes:
        name: file name relative to the image folder.
        width: width in pixels.
        height: height in pixels.
        camera: EXIF ``Make Model`` ("" when absent).
        focal_mm: EXIF focal length in mm, if present.
        focal_35mm: EXIF 35 mm-equivalent focal length in mm, if present.
        gps: (latitude°, longitude°, altitude m) from EXIF GPS (WGS84), if present.
    """

    name: str
    width: int
    height: int
    camera: str = ""
    focal_mm: float | None = None
    focal_35mm: float | None = None
    gps: tuple[float, float, float] | None = None

    @property
    def focal_px(self) -> float | None:
        """Focal length in pixels from the 35 mm-equivalent focal length (36 mm frame width
        along the longer side), or None when EXIF does not say."""
        if self.focal_35mm is None or self.focal_35mm <= 0:
            return None
        return float(self.focal_35mm) / 36.0 * max(self.width, self.height)


def _rational(value: object) -> float | None:
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, ZeroDivisionError):
        return None


def _dms(values: object, ref: object) -> float | None:
    try:
        d, m, s = (float(v) for v in values)  # type: ignore[attr-defined]
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    deg = d + m / 60.0 + s / 3600.0
    return -deg if str(ref).upper() in ("S", "W") else deg


def _gps(exif: Image.Exif) -> tuple[float, float, float] | None:
    try:
        g = exif.get_ifd(_GPS_IFD)
    except (KeyError, ValueError, TypeError):
        return None
    if not g or 2 not in g or 4 not in g:
        return None
    lat = _dms(g[2], g.get(1, "N"))
    lon = _dms(g[4], g.get(3, "E"))
    if lat is None or lon is None:
        return None
    alt = _rational(g.get(6)) or 0.0
    if g.get(5) in (1, b"\x01"):
        alt = -alt
    return lat, lon, alt


def read_image_info(path: Path, *, max_pixels: int) -> ImageInfo | None:
    """Header and EXIF of one image; None when the file is not an image Pillow can open.

    Raises:
        InputError: the header claims more than ``max_pixels`` pixels (refused before decoding).
    """
    try:
        with Image.open(path) as im:
            width, height = im.size
            exif = im.getexif()
    except Image.DecompressionBombError as exc:
        raise InputError(path, f"image is too large to decode ({exc})") from exc
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError):
        return None
    if width <= 0 or height <= 0:
        return None
    if width * height > max_pixels:
        raise InputError(
            path,
            f"image header says {width}x{height} pixels",
            field="size",
            expected=f"at most {max_pixels:,} pixels (raise max_image_pixels to allow more)",
        )
    make = str(exif.get(_TAG_MAKE, "")).strip("\x00 ")
    model = str(exif.get(_TAG_MODEL, "")).strip("\x00 ")
    try:
        sub = exif.get_ifd(_EXIF_IFD)
    except (KeyError, ValueError, TypeError):
        sub = {}
    return ImageInfo(
        name=path.name,
        width=int(width),
        height=int(height),
        camera=f"{make} {model}".strip(),
        focal_mm=_rational(sub.get(_TAG_FOCAL)),
        focal_35mm=_rational(sub.get(_TAG_FOCAL_35)),
        gps=_gps(exif),
    )


def list_images(folder: str | Path, *, max_pixels: int = 100_000_000) -> list[ImageInfo]:
    """The images of ``folder`` (not recursive), sorted by name.

    Files that are not images (by extension or because they do not open) are skipped and named
    in one warning.

    Raises:
        InputError: the folder does not exist, or holds no image, or an image is too large.
    """
    root = Path(folder)
    if not root.is_dir():
        raise InputError(root, "not a folder" if root.exists() else "folder does not exist")
    infos: list[ImageInfo] = []
    skipped: list[str] = []
    for p in sorted(root.iterdir()):
        if not p.is_file() or p.name.startswith("."):
            continue
        info = (
            read_image_info(p, max_pixels=max_pixels)
            if p.suffix.lower() in IMAGE_SUFFIXES
            else None
        )
        if info is None:
            skipped.append(p.name)
        else:
            infos.append(info)
    if skipped:
        log.warning(
            "%s: skipped %d file(s) that are not readable images: %s",
            root,
            len(skipped),
            ", ".join(skipped),
        )
    if not infos:
        raise InputError(
            root,
            "holds no images",
            expected="JPEG/PNG/TIFF photos (" + ", ".join(IMAGE_SUFFIXES) + ")",
        )
    return infos


def read_image_rgb(path: str | Path, *, max_pixels: int = 100_000_000) -> np.ndarray:
    """Decode an image as (H, W, 3) uint8 RGB after checking its header size.

    Raises:
        InputError: not an image, or larger than ``max_pixels``.
    """
    p = Path(path)
    if read_image_info(p, max_pixels=max_pixels) is None:
        raise InputError(p, "not a readable image")
    with Image.open(p) as im:
        return np.asarray(im.convert("RGB"))
