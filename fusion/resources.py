"""Measuring wall time and peak memory (this process plus its children) around a block."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

import psutil


def _memory_bytes(p: psutil.Process) -> int:
    """Proportional set size where the OS reports it (Linux), else resident set size.

    PSS splits pages shared between processes (forked workers share their parent's pages
    copy-on-write) among them, so the sum over a process tree counts every page once; a sum
    of RSS would count shared pages once per process.
    """
    try:
        pss = getattr(p.memory_full_info(), "pss", None)
    except (psutil.AccessDenied, OSError):
        pss = None
    return int(pss) if pss is not None else int(p.memory_info().rss)


def tree_rss_bytes(proc: psutil.Process | None = None) -> int:
    """Memory of ``proc`` (default: this process) plus all its descendants, in bytes
    (PSS where available, see :func:`_memory_bytes`)."""
    p = proc or psutil.Process()
    total = 0
    try:
        total += _memory_bytes(p)
        for child in p.children(recursive=True):
            try:
                total += _memory_bytes(child)
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                continue
    except (psutil.NoSuchProcess, psutil.AccessDenied):
        pass
    return total


@dataclass
class ResourceMonitor:
    """Samples the process tree's RSS every ``interval_s`` in a thread while in a ``with`` block.

    A sample reads every process's ``smaps_rollup``, which takes milliseconds for a large
    process, so the wait after a sample is also at least ``max_overhead_factor`` times the
    sample's own duration: the monitor stays within about 1 / (1 + factor) of a core and does
    not slow the work it measures (sampling a few large worker processes every 20 ms would
    take most of a core).

    Attributes after exit: ``wall_s`` (seconds), ``peak_rss_bytes`` (max of the summed RSS of
    this process and its children), ``start_rss_bytes``.
    """

    interval_s: float = 0.02
    max_overhead_factor: float = 19.0
    wall_s: float = 0.0
    peak_rss_bytes: int = 0
    start_rss_bytes: int = 0
    _stop: threading.Event = field(default_factory=threading.Event, repr=False)
    _thread: threading.Thread | None = field(default=None, repr=False)
    _t0: float = field(default=0.0, repr=False)

    def _sample(self) -> None:
        proc = psutil.Process()
        wait = self.interval_s
        while not self._stop.wait(wait):
            t = time.perf_counter()
            self.peak_rss_bytes = max(self.peak_rss_bytes, tree_rss_bytes(proc))
            wait = max(self.interval_s, self.max_overhead_factor * (time.perf_counter() - t))

    def __enter__(self) -> ResourceMonitor:
        self.start_rss_bytes = tree_rss_bytes()
        self.peak_rss_bytes = self.start_rss_bytes
        self._stop.clear()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._t0 = time.perf_counter()
        self._thread.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.wall_s = time.perf_counter() - self._t0
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self.peak_rss_bytes = max(self.peak_rss_bytes, tree_rss_bytes())

    @property
    def peak_rss_mb(self) -> float:
        """Peak summed RSS in MiB."""
        return self.peak_rss_bytes / 2**20


def check_disk_space(folder: Path | str, need_bytes: int, *, what: str) -> None:
    """Refuse to start writing ``what`` when ``folder``'s file system has less free space than
    ``need_bytes`` (plus 1 %).

    Raises:
        ResourceError: not enough free space, with both figures in the message.
    """
    import shutil

    from fusion.errors import ResourceError

    target = Path(folder)
    while not target.exists() and target != target.parent:
        target = target.parent
    free = shutil.disk_usage(target).free
    if free < need_bytes * 1.01:
        raise ResourceError(
            f"{what} needs about {need_bytes / 2**20:,.0f} MiB but only {free / 2**20:,.0f} MiB "
            f"are free on the file system of {target}"
        )
