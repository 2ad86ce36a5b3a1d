"""Memory budgets of chunked stages (``executor.max_memory`` / ``fusion run --max-memory``).

A chunked stage's peak memory is estimated, before it starts, as::

    BASE_BYTES + held + in_flight × (WORKER_BYTES + chunk × bytes_per_point)
                      + chunk × bytes_per_point                      (the chunk being written)

``held`` is what the stage keeps whole (the fused voxel table, the clip reference cloud);
``bytes_per_point`` is each stage's peak allocation per chunk point, rounded up.
Given a budget, the chunk size is lowered first (down to :data:`MIN_CHUNK_POINTS`), then the
tasks in flight (down to 1); if even that does not fit, :class:`ResourceError` is raised before
the stage writes anything. The figures are rough (±50 %): a budget, not a guarantee.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from fusion.config import ExecutorConfig
from fusion.config import parse_bytes as parse_bytes  # sizes are parsed with the config
from fusion.errors import ResourceError

MiB = 1 << 20
BASE_BYTES = 256 * MiB
"""The main process: interpreter, numpy, laspy, open3d and friends."""
WORKER_BYTES = 64 * MiB
"""One worker process beyond its chunk (forked: most pages are shared with the main one)."""
MIN_BYTES_PER_POINT = 100
"""The least bytes a point of any chunked stage (align); the floor of :func:`check_floor`."""
MIN_CHUNK_POINTS = 50_000
"""Chunks are not made smaller than this (or the configured size, if smaller) to fit."""


@dataclass(frozen=True)
class MemoryPlan:
    """The chunk size and tasks in flight a stage runs with, and its memory estimate.

    Attributes:
        stage: the stage type.
        chunk_points: points per chunk actually used.
        max_in_flight: tasks in flight actually used.
        estimate_bytes: the estimated peak with these (see the module docstring).
        held_bytes: the part the stage keeps whole.
        budget_bytes: the budget, or None without one.
        shrunk: whether the configured chunk size or tasks in flight were lowered to fit.
    """

    stage: str
    chunk_points: int
    max_in_flight: int
    estimate_bytes: int
    held_bytes: int
    budget_bytes: int | None
    shrunk: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (for the stage's metrics)."""
        return asdict(self)


def estimate_bytes(chunk_points: int, in_flight: int, bytes_per_point: int, held: int) -> int:
    """The peak-memory estimate of the module docstring, in bytes."""
    chunk = chunk_points * bytes_per_point
    return BASE_BYTES + held + in_flight * (WORKER_BYTES + chunk) + chunk


def plan_memory(
    stage: str,
    *,
    budget: int | None,
    chunk_points: int,
    max_in_flight: int,
    bytes_per_point: int,
    held_bytes: int = 0,
) -> MemoryPlan:
    """The largest chunk size (then tasks in flight) up to the configured ones that fits.

    Raises:
        ResourceError: even ``min(chunk_points, MIN_CHUNK_POINTS)`` points a chunk with one
            task in flight exceeds ``budget``; says what it needs and what was given.
    """
    est = estimate_bytes(chunk_points, max_in_flight, bytes_per_point, held_bytes)
    if budget is None or est <= budget:
        return MemoryPlan(stage, chunk_points, max_in_flight, est, held_bytes, budget, False)
    smallest = min(chunk_points, MIN_CHUNK_POINTS)
    for in_flight in range(max_in_flight, 0, -1):
        room = budget - BASE_BYTES - held_bytes - in_flight * WORKER_BYTES
        fits = min(chunk_points, room // (bytes_per_point * (in_flight + 1)))
        if fits >= smallest:
            est = estimate_bytes(fits, in_flight, bytes_per_point, held_bytes)
            return MemoryPlan(stage, int(fits), in_flight, est, held_bytes, budget, True)
    need = estimate_bytes(smallest, 1, bytes_per_point, held_bytes)
    raise ResourceError(
        f"stage {stage} needs about {need / MiB:,.0f} MiB at the least ({smallest:,} points a "
        f"chunk, 1 task in flight, {held_bytes / MiB:,.0f} MiB held whole, "
        f"{BASE_BYTES / MiB:,.0f} MiB for the process) but the memory budget "
        f"(executor.max_memory / --max-memory) is {budget / MiB:,.0f} MiB"
    )


def plan_for(
    stage: str, executor: ExecutorConfig, chunk_points: int, bytes_per_point: int, held: int = 0
) -> MemoryPlan:
    """:func:`plan_memory` under ``executor``'s budget and tasks in flight."""
    return plan_memory(
        stage,
        budget=executor.max_memory,
        chunk_points=chunk_points,
        max_in_flight=executor.max_in_flight,
        bytes_per_point=bytes_per_point,
        held_bytes=held,
    )


def check_floor(stage: str, budget: int) -> None:
    """Refuse a budget below what any chunked stage needs whatever its input (one task in
    flight on the smallest chunks at the smallest bytes a point, nothing held whole): checked
    before a run starts, for stages whose inputs do not exist yet.

    Raises:
        ResourceError: ``budget`` is below that floor.
    """
    plan_memory(
        stage,
        budget=budget,
        chunk_points=MIN_CHUNK_POINTS,
        max_in_flight=1,
        bytes_per_point=MIN_BYTES_PER_POINT,
    )


def executor_for(config: ExecutorConfig, plan: MemoryPlan) -> ExecutorConfig:
    """``config`` with the plan's tasks in flight (and no more workers than that)."""
    return config.model_copy(
        update={
            "max_in_flight": plan.max_in_flight,
            "workers": min(config.workers, plan.max_in_flight),
        }
    )
