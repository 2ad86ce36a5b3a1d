"""The run lock: one ``fusion run`` at a time in a run directory.

``<run>/.fusion.lock`` holds the owner's pid and is locked with ``flock``; the kernel releases
the lock when its owner dies, so a lock file left by a killed run is stale and taken over.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
from collections.abc import Iterator
from pathlib import Path

from fusion.errors import ConfigError

LOCK_FILE = ".fusion.lock"


def _holder(path: Path) -> str:
    try:
        text = path.read_text().strip()
    except OSError:
        return "another process"
    return f"pid {text}" if text else "another process"


def _acquire(path: Path) -> int:
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise ConfigError(
                f"the run directory is in use by {_holder(path)} (a `fusion run` into the same "
                "folder is still running); wait for it or choose another --out",
                file=path,
            ) from None
        try:  # the owner before us may have removed the file after we opened it: try again
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


@contextlib.contextmanager
def run_lock(run_dir: Path) -> Iterator[Path]:
    """Hold the lock of ``run_dir`` for the body (taking over a stale lock file).

    Raises:
        ConfigError: another live process holds it; names the lock file and its pid.
    """
    path = run_dir / LOCK_FILE
    fd = _acquire(path)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} on {socket.gethostname()}".encode())
        yield path
    finally:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
        os.close(fd)
