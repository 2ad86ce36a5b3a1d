from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from fusion.errors import InputError
from fusion.parallel import ChunkFailed, DaskExecutor, LocalExecutor


def square(x: int) -> int:
    return x * x


def die_once(arg: tuple[str, int]) -> int:
    """Kills its own worker process the first time it sees task 3 (a marker file remembers)."""
    marker, x = arg
    if x == 3 and not Path(marker).exists():
        Path(marker).write_text("died")
        os.kill(os.getpid(), signal.SIGKILL)
    return x * x


def always_fails(x: int) -> int:
    raise RuntimeError(f"bad chunk {x}")


def bad_input(x: int) -> int:
    raise InputError("scan.las", "corrupt points", field="points")


@pytest.mark.parametrize("workers", [0, 2])
def test_results_come_in_task_order(workers: int) -> None:
    with LocalExecutor(workers, max_in_flight=3) as ex:
        assert list(ex.map(square, range(20))) == [x * x for x in range(20)]


def test_a_dying_worker_is_replaced_and_its_chunk_retried(tmp_path: Path) -> None:
    marker = str(tmp_path / "marker")
    with LocalExecutor(2, max_in_flight=4, retries=2) as ex:
        out = list(ex.map(die_once, [(marker, x) for x in range(8)]))
    assert out == [x * x for x in range(8)]
    assert Path(marker).exists()  # the worker really died once


def test_a_chunk_that_keeps_failing_names_itself() -> None:
    with LocalExecutor(2, retries=1) as ex, pytest.raises(ChunkFailed) as err:
        list(ex.map(always_fails, [1, 2, 3], describe=lambda x: f"points[{x}:{x + 1}]"))
    assert "points[1:2]" in str(err.value) and "2 tries" in str(err.value)


def test_input_errors_are_not_retried() -> None:
    with LocalExecutor(2) as ex, pytest.raises(InputError, match="scan.las"):
        list(ex.map(bad_input, [1, 2]))


def test_dask_executor_orders_results_and_reports_failures() -> None:
    with DaskExecutor(None, workers=2, max_in_flight=3, retries=1) as ex:
        assert list(ex.map(square, range(10))) == [x * x for x in range(10)]
        with pytest.raises(ChunkFailed, match="task 2 failed"):
            list(ex.map(always_fails, [2]))
