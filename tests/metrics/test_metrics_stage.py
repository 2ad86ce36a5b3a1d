from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from fusion.pipeline import execute, load_plan

SCENE = {
    "seed": 3,
    "building": {
        "length": 6.0,
        "width": 5.0,
        "height": 2.6,
        "yaw_deg": 12.0,
        "ground_margin": 1.0,
        "openings": [],
    },
    "objects": [
        {"name": "bench", "type": "bench", "size": [1.6, 0.4, 0.45], "position": [-1.2, 1.4]},
        {"name": "statue", "type": "statue", "size": [0.6, 0.5, 1.4], "position": [0.8, -0.6]},
    ],
    "target_object": "statue",
    "lidar": {
        "format": "las",
        "angular_resolution_deg": 0.4,
        "stations": [{"position": [-2.0, -1.5, 1.4]}, {"position": [1.8, 1.2, 1.5]}],
    },
    "photos": {"count": 2, "width": 64, "height": 48, "ring_heights": [1.0], "distance": 1.9},
    "photo_cloud": {"points": 2000},
}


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
