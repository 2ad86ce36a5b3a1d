from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pipeline_stages  # noqa: F401  registers the test stage
import pytest

from fusion.cli import build_parser, main

FUSION = [sys.executable, "-m", "fusion.cli"]


def test_help_lists_every_command_and_its_options(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    top = capsys.readouterr().out
    commands = ["run", "config", "stages", "synth", "info", "convert"]
    for cmd in commands:
        assert cmd in top
    parser = build_parser()
    for argv in (
        ["run"],
        ["config", "show"],
        ["config", "validate"],
        ["stages"],
        ["synth"],
        ["info"],
        ["convert"],
    ):
        with pytest.raises(SystemExit):
            main([*argv, "--help"])
        text = capsys.readouterr().out
        assert "usage: fusion" in text and "--quiet" in text, argv
    assert parser.prog == "fusion"


def test_run_help_documents_options(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = capsys.readouterr().out
    assert "--set KEY=VALUE" in text and "override a config field" in text
    assert "--force" in text and "recompute every stage" in text


@pytest.mark.parametrize(
    ("body", "key"),
    [
        ("stages:\n  a: {type: write_lines, cuont: 3}\n", "stages.a.cuont"),
        ("stages:\n  a: {type: write_lines, count: abc}\n", "stages.a.count"),
        ("stages:\n  a: {type: write_lines, voxel_size_m: -2}\n", "stages.a.voxel_size_m"),
    ],
)
def test_bad_config_exits_2_with_one_line_and_no_run_dir(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], body: str, key: str
) -> None:
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(body)
    out = tmp_path / "run"
    code = main(["run", str(cfg), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith(f"fusion: error: bad.yaml: {key}: "), err
    assert "Traceback" not in err[0]
    assert not out.exists()


def test_subprocess_bad_config_has_no_traceback(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("stages:\n  s: {type: synht}\n")
    proc = subprocess.run(
        [*FUSION, "config", "validate", str(cfg)], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "stages.s.type: unknown stage type 'synht'" in proc.stderr


def test_run_then_cached_and_config_show(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "ok.yaml"
    cfg.write_text("name: ok\nstages:\n  a: {type: write_lines}\n")
    out = tmp_path / "run"
    assert main(["-q", "run", str(cfg), "--out", str(out), "--set", "a.count=4"]) == 0
    assert len((out / "a" / "lines.txt").read_text().splitlines()) == 4
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["stages"][0]["status"] == "ran"
    assert main(["-q", "run", str(cfg), "--out", str(out), "--set", "a.count=4"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["stages"][0]["status"] == "cached"
    capsys.readouterr()
    assert main(["config", "show", str(cfg), "--docs"]) == 0
    shown = capsys.readouterr().out
    assert "count: 3" in shown and "How many lines to write." in shown
    assert main(["stages", "write_lines"]) == 0
    assert "voxel_size_m" in capsys.readouterr().out


def test_info_and_convert(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import numpy as np

    from fusion.io.las import read_las, write_las
    from fusion.types import Cloud

    c = Cloud(xyz=np.random.default_rng(0).uniform(0, 10, (100, 3)), offset=np.zeros(3))
    write_las(tmp_path / "a.las", c)
    assert main(["info", str(tmp_path / "a.las")]) == 0
    assert json.loads(capsys.readouterr().out)["points"] == 100
    assert (
        main(
            [
                "-q",
                "convert",
                str(tmp_path / "a.las"),
                str(tmp_path / "b.laz"),
                "--chunk-points",
                "30",
            ]
        )
        == 0
    )
    np.testing.assert_array_equal(
        read_las(tmp_path / "b.laz").xyz, read_las(tmp_path / "a.las").xyz
    )
    code = main(["info", str(tmp_path / "missing.las")])
    assert code == 3
    assert "missing.las: file does not exist" in capsys.readouterr().err


DEMO = Path(__file__).resolve().parents[1] / "configs" / "demo.yaml"


@pytest.mark.parametrize(
    ("override", "key", "expected"),
    [
        (
            "scene.scene.lidar.angular_resolution_deg=-0.2",
            "stages.scene.scene.lidar.angular_resolution_deg",
            "expected a positive number",
        ),
        ("scene.scene.photos.cuont=3", "stages.scene.scene.photos.cuont", "did you mean 'count'"),
        ("align.chunk_points=lots", "stages.align.chunk_points", "expected an integer"),
        ("align.bin_deg=0.07", "stages.align.bin_deg", "must divide 90"),
    ],
)
def test_demo_config_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], override: str, key: str, expected: str
) -> None:
    out = tmp_path / "run"
    code = main(["run", str(DEMO), "--out", str(out), "--set", override])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith(f"fusion: error: demo.yaml: {key}: "), err
    assert expected in err[0]
    assert not out.exists()


def test_demo_config_validates(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "validate", str(DEMO)]) == 0
    text = capsys.readouterr().out
    assert "align.inputs.lidar <- scene.lidar" in text


def test_stages_register_lists_every_registrator_with_its_options(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["stages", "register"]) == 0
    out = capsys.readouterr().out
    assert "registrator types" in out
    for name in ("ransac_fpfh", "icp_point_to_plane", "deepgmr", "rpmnet"):
        assert f"\n    {name}: " in out, name
    assert "solve (Literal, default 'ml')" in out and "ml_points" in out
    assert main(["stages", "synth"]) == 0
    assert "registrator types" not in capsys.readouterr().out


def test_a_closed_pipe_is_not_an_error() -> None:
    """`fusion stages register | head -1`: the reader leaves early; no "internal error",
    exit 0. (A 4 KiB pipe, so that the 18 KB of help cannot all fit before it closes.)"""
    import fcntl
    import os

    read_fd, write_fd = os.pipe()
    fcntl.fcntl(write_fd, fcntl.F_SETPIPE_SZ, 4096)
    proc = subprocess.Popen(
        [*FUSION, "stages", "register"], stdout=write_fd, stderr=subprocess.PIPE
    )
    os.close(write_fd)
    with os.fdopen(read_fd, "rb") as reader:
        assert reader.readline().startswith(b"register:")
    assert proc.stderr is not None
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 0 and err == "", err
