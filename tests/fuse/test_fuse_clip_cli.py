"""`fusion clip` / `fusion fuse` through the CLI: results, and bad input → exit code, message
naming the file, no output written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fusion.cli import main
from fusion.io import read_cloud, write_cloud
from fusion.types import Cloud


@pytest.fixture
def clouds(tmp_path: Path) -> Path:
    rng = np.random.default_rng(0)
    write_cloud(tmp_path / "lidar.las", Cloud(xyz=rng.uniform(0, 4, (20_000, 3))))
    ref = rng.uniform(1, 3, (3000, 3))
    write_cloud(tmp_path / "photo.ply", Cloud(xyz=ref, rgb=np.full((3000, 3), 200, np.uint8)))
    write_cloud(tmp_path / "far.ply", Cloud(xyz=ref + 100.0))
    write_cloud(tmp_path / "flat.ply", Cloud(xyz=np.c_[ref[:, :2], np.zeros(3000)]))
    write_cloud(tmp_path / "empty.ply", Cloud(xyz=np.empty((0, 3))))
    return tmp_path


def test_clip_and_fuse_commands(clouds: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = clouds / "clipped.las"
    assert (
        main(
            [
                "-q",
                "clip",
                str(clouds / "lidar.las"),
                "--hull-of",
                str(clouds / "photo.ply"),
                "--margin",
                "0",
                "--out",
                str(out),
                "--workers",
                "0",
            ]
        )
        == 0
    )
    kept = read_cloud(out).xyz
    assert 0 < len(kept) < 20_000 and kept.min() >= 0.99 and kept.max() <= 3.01
    assert "kept" in capsys.readouterr().out
    fused = clouds / "fused.ply"
    assert (
        main(
            [
                "-q",
                "fuse",
                str(out),
                str(clouds / "photo.ply"),
                "--out",
                str(fused),
                "--voxel-size",
                "0.2",
                "--workers",
                "0",
                "--colour",
                "nearest",
            ]
        )
        == 0
    )
    got = read_cloud(fused)
    assert int(got.attributes["count"].sum()) == len(kept) + 3000
    coloured = got.attributes["colour_source"] > 0
    assert got.rgb is not None and coloured.mean() > 0.9 and np.all(got.rgb[coloured] == 200)


@pytest.mark.parametrize(
    "cmd, name, message",
    [
        (["clip", "lidar.las", "--hull-of", "far.ply"], "far.ply", "different frames"),
        (["clip", "lidar.las", "--hull-of", "flat.ply"], "flat.ply", "degenerate hull"),
        (["clip", "lidar.las", "--hull-of", "empty.ply"], "empty.ply", "no points"),
        (["fuse", "lidar.las", "far.ply"], "far.ply", "different frames"),
        (["fuse", "lidar.las", "empty.ply"], "empty.ply", "no points"),
    ],
)
def test_bad_input_exits_non_zero_naming_the_file(
    clouds: Path, capsys: pytest.CaptureFixture[str], cmd: list[str], name: str, message: str
) -> None:
    args = [cmd[0]] + [str(clouds / c) if c.endswith((".las", ".ply")) else c for c in cmd[1:]]
    out = clouds / "out.las"
    rc = main(["-q", *args, "--out", str(out), "--workers", "0"])
    err = capsys.readouterr().err
    assert rc == 3
    assert name in err and message in err
    assert not list(clouds.glob("*out*"))
