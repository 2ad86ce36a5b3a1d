"""Executors for chunked work: local worker processes or a Dask cluster, same results.

Both run a picklable top-level function over a sequence of tasks with at most
``max_in_flight`` tasks submitted and not yet consumed, and yield results **in task order**,
so memory stays flat however many tasks there are and outputs do not depend on the executor.
A task whose worker fails is retried up to ``retries`` times (a dead local worker process
breaks the pool: the pool is rebuilt and the outstanding tasks resubmitted); a task that keeps
failing raises :class:`ChunkFailed` naming the task. Fusion's own errors (bad input) and
programming errors (:data:`PROGRAMMING_ERRORS`) are not retried and surface unchanged.
"""

from __future__ import annotations

import itertools
import logging
import multiprocessing as mp
import sys
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Generic, Protocol, TypeVar

from fusion.config import ExecutorConfig
from fusion.errors import FusionError
from fusion.optional import optional_import

log = logging.getLogger(__name__)
T = TypeVar("T")
R = TypeVar("R")


class ChunkFailed(FusionError):
    """A chunk's task failed on every try; the message names the task (e.g. its index range)."""

    exit_code = 5


class Executor(Protocol):
    """Runs ``fn(task)`` for each task, yielding results in task order with bounded memory."""

    def map(
        self, fn: Callable[[T], R], tasks: Iterable[T], *, describe: Callable[[T], str] = str
    ) -> Iterator[R]:
        """Yield ``fn(task)`` for each task, in order."""
        ...

    def close(self) -> None:
        """Release workers."""
        ...


@dataclass
class _Slot(Generic[T]):
    index: int
    task: T
    future: Any
    tries: int = 1


PROGRAMMING_ERRORS: tuple[type[Exception], ...] = (
    TypeError,
    AttributeError,
    NameError,
    AssertionError,
    NotImplementedError,
)
"""Exceptions that mean a bug in the code run, not a flaky worker or bad data."""


def _not_retried(exc: BaseException) -> bool:
    """Fusion's own errors are properties of the data and programming errors are bugs: a retry
    gives the same result, and both surface unchanged (a bug as an internal error)."""
    return isinstance(exc, (FusionError, *PROGRAMMING_ERRORS))


class LocalExecutor:
    """Worker processes on this machine, bounded tasks in flight.

    Args:
        workers: number of worker processes (0 runs tasks inline in this process).
        max_in_flight: most tasks submitted and not yet yielded (≥ workers for full use).
        retries: extra tries for a task whose worker raised or died.
        preload: modules the fork server imports once so that workers start fast.
        start_method: ``auto`` (fork on Linux, else spawn), ``fork``, ``forkserver``, ``spawn``.
    """

    def __init__(
        self,
        workers: int = 2,
        max_in_flight: int = 4,
        retries: int = 2,
        preload: tuple[str, ...] = ("numpy", "fusion.align.chunk"),
        start_method: str = "auto",
    ) -> None:
        self.workers = workers
        self.preload = preload
        self.start_method = start_method
        self.max_in_flight = max(1, max_in_flight)
        self.retries = retries
        self._pool: ProcessPoolExecutor | None = None

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            methods = mp.get_all_start_methods()
            method = self.start_method
            if method == "auto":
                method = "fork" if sys.platform.startswith("linux") else "spawn"
            if method not in methods:
                method = "spawn"
            ctx = mp.get_context(method)
            if method == "forkserver" and self.preload:
                # Workers fork from a server that has imported these once: fast start-up.
                ctx.set_forkserver_preload(list(self.preload))
            self._pool = ProcessPoolExecutor(self.workers, mp_context=ctx)
        return self._pool

    def _restart_pool(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = None

    def map(
        self, fn: Callable[[T], R], tasks: Iterable[T], *, describe: Callable[[T], str] = str
    ) -> Iterator[R]:
        """Yield ``fn(task)`` in task order; at most ``max_in_flight`` tasks outstanding."""
        if self.workers == 0:
            for task in tasks:
                yield fn(task)
            return
        pending: deque[_Slot[T]] = deque()
        it = iter(enumerate(tasks))
        while True:
            for i, task in itertools.islice(it, self.max_in_flight - len(pending)):
                pending.append(_Slot(i, task, self._get_pool().submit(fn, task)))
            if not pending:
                return
            head = pending[0]
            try:
                result = head.future.result()
            except BrokenProcessPool as exc:
                self._on_broken_pool(fn, pending, describe, exc)
                continue
            except Exception as exc:
                if _not_retried(exc):
                    raise
                if head.tries > self.retries:
                    raise _failed(head, describe, exc) from exc
                log.warning("task %s failed (%s); retrying", describe(head.task), exc)
                head.tries += 1
                head.future = self._get_pool().submit(fn, head.task)
                continue
            pending.popleft()
            yield result

    def _on_broken_pool(
        self,
        fn: Callable[[T], R],
        pending: deque[_Slot[T]],
        describe: Callable[[T], str],
        exc: BaseException,
    ) -> None:
        head = pending[0]
        if head.tries > self.retries:
            raise _failed(head, describe, exc) from exc
        log.warning(
            "a worker process died during %s; restarting the pool and retrying", describe(head.task)
        )
        self._restart_pool()
        pool = self._get_pool()
        for slot in pending:
            done_ok = (
                slot.future.done()
                and not slot.future.cancelled()
                and (slot.future.exception() is None)
            )
            if not done_ok:
                slot.tries += 1 if slot is head else 0
                slot.future = pool.submit(fn, slot.task)

    def close(self) -> None:
        """Shut the worker processes down."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _failed(slot: _Slot[Any], describe: Callable[[Any], str], exc: BaseException) -> ChunkFailed:
    tries = f"{slot.tries} tr{'y' if slot.tries == 1 else 'ies'}"
    return ChunkFailed(
        f"task {describe(slot.task)} failed after {tries}: {type(exc).__name__}: {exc}"
    )


class DaskExecutor:
    """Tasks on a Dask cluster through ``distributed.Client``, bounded tasks in flight.

    Args:
        address: scheduler address; ``None`` starts a ``LocalCluster`` of ``workers`` processes.
        workers: LocalCluster size when no address is given.
        max_in_flight: most tasks submitted and not yet yielded.
        retries: Dask-level retries of a failed task (also covers lost workers).
    """

    def __init__(
        self,
        address: str | None = None,
        workers: int = 2,
        max_in_flight: int = 4,
        retries: int = 2,
    ) -> None:
        distributed = optional_import("distributed", "dist", "the dask executor")
        Client, LocalCluster = distributed.Client, distributed.LocalCluster
        self.max_in_flight = max(1, max_in_flight)
        self.retries = retries
        self._cluster = None
        if address:
            self.client = Client(address)
        else:
            self._cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            self.client = Client(self._cluster)

    def map(
        self, fn: Callable[[T], R], tasks: Iterable[T], *, describe: Callable[[T], str] = str
    ) -> Iterator[R]:
        """Yield ``fn(task)`` in task order; at most ``max_in_flight`` tasks outstanding."""
        pending: deque[tuple[T, Any]] = deque()
        it = iter(tasks)
        while True:
            for task in itertools.islice(it, self.max_in_flight - len(pending)):
                fut = self.client.submit(fn, task, pure=False, retries=self.retries)
                pending.append((task, fut))
            if not pending:
                return
            task, fut = pending.popleft()
            try:
                yield fut.result()
            except Exception as exc:
                if _not_retried(exc):
                    raise
                raise ChunkFailed(
                    f"task {describe(task)} failed after {self.retries + 1} tries: "
                    f"{type(exc).__name__}: {exc}"
                ) from exc

    def close(self) -> None:
        """Close the client (and the LocalCluster this executor started)."""
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()

    def __enter__(self) -> DaskExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_executor(
    config: ExecutorConfig, preload: tuple[str, ...] | None = None
) -> LocalExecutor | DaskExecutor:
    """Build the executor a config section asks for; ``preload``: the modules a local fork
    server imports once for its workers (default: :class:`LocalExecutor`'s)."""
    if config.type == "dask":
        return DaskExecutor(config.address, config.workers, config.max_in_flight, config.retries)
    extra = {} if preload is None else {"preload": preload}
    return LocalExecutor(
        config.workers,
        config.max_in_flight,
        config.retries,
        start_method=config.start_method,
        **extra,
    )
