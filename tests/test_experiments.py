from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from fusion.errors import ConfigError
from fusion.experiments import load_experiments, run_experiments

REPO = Path(__file__).resolve().parents[1]
TINY = {
    "building": {
        "length": 6.0,
        "width": 5.0,
        "height": 2.6,
        "yaw_deg": 17.0,
        "ground_margin": 1.0,
        "openings": [],
    },
    "lidar": {
        "format": "las",
        "angular_resolution_deg": 0.6,
        "stations": [{"position": [-2.0, -1.5, 1.4]}, {"position": [1.8, 1.2, 1.5]}],
    },
    "photos": {"count": 1, "width": 32, "height": 24, "ring_heights": [1.0], "distance": 1.9},
    "photo_cloud": {"points": 500},
}


def _write(tmp: Path) -> Path:
    base = {
        "name": "b",
        "stages": {
            "scene": {"type": "synth", "scene": TINY},
            "metrics": {
                "type": "metrics",
                "k": 8,
                "max_points": 20_000,
                "inputs": {"cloud": "scene.lidar", "truth": "scene.truth"},
            },
        },
    }
    (tmp / "base.yaml").write_text(yaml.safe_dump(base, sort_keys=False))
    bench = {"name": "bench", "type": "bench", "size": [1.6, 0.4, 0.45], "position": [-1.0, 1.2]}
    box = {"name": "box", "type": "box", "size": [0.8, 0.6, 0.7], "position": [1.0, -1.0]}
    exp = {
        "name": "t",
        "base": "base.yaml",
        "out": str(tmp / "out"),
        "repetitions": 2,
        "seed": 10,
        "parallel": 2,
        "scenes": {
            "bench": {
                "stages.scene.scene.objects": [bench],
                "stages.scene.scene.target_object": "bench",
            },
            "box": {"stages.scene.scene.objects": [box], "stages.scene.scene.target_object": "box"},
        },
        "variants": {"k8": {}, "k16": {"stages.metrics.k": 16}},
    }
    (tmp / "exp.yaml").write_text(yaml.safe_dump(exp, sort_keys=False))
    return tmp / "exp.yaml"


@pytest.mark.slow
def test_experiments_run_resume_and_aggregate(tmp_path: Path) -> None:
    exp = _write(tmp_path)
    counts = run_experiments(exp)
    assert counts == {"total": 8, "skipped": 0, "ran": 8, "failed": 0}
    # An interrupted experiment: one run lost its results; only that one runs again.
    lost = tmp_path / "out" / "box" / "k16" / "rep1"
    shutil.rmtree(lost)
    kept = tmp_path / "out" / "bench" / "k8" / "rep0" / "manifest.json"
    before = kept.stat().st_mtime_ns
    assert run_experiments(exp) == {"total": 8, "skipped": 7, "ran": 1, "failed": 0}
    assert kept.stat().st_mtime_ns == before
    assert json.loads((lost / "manifest.json").read_text())["status"] == "complete"
    seeds = {
        json.loads((tmp_path / "out" / "bench" / "k8" / f"rep{r}" / "manifest.json").read_text())[
            "config"
        ]["seed"]
        for r in (0, 1)
    }
    assert seeds == {10, 11}
    proc = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "aggregate_report.py"), str(exp)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    md = (tmp_path / "out" / "aggregate.md").read_text()
    assert "Object sizes against the truth" in md and "| bench | k16 | bench | length |" in md
    assert "aggregate.html" in proc.stdout
    csv_rows = (tmp_path / "out" / "aggregate.csv").read_text().splitlines()
    assert csv_rows[0] == "scene,variant,metric,mean,std,n" and len(csv_rows) > 20


def test_bad_experiment_override_is_a_config_error(tmp_path: Path) -> None:
    exp = _write(tmp_path)
    data = yaml.safe_load(exp.read_text())
    data["variants"]["bad"] = {"stages.metrics.kk": 3}
    exp.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ConfigError, match="stages.metrics.kk: unknown key 'kk'; did you mean 'k'"):
        load_experiments(exp)
