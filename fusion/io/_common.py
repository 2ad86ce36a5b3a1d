"""Helpers shared by the readers and writers: opening files with a clear error, colour
conversion, attribute names and types."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import IO

import numpy as np

from fusion.errors import InputError
from fusion.types import U8

log = logging.getLogger(__name__)


def storable_values(values: np.ndarray) -> np.ndarray:
    """Attribute values in a dtype that point-cloud formats store: booleans as uint8, floats
    narrower than 32 bits as float32, anything else unchanged."""
    if values.dtype.kind == "b":
        return values.astype(np.uint8)
    if values.dtype.kind == "f" and values.dtype.itemsize < 4:
        return values.astype(np.float32)
    return values


def check_attribute_name(
    path: Path, name: str, taken: set[str], what: str, *, fold_case: bool = False
) -> None:
    """Refuse an attribute name that the format cannot write as ``what`` (``"a PLY property"``)
    or that is already ``taken`` by a column fusion writes itself (compared in lower case with
    ``fold_case``, for formats whose names are case-insensitive)."""
    if not name or any(ch.isspace() for ch in name) or not name.isascii():
        raise InputError(
            path,
            f"attribute name {name!r} cannot be {what} name",
            field=f"attributes.{name}",
            expected="a non-empty ASCII name without spaces",
        )
    if (name.lower() if fold_case else name) in taken:
        raise InputError(
            path,
            f"attribute {name!r} clashes with {what} fusion writes itself",
            field=f"attributes.{name}",
        )


def unstorable_attribute(path: Path, name: str, dtype: np.dtype, fmt: str) -> InputError:
    """The error for an attribute whose dtype the format ``fmt`` cannot store."""
    return InputError(
        path,
        f"attribute {name!r} has dtype {dtype}, which {fmt} cannot store",
        field=f"attributes.{name}",
        expected="a bool, integer or float dtype",
    )


def to_uint8_colour(channels: Sequence[np.ndarray]) -> U8:
    """Stack colour channels into (N, 3) uint8.

    Floats in 0..1 are scaled by 255 (floats above 1 are taken as 0..255); integers wider than
    8 bits whose values exceed 255 are taken as 16-bit and keep their high byte; everything is
    clipped to 0..255.
    """
    arr = np.column_stack([np.asarray(c) for c in channels])
    if arr.dtype == np.uint8:
        return arr
    if arr.dtype.kind == "f":
        vals = arr.astype(np.float64)
        finite = vals[np.isfinite(vals)]
        if finite.size and finite.max() > 1.0:
            log.debug("float colours above 1.0: taking them as 0..255")
        else:
            vals = vals * 255.0
        return np.clip(np.rint(np.nan_to_num(vals)), 0, 255).astype(np.uint8)
    if arr.dtype.kind == "b":
        return arr.astype(np.uint8) * np.uint8(255)
    ints = arr.astype(np.int64)
    if arr.dtype.itemsize > 1 and ints.size and ints.max() > 255:
        ints = ints >> 8
    return np.clip(ints, 0, 255).astype(np.uint8)


def open_binary(path: Path) -> IO[bytes]:
    """Open ``path`` for binary reading; an OS error becomes an :class:`InputError`."""
    try:
        return path.open("rb")
    except OSError as exc:
        raise InputError(path, f"cannot open file: {exc.strerror or exc}") from exc
