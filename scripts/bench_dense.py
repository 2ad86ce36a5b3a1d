"""Benchmark of the dense stage: fusion's CPU multi-view stereo against plain OpenCV SGBM.

Synthetic demo scene (24 photos at 800×600; fusion's own SfM cameras from the demo's
scene → frames → sfm stages, run once into bench_out/dense_demo unless --sfm-run names a run):

* fusion: `run_dense` with its defaults;
* SGBM peer (scripts/dense_sgbm_peer.py): for each image, OpenCV StereoSGBM on the rectified
  pairs with its two shortest-baseline source views (the same view selection), disparities
  turned into a depth map of the image, and the depth maps fused by the same geometric
  consistency filter (at least 2 agreeing views);
* the SfM's sparse cloud and the scene generator's stand-in photo cloud.

Each dense method runs in a fresh process, ``--repeat`` times with the order alternating
between rounds so that both meet the same load of a shared machine: the median wall time and
peak memory of the process and its workers; CPU time of all its threads and, for fusion, of
its depth-map workers (on a shared machine the steadier figure). Every cloud is moved into
the truth frame (the SfM clouds by the similarity of the SfM camera centres to the true ones)
and scored on the target object as ETH3D does: accuracy = share of points within 5 cm of the
object's box that lie within τ of any true surface; completeness = share of the object's
camera-visible surface samples within τ of the cloud; F-score at τ = 0.25, 0.5, 1 and 2 % of
the object's largest side. For fusion it also prints where the time went (from the run's
dense_summary.json): the median CPU seconds of one depth map's steps (the sweep, the
refinement at each pyramid level, 0 = full size) and the run's stages.

fountain-P11 (`--set fountain`; ../shared/data/sfm_strecha_fountain_P11, 11 photos 3072×2048
with metric ground-truth cameras; skipped when the folder is absent): fusion's SfM with its
defaults (768 px features), then the dense stage at 768 px on it, and the same stage on a model
of the ground-truth cameras (fusion's tracks re-triangulated from the true poses and
intrinsics). The first cloud is moved into the truth frame by the similarity of the camera
centres and compared with the second: the distances from each of its points to the nearest
point of the ground-truth-camera cloud (median, and as a share of that cloud's extent: the
diagonal of its 1st..99th percentile box), and the other way round.

Usage: .venv/bin/python scripts/bench_dense.py [--set demo fountain] [--sfm-run DIR]
       [--out bench_out/bench_dense.json] [--methods fusion sgbm sparse standin]
       [--options JSON] [--repeat N]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench_common import REPO, print_table, run_measured, write_json

from fusion.io import read_cloud
from fusion.metrics.mvs import (
    in_box,
    nearest_distance,
    read_mesh,
    sample_surface,
    score,
    surface_distance,
    visible_mask,
)
from fusion.metrics.registration_error import photo_truth
from fusion.sfm.export import load_cameras
from fusion.synth import load_truth
from fusion.types import CameraView, Sim3

TAU_SHARES = (0.0025, 0.005, 0.01, 0.02)
BOX_MARGIN_M = 0.05

SHARED = Path(os.environ.get("FUSION_SHARED_DATA", REPO.parent / "shared" / "data"))
FOUNTAIN = "sfm_strecha_fountain_P11"
FOUNTAIN_SIZE_PX = 768

_CPU = """
import time, psutil
def _cpu():  # CPU seconds of this process's threads, but for the resource monitor's
    mon = _mon._thread.native_id
    t = next((t for t in psutil.Process().threads() if t.id == mon), None)
    return time.process_time() - (0.0 if t is None else t.user_time + t.system_time)
"""

_FUSION = (
    _CPU
    + """
import numpy as np
from fusion.config import ExecutorConfig
from fusion.dense import DenseOptions, run_dense
opts = DenseOptions.model_validate({options!r})
c0 = _cpu()
r = run_dense({sfm!r}, {out!r}, opts, executor=ExecutorConfig(workers=2), progress=False)
# CPU time: this process's, and that of each undistortion and depth map in its worker (two
# workers: none of them ran here); the workers' start-up is not counted.
cpu = (_cpu() - c0 + sum(s.get('cpu_s', 0.0) for s in r.summary['per_image'])
       + r.summary['timings_s']['prepare_cpu'])
result.update(points=r.summary['points'], time_s=r.summary['time_s'], cloud=str(r.cloud),
              cpu_s=cpu, timings_s=r.summary['timings_s'])
# Median CPU seconds of each step of one depth map (sweep, refinement per pyramid level).
steps = [s['steps_cpu_s'] for s in r.summary['per_image'] if 'steps_cpu_s' in s]
result['depth_map_cpu_s'] = {{k: float(np.median([s[k] for s in steps])) for k in steps[0]}}
result['depth_map_cpu_s']['total'] = float(np.median(
    [s['cpu_s'] for s in r.summary['per_image'] if 'cpu_s' in s]))
"""
)

_SGBM = (
    _CPU
    + """
import sys
sys.path.insert(0, {scripts!r})
from dense_sgbm_peer import run_sgbm
c0 = _cpu()
result.update(run_sgbm({sfm!r}, {out!r}))
result['cpu_s'] = _cpu() - c0  # all of its threads (OpenCV's too)
"""
)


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
    """T_truth_sfm from the SfM and true camera centres (the metrics' own pairing: frame k of
    the video is photo k // frames per photo)."""
    return photo_truth(sfm / "cameras.json", load_truth(run / "scene"), run / "frames" / "photos")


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
        "cpu_s": res.get("cpu_s"),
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


def _timed_runs(args: argparse.Namespace, sfm: Path, work: Path) -> dict[str, list[dict[str, Any]]]:
    """Each dense method (fusion, sgbm) run ``--repeat`` times in fresh processes, the order
    alternating between rounds (fusion first, then the peer first, ...), so that both meet
    the same load of a shared machine."""
    timed = [m for m in args.methods if m in ("fusion", "sgbm")]
    runs: dict[str, list[dict[str, Any]]] = {m: [] for m in timed}
    for r in range(args.repeat):
        for m in timed if r % 2 == 0 else timed[::-1]:
            out = work / m
            shutil.rmtree(out, ignore_errors=True)  # no cached depth maps: time all the work
            code = (_FUSION if m == "fusion" else _SGBM).format(
                sfm=str(sfm), out=str(out), scripts=str(REPO / "scripts"), options=args.options
            )
            runs[m].append(run_measured(code))
    return runs


def _median_run(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The last run's result with the median wall and CPU time over the rounds (each round's
    wall time kept in ``wall_s_rounds``)."""
    res = dict(runs[-1])
    res["wall_s_rounds"] = [r["wall_s"] for r in runs]
    res["wall_s"] = float(np.median(res["wall_s_rounds"]))
    res["cpu_s"] = float(np.median([r["cpu_s"] for r in runs]))
    res["peak_rss_mb"] = max(r["peak_rss_mb"] for r in runs)
    return res


def demo(args: argparse.Namespace, work: Path) -> dict[str, Any]:
    """The synthetic demo scene: every method scored against the true surfaces."""
    run = args.sfm_run.resolve()
    sfm = demo_sfm(run)
    T = truth_transform(run, sfm)
    truth = Truth(run)
    timed = _timed_runs(args, sfm, work)
    rows, raw = [], {}
    for m in args.methods:
        if m in timed:
            res = _median_run(timed[m])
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
        ("cpu_s", "CPU s", ".1f"),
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
        f"demo: τ = {[round(t * 1000, 1) for t in truth.taus]} mm; visible share of the "
        f"object's surface {truth.visible_share:.2f}"
    )
    print_table(rows, cols)
    if "fusion" in timed:
        run = raw["fusion"]["run"]
        steps = ", ".join(f"{k} {v:.2f}" for k, v in run["depth_map_cpu_s"].items())
        stages = ", ".join(f"{k} {v:.1f}" for k, v in run["timings_s"].items())
        print(f"fusion, one depth map (median CPU s): {steps}; run (s): {stages}")
    if "fusion" in timed and "sgbm" in timed:
        f, g = raw["fusion"]["run"]["wall_s_rounds"], raw["sgbm"]["run"]["wall_s_rounds"]
        ratios = [a / b for a, b in zip(f, g)]
        print(
            f"wall time fusion / SGBM peer: {np.median(f) / np.median(g):.2f} (medians of "
            f"{len(f)} rounds); per round {', '.join(f'{x:.2f}' for x in ratios)}"
        )
    return {"taus_m": truth.taus, "rows": rows, "raw": raw}


def _triangulate(P: list[np.ndarray], xy: list[np.ndarray]) -> np.ndarray:
    """The point (3,) whose projections by the (3, 4) matrices ``P`` best meet the pixels
    ``xy`` (linear least squares, DLT)."""
    A = np.concatenate([np.stack([x[0] * M[2] - M[0], x[1] * M[2] - M[1]]) for M, x in zip(P, xy)])
    X = np.linalg.svd(A)[2][-1]
    return np.asarray(X[:3] / X[3])


def gt_model(sfm: Path, truth_dir: Path, out: Path, max_error_px: float = 2.0) -> Path:
    """An SfM folder (``sparse/``, ``cameras.json``) of the ground-truth cameras: fusion's model
    with the true poses and intrinsics (PINHOLE, scaled to the model's image size), its tracks
    (the keypoints SfM matched as one point) re-triangulated from them; points reprojecting
    worse than ``max_error_px`` in any image, or behind a camera, are dropped."""
    import pycolmap

    from fusion.sfm.evaluate import read_strecha_cameras
    from fusion.sfm.export import export_model

    true = {c.name: c for c in read_strecha_cameras(truth_dir)}
    rec = pycolmap.Reconstruction(str(sfm / "sparse"))
    P: dict[int, np.ndarray] = {}
    for image in rec.images.values():
        gt = true[image.name]
        cam = image.camera
        s = cam.width / gt.width  # COLMAP's pixel corner origin: cx_colmap = (cx + 0.5) · s
        K = np.array(
            [
                [gt.K[0, 0] * s, 0.0, (gt.K[0, 2] + 0.5) * s],
                [0.0, gt.K[1, 1] * s, (gt.K[1, 2] + 0.5) * s],
                [0.0, 0.0, 1.0],
            ]
        )
        cam.model = pycolmap.CameraModelId.PINHOLE
        cam.params = [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]  # a shared camera: all K are equal
        image.frame.rig_from_world = pycolmap.Rigid3d(
            pycolmap.Rotation3d(gt.R_cam_world), gt.t_cam_world
        )
        P[image.image_id] = K @ np.hstack([gt.R_cam_world, gt.t_cam_world[:, None]])
    for pid in list(rec.points3D.keys()):
        els = rec.points3D[pid].track.elements
        Ps = [P[e.image_id] for e in els]
        xy = [np.asarray(rec.images[e.image_id].points2D[e.point2D_idx].xy) for e in els]
        X = _triangulate(Ps, xy)
        proj = [M @ np.append(X, 1.0) for M in Ps]
        err = max(
            np.linalg.norm(p[:2] / p[2] - x) if p[2] > 0 else np.inf for p, x in zip(proj, xy)
        )
        if err > max_error_px:
            rec.delete_point3D(pid)
        else:
            rec.points3D[pid].xyz = X
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    images_dir = Path(json.loads((sfm / "cameras.json").read_text())["images_dir"])
    export_model(rec, out, images_dir)
    return out


_SFM = """
from fusion.sfm import SfmOptions, reconstruct
r = reconstruct({images!r}, {out!r}, SfmOptions(), progress=False)
result.update(points=r.summary['points'], registered=r.summary['images_registered'])
"""


def fountain(work: Path) -> dict[str, Any] | None:
    """fountain-P11: the dense cloud from fusion's SfM against the one from the true cameras."""
    from fusion.sfm.evaluate import centre_errors, read_strecha_cameras

    root = SHARED / FOUNTAIN
    if not root.is_dir():
        print(f"fountain: {root} is not present, skipped", flush=True)
        return None
    truth_dir = root / "gt_dense_cameras"
    sfm = work / "fountain_sfm"
    sfm_run = run_measured(_SFM.format(images=str(root / "images"), out=str(sfm)))
    gt = gt_model(sfm, truth_dir, work / "fountain_gt_sfm")
    options = {"max_image_size": FOUNTAIN_SIZE_PX}
    runs = {}
    for name, folder in (("fusion SfM", sfm), ("GT cameras", gt)):
        out = work / f"{folder.name}_dense"
        shutil.rmtree(out, ignore_errors=True)
        code = _FUSION.format(sfm=str(folder), out=str(out), options=options)
        runs[name] = run_measured(code)
    ce = centre_errors(load_cameras(sfm / "cameras.json"), read_strecha_cameras(truth_dir))
    ours = ce.T_true_sfm.apply(read_cloud(runs["fusion SfM"]["cloud"]).xyz)
    ref = read_cloud(runs["GT cameras"]["cloud"]).xyz
    lo, hi = np.percentile(ref, [1.0, 99.0], axis=0)
    extent = float(np.linalg.norm(hi - lo))
    d_ours = nearest_distance(ours, ref)
    d_ref = nearest_distance(ref, ours)
    rows = []
    for name, res in runs.items():
        row = {
            "cloud": name,
            "time_s": res["wall_s"],
            "peak_mb": res["peak_rss_mb"],
            "points": res["points"],
        }
        if name == "fusion SfM":
            row.update(
                median_mm=1000 * float(np.median(d_ours)),
                median_share=100 * float(np.median(d_ours)) / extent,
                p90_share=100 * float(np.percentile(d_ours, 90)) / extent,
                back_median_share=100 * float(np.median(d_ref)) / extent,
            )
        rows.append(row)
    print(
        f"\nfountain-P11 at {FOUNTAIN_SIZE_PX} px: SfM {sfm_run['wall_s']:.1f} s, "
        f"{sfm_run['registered']} images, camera centre error {1000 * ce.median:.1f} mm "
        f"({100 * ce.median_relative:.3f} % of the camera extent); GT-camera cloud extent "
        f"{extent:.2f} m; distances of the fusion-SfM cloud to the GT-camera cloud (back: GT "
        f"cloud to it), % of that extent"
    )
    cols = [
        ("cloud", "cloud", "s"),
        ("time_s", "dense s", ".1f"),
        ("peak_mb", "peak MB", ".0f"),
        ("points", "points", "d"),
        ("median_mm", "median mm", ".1f"),
        ("median_share", "median %", ".3f"),
        ("p90_share", "p90 %", ".3f"),
        ("back_median_share", "back median %", ".3f"),
    ]
    print_table(rows, cols)
    return {
        "sfm": sfm_run,
        "centre_err_median_m": ce.median,
        "extent_m": extent,
        "rows": rows,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", nargs="+", default=["demo"], choices=["demo", "fountain"])
    ap.add_argument("--sfm-run", type=Path, default=REPO / "bench_out" / "dense_demo")
    ap.add_argument("--out", type=Path, default=REPO / "bench_out" / "bench_dense.json")
    ap.add_argument("--methods", nargs="+", default=["fusion", "sgbm", "sparse", "standin"])
    ap.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="rounds of the timed methods (fusion, sgbm), alternating their order; the table "
        "gives the median time",
    )
    ap.add_argument(
        "--options",
        type=json.loads,
        default={},
        help="dense options of the fusion run on the demo, as JSON (e.g. '{\"refine_steps\": 2}')",
    )
    args = ap.parse_args()
    work = REPO / "bench_out" / "dense_work"
    results: dict[str, Any] = {}
    if "demo" in args.set:
        results["demo"] = demo(args, work)
    if "fountain" in args.set:
        results["fountain"] = fountain(work)
    write_json(args.out, results)


if __name__ == "__main__":
    main()
