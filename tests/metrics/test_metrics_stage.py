from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from tiny_scene import tiny_scene

from fusion.pipeline import execute, load_plan

SCENE = tiny_scene()


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("metrics")
    cfg = {
        "name": "m",
        "stages": {
            "scene": {"type": "synth", "scene": SCENE},
            "metrics": {
                "type": "metrics",
                "k": 10,
                "max_points": 50_000,
                "inputs": {
                    "cloud": "scene.lidar",
                    "reference": "scene.lidar",
                    "truth": "scene.truth",
                },
            },
        },
    }
    (folder / "cfg.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    execute(load_plan(folder / "cfg.yaml"), folder / "run", progress=False)
    return folder / "run"


def test_metrics_stage_writes_every_figure(run: Path) -> None:
    m = json.loads((run / "metrics" / "metrics.json").read_text())
    assert m["knn"]["k"] == 10 and m["knn"]["mean"] > 0
    assert set(m["features"]) >= {"planarity", "linearity", "sphericity"}
    # Against itself (same subset seed differs, so a subsample vs another subsample).
    assert m["c2c"]["precision"] > 0.95 and m["c2c"]["recall"] > 0.95
    names = {o["name"]: o for o in m["objects"]}
    bench = names["bench"]["sizes"]
    assert abs(bench[0]["pct_diff"]) < 2.0  # length 1.6 m measured from the LiDAR
    manifest = json.loads((run / "manifest.json").read_text())
    assert "fscore" in manifest["metrics"]["metrics"]


def test_metrics_and_report_commands(run: Path, tmp_path: Path, capsys) -> None:
    from fusion.cli import main

    out = tmp_path / "m.json"
    lidar = run / "scene" / "lidar.las"
    assert (
        main(
            [
                "-q",
                "metrics",
                str(lidar),
                "--reference",
                str(lidar),
                "--truth",
                str(run / "scene" / "truth.json"),
                "--k",
                "8",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "bench:" in text and "precision" in text
    assert json.loads(out.read_text())["knn"]["k"] == 8
    assert (
        main(["-q", "report", str(run), "--cloud", str(lidar), "--out", str(tmp_path / "rep")]) == 0
    )
    assert (tmp_path / "rep" / "report.html").stat().st_size > 100_000
    assert main(["-q", "report", str(tmp_path)]) == 2
