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


def test_registration_error_against_the_truth(run: Path, tmp_path: Path) -> None:
    """A registration.json off the truth by a known turn and scale is measured as such, in the
    LiDAR file frame and in an axis-aligned frame."""
    import numpy as np

    from fusion.metrics.evaluate import MetricsOptions, evaluate
    from fusion.synth import load_truth
    from fusion.types import Sim3

    truth_path = run / "scene" / "truth.json"
    truth = load_truth(truth_path)
    T_file = Sim3(1.0, np.eye(3), truth.lidar_offset) @ truth.T_lidar_photo
    c, s = np.cos(np.radians(0.5)), np.sin(np.radians(0.5))
    turn = Sim3(1.002, np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]), np.zeros(3))
    T_aligned = Sim3.from_yaw(np.radians(12.0), truth.lidar_offset + 1.0)
    cases = [(T_file, None, "LiDAR file"), (T_aligned @ T_file, T_aligned, "axis-aligned LiDAR")]
    for T_true, T_al, frame in cases:
        reg = tmp_path / "registration.json"
        reg.write_text(json.dumps({"T_target_source": (T_true @ turn).to_dict()}))
        al = None
        if T_al is not None:
            al = tmp_path / "yaw.json"
            al.write_text(json.dumps({"T_aligned_input": T_al.to_dict()}))
        r = evaluate(
            run / "scene" / "lidar.las",
            MetricsOptions(k=8, max_points=5_000),
            truth=truth_path,
            registration=reg,
            alignment=al,
        )["registration"]
        assert r["frame"] == frame
        assert abs(r["rotation_deg"] - 0.5) < 1e-6
        assert abs(r["scale_rel"] - 0.002) < 1e-9
