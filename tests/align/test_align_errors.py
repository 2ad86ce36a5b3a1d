"""Only real input problems are InputError (exit 3); a bug in fusion's own code, in the parent
or inside a worker process, surfaces as an internal error (exit 1, traceback under --debug)."""

from __future__ import annotations

from pathlib import Path

import pytest
from align_data import room_points, write_cloud_las

import fusion.align.axes as axes
from fusion.cli import main
from fusion.errors import InputError
from fusion.parallel import ChunkFailed, LocalExecutor


def _raise_type_error(task: object) -> object:
    raise TypeError(f"a bug in the code, not the data ({task})")


@pytest.fixture(scope="module")
def small_room(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("room") / "room.las"
    write_cloud_las(path, room_points(40_000, 12.0, seed=2))
    return path


def test_a_type_error_in_a_worker_is_not_retried_nor_wrapped() -> None:
    with LocalExecutor(1, retries=2) as ex, pytest.raises(TypeError, match="a bug") as err:
        list(ex.map(_raise_type_error, [1, 2]))
    assert not isinstance(err.value, (InputError, ChunkFailed))


def test_a_bug_inside_an_analysis_worker_is_an_internal_error(
    small_room: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    monkeypatch.setattr(axes, "_analyse_chunk", _raise_type_error)  # forked workers inherit it
    out = tmp_path / "out" / "aligned.las"
    rc = main(["-q", "align-axes", str(small_room), str(out), "--workers", "2"])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert "internal error: TypeError" in err and "bad input" not in err
    assert not out.exists()


def test_a_bug_in_the_rotated_write_is_an_internal_error_with_a_traceback(
    small_room: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    def broken(*args: object) -> None:
        raise TypeError("a bug in the rotation")

    monkeypatch.setattr(axes, "_rotate_records", broken)
    out = tmp_path / "out" / "aligned.las"
    rc = main(["-q", "--debug", "align-axes", str(small_room), str(out), "--workers", "1"])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert "internal error: TypeError: a bug in the rotation" in err
    assert "Traceback" in err
    assert not out.exists() and not list(out.parent.glob(".aligned*"))
