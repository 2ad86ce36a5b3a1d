"""Memory budgets of chunked stages (``executor.max_memory`` / ``fusion run --max-memory``).

A chunked stage's peak memory is estimated, before it starts, as::

    BASE_BYTES + held + in_flight × (WORKER_BYTES + chunk × bytes_per_point)
                      + chunk × bytes_per_point                      (the chunk being written)

``held`` is what the stage keeps whole (the fused voxel table, the clip reference cloud);
``bytes_per_point`` was measured per stage (tracemalloc peaks at two chunk sizes, rounded up).
Given a budget, the chunk size is lowered first (down to :data:`MIN_CHUNK_POINTS`), then the
tasks in flight (down to 1); if even that does not fit, :class:`ResourceError` is raised before
the stage writes anything. The figures are rough (±50 %): a budget, not a guarantee.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fusion.errors import ResourceError

if TYPE_CHECKING:
    from fusion.config import ExecutorConfig

MiB = 1 << 20
BASE_BYTES = 256 * MiB
"""The main process: interpreter, numpy, laspy, open3d and friends."""
WORKER_BYTES = 64 * MiB
"""One worker process beyond its chunk (forked: most pages are shared with the main one)."""
MIN_BYTES_PER_POINT = 100
"""The least bytes a point of any chunked stage (align); the floor of :func:`check_floor`."""
MIN_CHUNK_POINTS = 50_000
"""Chunks are not made smaller than this (or the configured size, if smaller) to fit."""

_UNITS = {
    "": 1,
    "b": 1,
    "k": 1000,
    "kb": 1000,
    "m": 1000**2,
    "mb": 1000**2,
    "g": 1000**3,
    "gb": 1000**3,
    "t": 1000**4,
    "tb": 1000**4,
    "kib": 1 << 10,
    "mib": 1 << 20,
    "gib": 1 << 30,
    "tib": 1 << 40,
}
_SIZE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([a-zA-Z]*)\s*$")


def parse_bytes(value: int | float | str) -> int:
    """``4GiB``, ``512MB``, ``1.5G``, ``2_000_000`` or an int → bytes (K/M/G/T are powers of
    1000, KiB/MiB/GiB/TiB of 1024).

    Raises:
        ValueError: not a positive size.
    """
    if isinstance(value, bool):
        raise ValueError(f"expected a size such as '4GiB' or '512MB', got {value!r}")
    if isinstance(value, (int, float)):
        number, unit = float(value), ""
    else:
        m = _SIZE.match(value.replace("_", ""))
        if m is None or m.group(2).lower() not in _UNITS:
            raise ValueError(f"expected a size such as '4GiB' or '512MB', got {value!r}")
        number, unit = float(m.group(1)), m.group(2).lower()
    total = number * _UNITS[unit]
    if not math.isfinite(total) or total > 2**63:
        raise ValueError(f"expected a size below 8 EiB, got {value!r}")
    size = int(total)
    if size <= 0:
        raise ValueError(f"expected a positive size, got {value!r}")
    return size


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


def cloud_points(path: Path) -> int:
    """The number of points of a cloud file: the LAS/LAZ header's count, else an upper bound
    from the file size (12 bytes a point: three float32)."""
    from fusion.io.las import las_info

    if path.suffix.lower() in (".las", ".laz"):
        return int(las_info(path).point_count)
    return max(path.stat().st_size // 12, 1)


def whole_cloud_bytes(path: Path, bytes_per_point: int = 100) -> int:
    """Memory of a cloud read whole (xyz float64, colour, a few attributes, temporaries)."""
    return cloud_points(path) * bytes_per_point


def executor_for(config: ExecutorConfig, plan: MemoryPlan) -> ExecutorConfig:
    """``config`` with the plan's tasks in flight (and no more workers than that)."""
    return config.model_copy(
        update={
            "max_in_flight": plan.max_in_flight,
            "workers": min(config.workers, plan.max_in_flight),
        }
    )
