"""Per-image depth maps on disk: written atomically, reused when their key matches, so a killed
run resumes at the first reference image it had not finished."""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from fusion.atomic import atomic_path

log = logging.getLogger(__name__)


def task_key(data: Any) -> str:
    """A stable hash of JSON-ready data (what a depth map depends on)."""
    text = json.dumps(data, sort_keys=True, default=_jsonable)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return np.round(obj.astype(np.float64), 12).tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")


def save_depth(
    path: Path, key: str, depth: np.ndarray, cost: np.ndarray, normal: np.ndarray
) -> None:
    """Write one image's depth (float32), cost and normals (float16) under ``key``."""
    with atomic_path(path) as tmp, tmp.open("wb") as f:
        np.savez(
            f,
            key=np.array(key),
            depth=depth.astype(np.float32),
            cost=cost.astype(np.float16),
            normal=normal.astype(np.float16),
        )


def load_depth(path: Path, key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(depth, cost, normal) float32 when ``path`` holds a map made under ``key``; else None
    (missing, unreadable, or made from other inputs or options)."""
    if not path.is_file():
        return None
    try:
        with np.load(path) as z:
            if str(z["key"]) != key:
                log.info("%s: made with other inputs or options; recomputing", path.name)
                return None
            return (
                z["depth"].astype(np.float32),
                z["cost"].astype(np.float32),
                z["normal"].astype(np.float32),
            )
    except (OSError, ValueError, KeyError) as exc:
        log.warning("%s: unreadable cached depth map (%s); recomputing", path, exc)
        return None
