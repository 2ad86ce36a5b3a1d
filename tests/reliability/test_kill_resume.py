"""SIGKILL a real pipeline (synth → align_axes → metrics) at seeded random moments: nothing
partial sits under a final name, and a re-run finishes with the uninterrupted run's outputs
without redoing finished stages. For the local executor and a Dask LocalCluster."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from tiny_scene import tiny_scene

REPO = Path(__file__).resolve().parents[2]
# Artefacts that are byte-for-byte reproducible (yaw.json and metrics.json carry timings).
DETERMINISTIC = {"scene": None, "align": ("lidar", "yaw_histogram")}


def _config(executor: dict) -> dict:
    return {
        "name": "kill",
        "executor": executor,
        "stages": {
            "scene": {"type": "synth", "scene": tiny_scene(photos=2)},
            "align": {
                "type": "align_axes",
                "chunk_points": 20_000,
                "inputs": {"lidar": "scene.lidar"},
            },
            "metrics": {
                "type": "metrics",
                "k": 6,
                "max_points": 5000,
                "inputs": {"cloud": "align.lidar"},
            },
        },
    }


def _start(cfg: Path, out: Path) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "fusion.cli", "-q", "run", str(cfg), "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        cmd, cwd=cfg.parent, env=env, start_new_session=True, stderr=subprocess.PIPE
    )


def _sha(path: Path) -> str:
    from fusion.pipeline import hash_path

    return hash_path(path)


def _check_no_partial_results(run: Path) -> set[str]:
    """Every final-named stage folder is complete; returns the names of the complete stages."""
    complete = set()
    for d in run.iterdir():
        if d.name.startswith(".") or not d.is_dir():
            continue
        record = json.loads((d / ".stage.json").read_text())  # missing → a partial stage folder
        for name, rel in record["artefacts"].items():
            assert _sha(d / rel) == record["artefact_hashes"][name], (d.name, name)
        complete.add(d.name)
    manifest = run / "manifest.json"
    if manifest.exists():
        for rec in json.loads(manifest.read_text())["stages"]:
            for name, rel in rec["artefacts"].items():
                assert _sha(run / rec["name"] / rel) == rec["artefact_hashes"][name]
    for f in run.iterdir():  # the run's own files are whole JSON/YAML
        if f.suffix == ".json":
            json.loads(f.read_text())
    return complete


def _hashes(run: Path) -> dict[str, dict[str, str]]:
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["status"] == "complete"
    return {rec["name"]: rec["artefact_hashes"] for rec in manifest["stages"]}


@pytest.mark.slow
@pytest.mark.parametrize(
    "executor",
    [{"type": "local", "workers": 2}, {"type": "dask", "workers": 2}],
    ids=["local", "dask"],
)
def test_killed_run_resumes_to_the_uninterrupted_result(tmp_path: Path, executor: dict) -> None:
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump(_config(executor), sort_keys=False))
    t0 = time.perf_counter()
    base = _start(cfg, tmp_path / "base")
    assert base.wait(timeout=300) == 0, base.stderr.read() if base.stderr else ""
    duration = time.perf_counter() - t0
    expected = _hashes(tmp_path / "base")

    rng = random.Random(9)
    killed = 0
    for k, fraction in enumerate(sorted(rng.uniform(0.2, 0.9) for _ in range(2))):
        run = tmp_path / f"run{k}"
        proc = _start(cfg, run)
        time.sleep(fraction * duration)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            killed += 1
        proc.wait(timeout=60)
        done = _check_no_partial_results(run) if run.exists() else set()

        again = _start(cfg, run)
        assert again.wait(timeout=300) == 0, again.stderr.read() if again.stderr else ""
        _check_no_partial_results(run)
        got = _hashes(run)
        for stage, names in DETERMINISTIC.items():
            for name in names or expected[stage]:
                assert got[stage][name] == expected[stage][name], (stage, name)
        yaw = json.loads((run / "align" / "yaw.json").read_text())
        base_yaw = json.loads((tmp_path / "base" / "align" / "yaw.json").read_text())
        assert yaw["yaw_deg"] == base_yaw["yaw_deg"]
        assert set(got["metrics"]) == set(expected["metrics"])
        status = {
            r["name"]: r["status"]
            for r in json.loads((run / "manifest.json").read_text())["stages"]
        }
        for stage in done:
            assert status[stage] == "cached", (stage, status)
        assert not [p.name for p in run.iterdir() if ".tmp-" in p.name or ".old-" in p.name]
    assert killed >= 1  # at least one run really died mid-way
