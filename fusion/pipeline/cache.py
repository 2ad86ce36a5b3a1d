"""Content hashes and the stage cache: a stage is not recomputed when its record's key (type,
resolved config, seed, input hashes, fusion version) is unchanged and its artefacts are intact."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fusion.atomic import write_json_atomic

STAGE_RECORD = ".stage.json"


def hash_path(path: Path, chunk_bytes: int = 1 << 22) -> str:
    """sha256 of a file's content, or of a folder's (relative names + contents, sorted)."""
    h = hashlib.sha256()
    if path.is_dir():
        for child in sorted(p for p in path.rglob("*") if p.is_file()):
            h.update(str(child.relative_to(path)).encode())
            h.update(hash_path(child).encode())
        return h.hexdigest()
    with path.open("rb") as f:
        while block := f.read(chunk_bytes):
            h.update(block)
    return h.hexdigest()


def stat_sig(path: Path) -> list[int]:
    """[files, total bytes, newest mtime ns] of a file or folder: a cheap change signature."""
    if path.is_dir():
        files = [p for p in path.rglob("*") if p.is_file()]
        return [
            len(files),
            sum(p.stat().st_size for p in files),
            max((p.stat().st_mtime_ns for p in files), default=0),
        ]
    st = path.stat()
    return [1, st.st_size, st.st_mtime_ns]


class HashCache:
    """Content hashes of files keyed by (path, size, mtime), kept in the run directory."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.entries: dict[str, Any] = {}
        if path.is_file():
            try:
                self.entries = json.loads(path.read_text())
            except (OSError, ValueError):
                self.entries = {}

    def get(self, target: Path) -> str:
        """The content hash of ``target``, computed only when it changed."""
        key = str(target.resolve())
        sig = stat_sig(target)
        hit = self.entries.get(key)
        if hit and hit[0] == sig:
            return str(hit[1])
        digest = hash_path(target)
        self.entries[key] = [sig, digest]
        return digest

    def save(self) -> None:
        """Persist the cache (atomically)."""
        write_json_atomic(self.path, self.entries)


@dataclass
class StageRecord:
    """What a finished stage left: written to ``<stage>/.stage.json`` and to the manifest."""

    name: str
    type: str
    key: str
    status: str
    wall_s: float
    peak_rss_mb: float
    artefacts: dict[str, str]
    artefact_hashes: dict[str, str]
    artefact_sigs: dict[str, list[int]]
    inputs: dict[str, str]
    transforms: dict[str, Any]
    metrics: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return dict(self.__dict__)


def stage_key(
    type_name: str, config: dict[str, Any], seed: int, input_hashes: Mapping[str, str], ver: str
) -> str:
    """The cache key of a stage: sha256 of its type, resolved config, seed, input hashes and
    the fusion version ``ver``."""
    payload = {
        "type": type_name,
        "config": config,
        "seed": seed,
        "inputs": dict(sorted(input_hashes.items())),
        "fusion": ver,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def load_record(stage_dir: Path) -> StageRecord | None:
    """The record of a stage folder, or None when it has none or it is unreadable."""
    path = stage_dir / STAGE_RECORD
    if not path.is_file():
        return None
    try:
        return StageRecord(**json.loads(path.read_text()))
    except (OSError, ValueError, TypeError):
        return None


def record_intact(record: StageRecord, stage_dir: Path) -> bool:
    """Whether every artefact of ``record`` is in ``stage_dir`` with its recorded signature."""
    for name, rel in record.artefacts.items():
        p = stage_dir / rel
        if not p.exists() or stat_sig(p) != record.artefact_sigs.get(name):
            return False
    return True
