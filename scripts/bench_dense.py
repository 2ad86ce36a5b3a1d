"""Benchmark of the dense stage: fusion's CPU multi-view stereo against plain OpenCV SGBM.

Synthetic demo scene (24 photos at 800×600; fusion's own SfM cameras from the demo's
scene → frames → sfm stages, run once into bench_out/dense_demo unless --sfm-run names a run):

* fusion: `run_dense` with its defaults;
* SGBM peer: for each image, OpenCV StereoSGBM on the rectified pair with its best source view
  (the same view selection), disparities turned into a depth map of the image, and the depth
  maps fused by the same geometric consistency filter (at least 2 agreeing views);
* the SfM's sparse cloud and the scene generator's stand-in photo cloud.

Each dense method runs in a fresh process (wall time and peak memory of the process and its
workers). Every cloud is moved into the truth frame (the SfM clouds by the similarity of the
SfM camera centres to the true ones) and scored on the target object as ETH3D does: accuracy =
share of points within 5 cm of the object's box that lie within τ of any true surface;
completeness = share of the object's camera-visible surface samples within τ of the cloud;
F-score at τ = 0.25, 0.5, 1 and 2 % of the object's largest side.

Usage: .venv/bin/python scripts/bench_dense.py [--sfm-run DIR] [--out bench_out/bench_dense.json]
       [--methods fusion sgbm sparse standin]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench_common import REPO, print_table, run_measured, write_json

from fusion.io import read_cloud
from fusion.metrics.mvs import (
    align_by_centres,
    in_box,
    nearest_distance,
    read_mesh,
    sample_surface,
    score,
    surface_distance,
    visible_mask,
)
from fusion.sfm.export import load_cameras
from fusion.sfm.frames import frames_sidecar
from fusion.types import CameraView, Sim3

TAU_SHARES = (0.0025, 0.005, 0.01, 0.02)
BOX_MARGIN_M = 0.05

_FUSION = """
from fusion.config import ExecutorConfig
from fusion.dense import run_dense
r = run_dense({sfm!r}, {out!r}, executor=ExecutorConfig(workers=2), progress=False)
result.update(points=r.summary['points'], time_s=r.summary['time_s'], cloud=str(r.cloud))
"""

_SGBM = """
import sys
sys.path.insert(0, {scripts!r})
from dense_sgbm_peer import run_sgbm
result.update(run_sgbm({sfm!r}, {out!r}))
"""


def demo_sfm(run: Path) -> Path:
    """The demo's sfm folder, running its scene, frames and sfm stages when missing."""
    sfm = run / "sfm" / "sfm"
    if (sfm / "cameras.json").is_file():
        return sfm
    import yaml

    from fusion.pipeline import execute, plan_run

    cfg = yaml.safe_load((REPO / "configs" / "demo.yaml").read_text())
    cfg["stages"] = {k: cfg["stages"][k] for k in ("scene", "frames", "sfm")}
    execute(plan_run(cfg, source=REPO / "configs" / "demo.yaml"), run)
    return sfm


def truth_transform(run: Path, sfm: Path) -> Sim3:
    """T_truth_sfm from the SfM and true camera centres (frame k of the video is photo k // n)."""
    truth = json.loads((run / "scene" / "truth.json").read_text())
    true_views = [CameraView.from_dict(c) for c in truth["cameras"]]
    frames = json.loads(frames_sidecar(run / "frames" / "photos").read_text())
    per_photo = frames["frames_in_header"] // len(true_views)
    index = {f["name"]: f["index"] // per_photo for f in frames["frames"]}
    views = load_cameras(sfm / "cameras.json")
    pairs = [(i, index[v.name]) for i, v in enumerate(views) if v.name in index]
    return align_by_centres(views, true_views, pairs)


class Truth:
    """The object's surfaces, its visible surface samples, and its box, in the truth frame."""

    def __init__(self, run: Path) -> None:
        truth = json.loads((run / "scene" / "truth.json").read_text())
        name = truth["target_object"]["name"]
        obj = next(o for o in truth["objects"] if o["name"] == name)
        box = obj["box"]
        # truth.json's box "axes" is the object → scene rotation: its *columns* are the box's
        # axes (as ObjectTruth.contains reads it); in_box takes the axes as rows.
        self.box_centre = np.array(box["centre"])
        self.box_axes = np.array(box["axes"]).T
        self.box_half = np.array(box["half_extents"])
        size = obj["size"]
        self.largest_m = max(size["length"], size["width"], size["height"])
        self.taus = [s * self.largest_m for s in TAU_SHARES]
        self.scene = read_mesh(run / "scene" / "mesh_scene.ply")
        target = read_mesh(run / "scene" / "mesh_target.ply")
        inside = self.near_object(target.vertices, margin=1e-3)
        if not inside.all():  # the box would cut off the surface the completeness counts
            raise ValueError(f"{(~inside).mean():.1%} of the target mesh lies outside its box")
        samples = sample_surface(target, self.taus[0] / 2, seed=0)
        cams = [CameraView.from_dict(c) for c in truth["cameras"]]
        seen = visible_mask(samples, cams, [self.scene], tol=1e-3)
        self.samples = samples[seen]
        self.visible_share = float(seen.mean())

    def near_object(self, xyz: np.ndarray, margin: float) -> np.ndarray:
        """(N,) True for points within ``margin`` m of the object's box (truth frame)."""
        return in_box(xyz, self.box_centre, self.box_axes, self.box_half, margin)

    def evaluate(self, xyz: np.ndarray) -> dict[str, Any]:
        """Scores of points ``xyz`` (truth frame)."""
        near = self.near_object(xyz, BOX_MARGIN_M)
        d_pts = surface_distance(xyz[near], [self.scene])
        d_smp = nearest_distance(self.samples, xyz[near])
        scores = score(d_pts, d_smp, self.taus)
        return {"object_points": int(near.sum()), "scores": [s.to_dict() for s in scores]}


def _row(name: str, res: dict[str, Any], ev: dict[str, Any]) -> dict[str, Any]:
    row = {
        "method": name,
        "time_s": res.get("wall_s"),
        "peak_mb": res.get("peak_rss_mb"),
        "points": res.get("points"),
        "object_points": ev["object_points"],
    }
    for s, share in zip(ev["scores"], TAU_SHARES):
        tag = f"{share * 100:g}%"
        row[f"F@{tag}"] = 100 * s["f_score"]
        row[f"acc@{tag}"] = 100 * s["accuracy"]
        row[f"comp@{tag}"] = 100 * s["completeness"]
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sfm-run", type=Path, default=REPO / "bench_out" / "dense_demo")
    ap.add_argument("--out", type=Path, default=REPO / "bench_out" / "bench_dense.json")
    ap.add_argument("--methods", nargs="+", default=["fusion", "sgbm", "sparse", "standin"])
    args = ap.parse_args()
    run = args.sfm_run.resolve()
    sfm = demo_sfm(run)
    T = truth_transform(run, sfm)
    truth = Truth(run)
    work = REPO / "bench_out" / "dense_work"
    rows, raw = [], {}
    for m in args.methods:
        if m in ("fusion", "sgbm"):
            out = work / m
            code = (_FUSION if m == "fusion" else _SGBM).format(
                sfm=str(sfm), out=str(out), scripts=str(REPO / "scripts")
            )
            res = run_measured(code)
            xyz = T.apply(read_cloud(res["cloud"]).xyz)
        elif m == "sparse":
            cloud = read_cloud(sfm / "photo_cloud.ply")
            res, xyz = {"points": len(cloud)}, T.apply(cloud.xyz)
        else:
            tr = json.loads((run / "scene" / "truth.json").read_text())
            cloud = read_cloud(run / "scene" / "photo_cloud.ply")
            res = {"points": len(cloud)}
            xyz = Sim3.from_dict(tr["T_lidar_photo"]).apply(cloud.xyz)
        ev = truth.evaluate(xyz)
        rows.append(_row(m, res, ev))
        raw[m] = {"run": res, "evaluation": ev}
    cols = [
        ("method", "method", "s"),
        ("time_s", "time s", ".1f"),
        ("peak_mb", "peak MB", ".0f"),
        ("points", "points", "d"),
        ("object_points", "object pts", "d"),
    ]
    for share in TAU_SHARES:
        tag = f"{share * 100:g}%"
        cols += [
            (f"F@{tag}", f"F {tag}", ".1f"),
            (f"acc@{tag}", f"acc {tag}", ".1f"),
            (f"comp@{tag}", f"comp {tag}", ".1f"),
        ]
    print(
        f"τ = {[round(t * 1000, 1) for t in truth.taus]} mm; visible share of the object's "
        f"surface {truth.visible_share:.2f}"
    )
    print_table(rows, cols)
    write_json(args.out, {"taus_m": truth.taus, "rows": rows, "raw": raw})


if __name__ == "__main__":
    main()
