"""A Dask worker process killed mid-task: the task is retried and the results are identical;
a chunk that kills its worker every time fails with an error naming its index range."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from fusion.parallel import ChunkFailed, DaskExecutor


def _die_once(arg: tuple[str, int]) -> int:
    marker, x = arg
    if x == 3 and not Path(marker).exists():
        Path(marker).write_text("died")
        os.kill(os.getpid(), signal.SIGKILL)
    return x * x


def _always_die(x: int) -> int:
    os.kill(os.getpid(), signal.SIGKILL)
    return x


def test_a_killed_dask_worker_is_replaced_and_its_task_retried(tmp_path: Path) -> None:
    marker = str(tmp_path / "marker")
    with DaskExecutor(None, workers=2, max_in_flight=4, retries=2) as ex:
        out = list(ex.map(_die_once, [(marker, x) for x in range(8)]))
        assert out == [x * x for x in range(8)]
        assert Path(marker).exists()  # a worker really died
        with pytest.raises(ChunkFailed) as err:
            list(ex.map(_always_die, [5], describe=lambda x: f"points[{x * 10}:{x * 10 + 10}]"))
    assert "points[50:60]" in str(err.value)
