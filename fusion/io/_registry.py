"""The reader/writer registries behind :func:`fusion.io.read_cloud` and :func:`write_cloud`."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from fusion.errors import InputError
from fusion.registry import Registry
from fusion.types import Cloud

Reader = Callable[..., Cloud]
"""``reader(path, **options) -> Cloud``; raises :class:`InputError` on bad input."""
Writer = Callable[..., None]
"""``writer(path, cloud, **options)``; writes atomically (temp name, then rename)."""


READERS: Registry[Reader] = Registry("reader", group="fusion.readers")
"""Format name → reader. Format names are lower-case extensions without the dot (``las``)."""
WRITERS: Registry[Writer] = Registry("writer", group="fusion.writers")
"""Format name → writer."""
_FOLDER_FORMATS: dict[str, Callable[[Path], bool]] = {}


def register_reader(
    fmt: str, reader: Reader, *, folder_probe: Callable[[Path], bool] | None = None
) -> None:
    """Register ``reader`` for format ``fmt``; ``folder_probe`` recognises folder formats."""
    READERS.register(fmt.lower(), reader)
    if folder_probe is not None:
        _FOLDER_FORMATS[fmt.lower()] = folder_probe


def register_writer(fmt: str, writer: Writer) -> None:
    """Register ``writer`` for format ``fmt``."""
    WRITERS.register(fmt.lower(), writer)


def cloud_format(path: str | Path) -> str:
    """The registry key for ``path``: its extension, or a folder format's name.

    Raises:
        InputError: the extension (or folder) is not a known point-cloud format.
    """
    p = Path(path)
    if p.is_dir():
        for fmt, probe in _FOLDER_FORMATS.items():
            if probe(p):
                return fmt
        raise InputError(
            p, "folder is not a known point-cloud format", expected="a COLMAP model folder"
        )
    fmt = p.suffix.lower().lstrip(".")
    if fmt not in READERS and fmt not in WRITERS:
        known = ", ".join(sorted(set(READERS) | set(WRITERS)))
        raise InputError(p, f"unknown point-cloud file type '.{fmt}'", expected=f"one of {known}")
    return fmt


def read_cloud(path: str | Path, **options: Any) -> Cloud:
    """Read a whole point-cloud file (or COLMAP folder) into a :class:`Cloud`.

    Raises:
        InputError: missing file, unknown type, or malformed content.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(p, "file does not exist")
    fmt = cloud_format(p)
    if fmt not in READERS:
        raise InputError(p, f"fusion can write '.{fmt}' but not read it")
    return READERS[fmt](p, **options)


def write_cloud(path: str | Path, cloud: Cloud, **options: Any) -> Path:
    """Write ``cloud`` to ``path`` in the format of its extension, atomically.

    Raises:
        InputError: unknown output type.
    """
    p = Path(path)
    fmt = p.suffix.lower().lstrip(".")
    if fmt not in WRITERS:
        raise InputError(
            p, f"cannot write file type '.{fmt}'", expected="one of " + ", ".join(WRITERS.names())
        )
    WRITERS[fmt](p, cloud, **options)
    return p
