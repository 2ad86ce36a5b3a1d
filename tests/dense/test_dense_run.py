"""run_dense end to end on a tiny scene: outputs, resume after a kill, the stage."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from dense_scenes import make_sfm_folder

from fusion.config import ExecutorConfig
from fusion.dense import DenseOptions, run_dense
from fusion.errors import MissingDependency
from fusion.io import read_cloud

FAST = DenseOptions(num_depths=24, refine_passes=1, pyramid_levels=1)
INLINE = ExecutorConfig(workers=1)


def test_outputs(tiny_sfm: Path, tmp_path: Path) -> None:
    r = run_dense(tiny_sfm, tmp_path / "out", FAST, executor=INLINE, progress=False)
    s = json.loads(r.summary_path.read_text())
    assert s["path"] == "cpu" and s["images"] == 4 and s["points"] > 1000 and s["time_s"] > 0
    cloud = read_cloud(r.cloud)
    assert len(cloud) == s["points"]
    assert cloud.rgb is not None and cloud.normals is not None
    assert cloud.attributes["n_views"].min() >= 3
    assert set(cloud.attributes) >= {"n_views", "confidence"}
    assert json.loads(r.cameras.read_text())["cameras"][0]["name"] == "view_0.png"
    # The plane the views see: z ≈ 4 at x = y = 0, normal (0, -0.35, -1) normalised.
    n = np.array([0.0, -0.35, -1.0]) / np.linalg.norm([0.0, -0.35, -1.0])
    dist = np.abs(cloud.xyz @ n - n @ np.array([0.0, 0.0, 4.0]))
    assert np.median(dist) < 0.004 and np.percentile(dist, 95) < 0.02


@pytest.mark.slow
def test_worker_processes_give_the_same_cloud(tiny_sfm: Path, tmp_path: Path) -> None:
    # Two workers: undistortion and depth maps run in fork-server processes.
    inline = run_dense(tiny_sfm, tmp_path / "inline", FAST, executor=INLINE, progress=False)
    pool = ExecutorConfig(workers=2)
    r = run_dense(tiny_sfm, tmp_path / "pool", FAST, executor=pool, progress=False)
    a, b = read_cloud(inline.cloud), read_cloud(r.cloud)
    assert len(a) == len(b) > 1000
    assert np.array_equal(a.xyz, b.xyz) and np.array_equal(a.rgb, b.rgb)
    assert r.summary["timings_s"]["prepare_cpu"] > 0
    assert all(s["cpu_s"] > 0 and not s["cached"] for s in r.summary["per_image"])


def test_max_cost_is_applied_at_fusion_and_reuses_the_cached_maps(
    tiny_sfm: Path, tmp_path: Path
) -> None:
    loose = run_dense(tiny_sfm, tmp_path / "out", FAST, executor=INLINE, progress=False)
    tight_opts = FAST.model_copy(update={"max_cost": 0.05})
    tight = run_dense(tiny_sfm, tmp_path / "out", tight_opts, executor=INLINE, progress=False)
    assert all(s["cached"] for s in tight.summary["per_image"])
    assert 0 < tight.summary["points"] < loose.summary["points"]


_CHILD = """
import sys
sys.path.insert(0, {tests!r})
from fusion.config import ExecutorConfig
from fusion.dense import DenseOptions, run_dense
run_dense({sfm!r}, {out!r}, DenseOptions(num_depths=48, pyramid_levels=1),
          executor=ExecutorConfig(workers=1), progress=False)
"""


@pytest.mark.slow
def test_resume_after_a_kill_between_reference_images(tmp_path: Path) -> None:
    sfm = make_sfm_folder(tmp_path / "scene", n_views=6)
    out = tmp_path / "out"
    code = _CHILD.format(tests=str(Path(__file__).parent), sfm=str(sfm), out=str(out))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    child = subprocess.Popen([sys.executable, "-c", code], env=env)
    deadline = time.monotonic() + 120
    maps = out / "depth_maps"
    while time.monotonic() < deadline and not list(maps.glob("[0-9]*.npz")):
        assert child.poll() is None, "the run ended before writing a depth map"
        time.sleep(0.02)
    child.send_signal(signal.SIGKILL)
    child.wait()
    done = sorted(p.name for p in maps.glob("[0-9]*.npz"))  # not a temporary file cut short
    assert 1 <= len(done) < 6
    assert not (out / "dense_cloud.ply").exists()  # killed before fusion: no half result
    opts = DenseOptions(num_depths=48, pyramid_levels=1)
    r = run_dense(sfm, out, opts, executor=ExecutorConfig(workers=1), progress=False)
    assert not list(maps.glob(".*"))  # a map cut short by the kill was cleaned up
    cached = [s["cached"] for s in r.summary["per_image"]]
    assert sum(cached) == len(done) and not all(cached)
    fresh = run_dense(sfm, tmp_path / "fresh", opts, executor=INLINE, progress=False)
    assert r.summary["points"] == fresh.summary["points"]


def test_cuda_path_without_cuda_says_so(tiny_sfm: Path, tmp_path: Path) -> None:
    import pycolmap

    if pycolmap.has_cuda:
        pytest.skip("pycolmap has CUDA here")
    with pytest.raises(MissingDependency, match="CUDA"):
        run_dense(tiny_sfm, tmp_path / "out", DenseOptions(path="cuda"), progress=False)
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_stage_in_a_pipeline(tiny_sfm: Path, tmp_path: Path) -> None:
    from fusion.pipeline import execute, plan_run

    cfg = {
        "name": "dense_test",
        "executor": {"workers": 1},
        "stages": {
            "dense": {
                "type": "dense",
                "inputs": {"sfm_model": str(tiny_sfm / "sparse")},
                "num_depths": 24,
                "refine_passes": 1,
                "pyramid_levels": 1,
            }
        },
    }
    execute(plan_run(cfg), tmp_path / "run", progress=False)
    stage = tmp_path / "run" / "dense"
    summary = json.loads((stage / "dense_summary.json").read_text())
    assert summary["images"] == 4 and summary["points"] > 1000
    assert len(list((stage / "depth_maps").glob("*.npz"))) == 4
    assert not (tmp_path / "run" / ".dense.depth-cache").exists()
