"""Stage folders that never lose a complete result.

Each run of a stage writes into a new version folder ``<run>/.NAME.v-ID/``. ``<run>/NAME`` is a
symbolic link to the current version, replaced by one ``os.replace`` of a new link once the new
version is complete, so at every instant ``<run>/NAME`` is the previous complete result or the
new one. Versions no link points to (a failed or killed run's) are removed under the run lock.
A stage folder written by an older fusion (a real folder) is moved to a version first; a kill
right then leaves no link, and :func:`recover` points one at the newest complete version.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import uuid
from pathlib import Path

from fusion.atomic import fsync_path
from fusion.pipeline.cache import load_record, record_intact

log = logging.getLogger(__name__)

_LEFTOVERS = ("v-*", "tmp-*", "old-*", "link-*")


def new_version(run_dir: Path, name: str) -> Path:
    """A new, empty version folder of stage ``name``."""
    path = run_dir / f".{name}.v-{uuid.uuid4().hex[:8]}"
    path.mkdir()
    return path


def publish(run_dir: Path, name: str, version: Path) -> None:
    """Make ``version`` (complete, with its record) the stage's result, atomically, and remove
    the versions it replaces."""
    link = run_dir / name
    tmp_link = run_dir / f".{name}.link-{uuid.uuid4().hex[:8]}"
    os.symlink(version.name, tmp_link)
    try:
        if link.is_dir() and not link.is_symlink():  # an older fusion's real folder
            os.replace(link, run_dir / f".{name}.v-{uuid.uuid4().hex[:8]}")
        os.replace(tmp_link, link)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_link.unlink()
        raise
    fsync_path(run_dir)
    remove_leftovers(run_dir, name)


def current_version(run_dir: Path, name: str) -> Path | None:
    """The version folder ``<run>/NAME`` points to (or the folder itself), None without one."""
    link = run_dir / name
    if link.is_symlink():
        target = run_dir / os.readlink(link)
        return target if target.is_dir() else None
    return link if link.is_dir() else None


def recover(run_dir: Path, name: str) -> None:
    """Give stage ``name`` back its result after a kill inside :func:`publish`: with no (or a
    dangling) link, point it at the newest complete version left. Call under the run lock."""
    link = run_dir / name
    if current_version(run_dir, name) is not None:
        return
    if link.is_symlink():
        link.unlink()
    complete = []
    for version in run_dir.glob(f".{name}.v-*"):
        record = load_record(version)
        if record is not None and record_intact(record, version):
            complete.append(version)
    if complete:
        newest = max(complete, key=lambda v: (v / ".stage.json").stat().st_mtime_ns)
        log.info("stage %s: restoring its result from %s", name, newest.name)
        publish(run_dir, name, newest)


def remove_leftovers(run_dir: Path, name: str) -> None:
    """Remove stage ``name``'s folders no link points to: versions of failed or killed runs,
    replaced versions, and an older fusion's ``.NAME.tmp-*`` / ``.NAME.old-*``. Call under
    the run lock (another run's folders in flight would look the same)."""
    keep = current_version(run_dir, name)
    for pattern in _LEFTOVERS:
        for stale in run_dir.glob(f".{name}.{pattern}"):
            if keep is not None and stale.name == keep.name:
                continue
            log.debug("removing %s", stale.name)
            if stale.is_symlink() or not stale.is_dir():
                stale.unlink(missing_ok=True)
            else:
                shutil.rmtree(stale, ignore_errors=True)
