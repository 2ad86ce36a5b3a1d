"""Atomic outputs: write to a temporary name beside the target, rename when complete."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from fusion.errors import ConfigError, InputError


def temp_name(path: Path) -> Path:
    """A hidden temporary sibling of ``path`` that keeps its suffix (readers key on it)."""
    return path.with_name(f".{path.stem}.tmp-{uuid.uuid4().hex[:8]}{path.suffix}")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write; on success it is renamed to ``path``.

    The file is flushed to disk (fsync) before the rename and the folder after it, so that
    after a crash ``path`` holds either the previous complete file or the new complete one,
    never a renamed but empty or partial file. On any exception the temporary file is removed
    and ``path`` is left untouched.
    """
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(final)
    try:
        yield tmp
        fsync_path(tmp)
        os.replace(tmp, final)
        fsync_path(final.parent)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def fsync_path(path: Path) -> None:
    """Flush a file's (or a folder's entries') data to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_folder(final: Path, marker: Path) -> Iterator[Path]:
    """Yield a temporary sibling folder; on success it replaces ``final`` (renames only).

    An existing ``final`` is replaced only when it is empty or an earlier output of the same
    kind (``marker``, a file inside or beside it, exists), so a mistyped ``--out`` never
    deletes a user's folder.

    Raises:
        ConfigError: ``final`` exists and is something else.
    """
    if final.exists() and (not final.is_dir() or (any(final.iterdir()) and not marker.is_file())):
        raise ConfigError(
            f"output folder {final} exists and is not an earlier output (no {marker.name}); "
            "refusing to replace it: choose a new or empty folder"
        )
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.with_name(f".{final.name}.tmp-{uuid.uuid4().hex[:8]}")
    tmp.mkdir()
    try:
        yield tmp
        old = None
        if final.exists():
            old = final.with_name(f".{final.name}.old-{uuid.uuid4().hex[:8]}")
            os.replace(final, old)
        os.replace(tmp, final)
        fsync_path(final.parent)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the final path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json_atomic(path: str | os.PathLike[str], data: Any) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically; returns the final path."""
    return write_text_atomic(
        path, json.dumps(data, indent=2, sort_keys=False, default=_json_default)
    )


def _json_default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")


def read_json_object(path: Path) -> dict[str, Any]:
    """A JSON file whose top level is an object.

    Raises:
        InputError: the file is missing, unreadable, not JSON, or not an object.
    """
    if not path.is_file():
        raise InputError(path, "file does not exist")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(path, f"not readable JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise InputError(path, "expected a JSON object at the top level")
    return data
