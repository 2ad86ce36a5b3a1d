from __future__ import annotations

import os
from pathlib import Path

import pytest

import fusion.atomic as atomic
from fusion.atomic import atomic_path, write_text_atomic


def test_the_file_is_synced_before_the_rename_and_the_folder_after(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[tuple[str, str]] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd: int) -> None:
        target = os.readlink(f"/proc/self/fd/{fd}")
        calls.append(("fsync", Path(target).name))
        real_fsync(fd)

    def replace(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
        calls.append(("replace", Path(dst).name))
        real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "fsync", fsync)
    monkeypatch.setattr(atomic.os, "replace", replace)
    out = tmp_path / "out.json"
    write_text_atomic(out, "{}")
    assert out.read_text() == "{}"
    names = [c for c in calls]
    i_replace = names.index(("replace", "out.json"))
    synced_file = [n for op, n in names[:i_replace] if op == "fsync"]
    assert any(n.startswith(".out.tmp-") for n in synced_file), names
    assert ("fsync", tmp_path.name) in names[i_replace + 1 :], names


def test_a_failed_write_leaves_the_previous_file(tmp_path: Path) -> None:
    out = tmp_path / "a.txt"
    out.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(out) as tmp:
        tmp.write_text("half")
        raise RuntimeError("interrupted")
    assert out.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
