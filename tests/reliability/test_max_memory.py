"""``executor.max_memory`` / ``fusion run --max-memory``: parsing, chunk sizes and tasks in
flight lowered to fit, and a budget that cannot be met refused before anything is written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fusion.cli import main
from fusion.config import ExecutorConfig
from fusion.errors import ConfigError, ResourceError
from fusion.io.las import write_las
from fusion.memory import MIN_CHUNK_POINTS, MiB, estimate_bytes, parse_bytes, plan_memory
from fusion.pipeline import load_plan
from fusion.types import Cloud


def _box_room(path: Path, n: int = 60_000) -> Path:
    """Points on the four walls of a 10 m box (axis-aligned: align finds yaw 0)."""
    rng = np.random.default_rng(0)
    xyz = rng.uniform(0, 10, (n, 3))
    side = rng.integers(0, 4, n)
    for k, (axis, value) in enumerate([(0, 0.0), (0, 10.0), (1, 0.0), (1, 10.0)]):
        xyz[side == k, axis] = value
    write_las(path, Cloud(xyz=xyz.round(3), scale=np.full(3, 0.001), offset=np.zeros(3)))
    return path


def _config(tmp_path: Path, lidar: Path, extra: str = "") -> Path:
    cfg = tmp_path / "mem.yaml"
    cfg.write_text(
        f"name: mem\nexecutor: {{type: local, workers: 1, max_in_flight: 4{extra}}}\n"
        f"stages:\n  align: {{type: align_axes, chunk_points: 1000000, "
        f"inputs: {{lidar: {lidar}}}}}\n"
    )
    return cfg


@pytest.mark.parametrize(
    ("text", "value"),
    [("4GiB", 4 << 30), ("512MB", 512_000_000), ("1.5G", 1_500_000_000), (1000, 1000)],
)
def test_sizes_parse(text: str | int, value: int) -> None:
    assert parse_bytes(text) == value
    assert ExecutorConfig(max_memory=text).max_memory == value


def test_bad_size_is_a_config_error_naming_the_key(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("executor: {max_memory: lots}\nstages:\n  scene: {type: synth}\n")
    with pytest.raises(ConfigError) as info:
        load_plan(cfg)
    assert info.value.key == "executor.max_memory"
    assert "lots" in str(info.value)


def test_flag_overrides_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lidar = _box_room(tmp_path / "room.las", 2000)
    cfg = _config(tmp_path, lidar, ", max_memory: 64GiB")
    assert load_plan(cfg).config.executor.max_memory == 64 << 30
    out = tmp_path / "run"
    assert main(["-q", "run", str(cfg), "--out", str(out), "--max-memory", "lots"]) == 2
    err = capsys.readouterr().err
    assert "executor.max_memory" in err and "lots" in err
    assert not out.exists()


def test_plan_lowers_chunks_then_tasks_in_flight() -> None:
    big = plan_memory("x", budget=None, chunk_points=10**6, max_in_flight=4, bytes_per_point=100)
    assert (big.chunk_points, big.max_in_flight, big.shrunk) == (10**6, 4, False)
    fit = plan_memory(
        "x", budget=600 * MiB, chunk_points=10**6, max_in_flight=4, bytes_per_point=100
    )
    assert MIN_CHUNK_POINTS <= fit.chunk_points < 10**6 and fit.max_in_flight == 4
    assert fit.estimate_bytes <= 600 * MiB
    tight = plan_memory(
        "x", budget=400 * MiB, chunk_points=10**6, max_in_flight=4, bytes_per_point=100
    )
    assert tight.max_in_flight < 4 and tight.chunk_points >= MIN_CHUNK_POINTS
    assert tight.estimate_bytes <= 400 * MiB
    need = estimate_bytes(MIN_CHUNK_POINTS, 1, 100, 10 * MiB)
    with pytest.raises(ResourceError, match="needs about"):
        plan_memory(
            "x",
            budget=need - 1,
            chunk_points=10**6,
            max_in_flight=4,
            bytes_per_point=100,
            held_bytes=10 * MiB,
        )


def test_small_budget_shrinks_what_align_uses(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lidar = _box_room(tmp_path / "room.las")
    out = tmp_path / "run"
    cfg = _config(tmp_path, lidar)
    assert main(["-q", "run", str(cfg), "--out", str(out), "--max-memory", "400MiB"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    used = manifest["metrics"]["align"]["memory"]
    assert used["budget_bytes"] == 400 * MiB and used["shrunk"]
    assert MIN_CHUNK_POINTS <= used["chunk_points"] < 1_000_000
    assert used["max_in_flight"] < 4
    assert used["estimate_bytes"] <= 400 * MiB


def test_impossible_budget_fails_before_start(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lidar = _box_room(tmp_path / "room.las", 2000)
    out = tmp_path / "run"
    code = main(
        ["-q", "run", str(_config(tmp_path, lidar)), "--out", str(out), "--max-memory", "100MiB"]
    )
    err = capsys.readouterr().err
    assert code == ResourceError.exit_code == 7
    assert "align_axes needs about" in err and "100 MiB" in err
    assert not out.exists()  # nothing written: not even the run directory


def test_a_later_chunked_stage_is_checked_before_the_first_stage_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """align reads the synth stage's LiDAR, which does not exist yet: the least any chunked
    stage needs is still checked before synth (a minute here, hours on real data) runs."""
    cfg = tmp_path / "later.yaml"
    cfg.write_text(
        "name: later\nstages:\n  scene: {type: synth}\n"
        "  align: {type: align_axes, inputs: {lidar: scene.lidar}}\n"
    )
    out = tmp_path / "run"
    code = main(["-q", "run", str(cfg), "--out", str(out), "--max-memory", "200MiB"])
    assert code == ResourceError.exit_code
    assert "align_axes needs about" in capsys.readouterr().err
    assert not out.exists()
