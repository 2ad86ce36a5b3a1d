"""Benchmark of the sfm stage: image scale versus time, completeness and accuracy.

For each data set and each image scale (default 1, 1/2, 1/4, 1/8 of the longer side), fusion's
SfM runs in a fresh process (defaults otherwise: SIMPLE_RADIAL shared camera, affine SIFT,
exhaustive matching, incremental mapping) and reports the time for feature extraction, matching
and mapping, registered images, points, mean reprojection error, and the mean / std of the
per-point mean distance to the k = 50 nearest neighbours (scipy cKDTree, SfM units). Where the
truth is known, the camera centres are aligned to the true ones by a similarity (Umeyama) and
the median centre error is given (metres for fountain-P11, scene metres for the synthetic set,
and as a share of the camera extent); for the synthetic set also the median distance of the
aligned cloud to the true surfaces (open3d RaycastingScene) as a share of the object size.

Then `fusion defaults` (SfmOptions() as shipped: 4× reduction, never below 640 px) against
`plain pycolmap`: what a pycolmap user writes (extract_features, match_exhaustive,
incremental_mapping, pycolmap's defaults otherwise; one shared PINHOLE camera) on the same
downscaled images (the feature size fusion's defaults choose). `--repeat N` runs this pair N
times in alternating order (plain first in the 1st, 3rd, ... run) and adds median rows; the time
ratio fusion / plain of each run is printed. `sfm s` is the wall time of the SfM call alone
(fusion: `reconstruct()` with its exports; plain: the three calls and writing the model), `sfm
cpu s` its CPU time over all threads (steadier than wall time when other work shares the
machine); imports and the accuracy evaluation are not counted.

Data sets: `fountain` (../shared/data/sfm_strecha_fountain_P11, 11 images 3072×2048 with
ground-truth cameras), `sceaux` (sfm_sceaux_castle, 11 images 2832×2128), `kermit`
(sfm_bundler_kermit, 11 images 640×480), `et` (sfm_bundler_ET, 9 images 640×480), no truth for
the last three; `synthetic` (the demo scene's 24 rendered photos at 800×600, generated once into
bench_out/data).

Usage: .venv/bin/python scripts/bench_sfm.py [--datasets fountain synthetic] [--scales 1 0.5
       0.25 0.125] [--repeat 3] [--out bench_out/bench_sfm.json]
       (`--scales` with no value: only the defaults-vs-plain pair)
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench_common import REPO, print_table, run_measured, write_json

SHARED = Path(os.environ.get("FUSION_SHARED_DATA", REPO.parent / "shared" / "data"))

_MEASURE = """
import json, time
import numpy as np
from pathlib import Path
from fusion.sfm.evaluate import centre_errors, distance_to_mesh, knn_distance_stats
from fusion.sfm.evaluate import read_strecha_cameras
from fusion.io import read_cloud
from fusion.sfm import load_cameras
images, out, truth_kind, truth = {images!r}, Path({out!r}), {truth_kind!r}, {truth!r}
{run}
cloud = read_cloud(cloud_path)
result.update(summary)
result['knn50_mean'], result['knn50_std'] = knn_distance_stats(cloud.xyz, 50)
if truth_kind:
    if truth_kind == 'strecha':
        true_cams = read_strecha_cameras(truth)
    else:
        from fusion.synth import load_truth
        st = load_truth(truth)
        true_cams = st.cameras
    ce = centre_errors(views, true_cams)
    result['centre_err_median'] = ce.median
    result['centre_err_rel'] = ce.median_relative
    result['camera_extent'] = ce.extent
    if truth_kind == 'synthetic':
        d = distance_to_mesh(ce.T_true_sfm.apply(cloud.xyz), Path(truth) / 'mesh_scene.ply')
        obj = next(o for o in st.data['objects'] if o['name'] == st.data['target_object']['name'])
        size = max(obj['size'].values())
        result['surface_dist_median'] = float(np.median(d))
        result['surface_dist_rel'] = float(np.median(d)) / size
"""

_FUSION = """
from fusion.sfm import SfmOptions, reconstruct
opts = SfmOptions.model_validate({options!r})
w0, c0 = time.perf_counter(), time.process_time()
res = reconstruct(images, out, opts, progress=False)
t_sfm, cpu_sfm = time.perf_counter() - w0, time.process_time() - c0
s = res.summary
summary = dict(registered=s['images_registered'], images=s['images_given'], points=s['points'],
               reproj_px=s['mean_reprojection_error_px'], track=s['mean_track_length'],
               size_px=s['feature_image_size_px'], t_extract=s['timings_s']['extraction'],
               t_match=s['timings_s']['matching'], t_map=s['timings_s']['mapping'],
               t_sfm=t_sfm, cpu_sfm=cpu_sfm)
cloud_path = res.photo_cloud
views = load_cameras(res.cameras)
"""

_PLAIN = """
import shutil, pycolmap
from fusion.io import write_cloud
from fusion.io.colmap import read_colmap_cameras, read_colmap_cloud
from fusion.sfm import list_images
if out.exists():
    shutil.rmtree(out)
out.mkdir(parents=True)
names = [i.name for i in list_images(images)]
db = out / 'database.db'
eo = pycolmap.FeatureExtractionOptions()
eo.max_image_size = {size}
ro = pycolmap.ImageReaderOptions()
ro.camera_model = 'PINHOLE'
c0 = time.process_time()
t0 = time.perf_counter()
pycolmap.extract_features(db, images, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
                          reader_options=ro, extraction_options=eo, device=pycolmap.Device.cpu)
t1 = time.perf_counter()
pycolmap.match_exhaustive(db, device=pycolmap.Device.cpu)
t2 = time.perf_counter()
recs = pycolmap.incremental_mapping(db, images, out)
t3 = time.perf_counter()
rec = max(recs.values(), key=lambda r: r.num_reg_images())
(out / 'model').mkdir()
rec.write(out / 'model')
t_sfm, cpu_sfm = time.perf_counter() - t0, time.process_time() - c0
summary = dict(registered=rec.num_reg_images(), images=len(names), points=rec.num_points3D(),
               reproj_px=rec.compute_mean_reprojection_error(),
               track=rec.compute_mean_track_length(), size_px={size},
               t_extract=t1 - t0, t_match=t2 - t1, t_map=t3 - t2, t_sfm=t_sfm, cpu_sfm=cpu_sfm)
cloud_path = out / 'cloud.ply'
write_cloud(cloud_path, read_colmap_cloud(out / 'model'))
views = read_colmap_cameras(out / 'model')
"""


def synthetic_scene(data: Path) -> Path:
    """The demo scene's photos (24 at 800×600), generated once."""
    scene = data / "sfm_synthetic"
    if not (scene / "truth.json").is_file():
        run_measured(f"""
from fusion.synth import SceneSpec, generate_scene
generate_scene(SceneSpec.model_validate({{"lidar": {{"angular_resolution_deg": 2.0}},
    "photo_cloud": {{"points": 1000}}}}), {str(scene)!r}, progress=False)
""")
    return scene


REAL_SETS = {
    "fountain": ("sfm_strecha_fountain_P11", "strecha", "gt_dense_cameras"),
    "sceaux": ("sfm_sceaux_castle", "", ""),
    "kermit": ("sfm_bundler_kermit", "", ""),
    "et": ("sfm_bundler_ET", "", ""),
}
"""Real photo sets in ../shared/data: folder, kind of truth, truth sub-folder."""


def datasets(names: list[str], data: Path) -> list[dict[str, Any]]:
    """The selected data sets that are present: images, truth, longer image side."""
    from fusion.sfm import list_images

    out = []
    for name in names:
        if name in REAL_SETS:
            folder, truth_kind, truth = REAL_SETS[name]
            root = SHARED / folder
            if not root.is_dir():
                print(f"{name}: {root} is not present, skipped", flush=True)
                continue
            images, truth_path = root / "images", root / truth if truth else ""
        elif name == "synthetic":
            scene = synthetic_scene(data)
            images, truth_kind, truth_path = scene / "photos", "synthetic", scene
        else:
            raise SystemExit(f"unknown data set {name!r}")
        infos = list_images(images)
        longest = max(max(i.width, i.height) for i in infos)
        out.append(
            dict(
                name=name,
                images=images,
                truth_kind=truth_kind,
                truth=truth_path,
                infos=infos,
                longest=longest,
            )
        )
    return out


def measure(ds: dict[str, Any], label: str, run: str, out: Path) -> dict[str, Any]:
    """One measurement in a fresh process."""
    code = _MEASURE.format(
        images=str(ds["images"]),
        out=str(out),
        truth_kind=ds["truth_kind"],
        truth=str(ds["truth"]),
        run=run,
    )
    try:
        row = run_measured(code)
    except RuntimeError as exc:  # e.g. too few images registered at a tiny scale
        last = [ln for ln in str(exc).splitlines() if ln.strip()][-1]
        print(f"{ds['name']:10s} {label:22s} FAILED: {last[:200]}", flush=True)
        return dict(dataset=ds["name"], method=label, registered=0, error=last)
    row.update(dataset=ds["name"], method=label)
    print(
        f"{ds['name']:10s} {label:22s} {row['registered']}/{row['images']} registered, "
        f"{row['wall_s']:.1f} s",
        flush=True,
    )
    return row


def peer_pair(ds: dict[str, Any], repeat: int, work: Path) -> list[dict[str, Any]]:
    """`fusion defaults` against `plain pycolmap` at the same feature size, ``repeat`` times in
    alternating order (plain first in the 1st, 3rd, ... run); then one median row per method
    and the per-run time ratio fusion / plain."""
    from fusion.sfm import SfmOptions
    from fusion.sfm.reconstruct import feature_image_size

    size = feature_image_size(ds["infos"], SfmOptions())
    runs: dict[str, list[dict[str, Any]]] = {"fusion defaults": [], "plain pycolmap": []}
    jobs = {
        "fusion defaults": (_FUSION.format(options={}), work / "defaults"),
        "plain pycolmap": (_PLAIN.format(size=size), work / "plain"),
    }
    for k in range(repeat):
        order = ["plain pycolmap", "fusion defaults"]
        for label in order if k % 2 == 0 else order[::-1]:
            row = measure(ds, label, *jobs[label])
            row["run"] = k
            runs[label].append(row)
    rows = [r for label in runs for r in runs[label]]
    if repeat > 1:
        rows += [median_row(runs[label], f"{label} (median)") for label in runs]
    ratios = [
        f["t_sfm"] / p["t_sfm"]
        for f, p in zip(runs["fusion defaults"], runs["plain pycolmap"], strict=True)
        if "t_sfm" in f and "t_sfm" in p
    ]
    if ratios:
        print(
            f"{ds['name']}: SfM time fusion / plain in the same run: "
            + ", ".join(f"{r:.2f}" for r in ratios)
            + f" (median {statistics.median(ratios):.2f})",
            flush=True,
        )
    return rows


def median_row(rows: list[dict[str, Any]], label: str) -> dict[str, Any]:
    """The median of every numeric field over repeated runs (failed runs count as missing)."""
    keys = {k for r in rows for k, v in r.items() if isinstance(v, int | float) and k != "run"}
    out: dict[str, Any] = dict(dataset=rows[0]["dataset"], method=label)
    for k in sorted(keys):
        values = [r[k] for r in rows if isinstance(r.get(k), int | float)]
        out[k] = statistics.median(values)
    return out


COLUMNS = [
    ("dataset", "data", "s"),
    ("method", "method", "s"),
    ("size_px", "px", "d"),
    ("t_extract", "extract s", ".1f"),
    ("t_match", "match s", ".1f"),
    ("t_map", "map s", ".1f"),
    ("t_sfm", "sfm s", ".1f"),
    ("cpu_sfm", "sfm cpu s", ".1f"),
    ("registered", "reg", "g"),
    ("images", "of", "g"),
    ("points", "points", "g"),
    ("reproj_px", "reproj px", ".3f"),
    ("track", "track", ".2f"),
    ("knn50_mean", "kNN50 mean", ".4f"),
    ("knn50_std", "kNN50 std", ".4f"),
    ("centre_err_median", "centre err", ".4f"),
    ("centre_err_rel", "centre/extent", ".5f"),
    ("surface_dist_rel", "surf/object", ".4f"),
]
"""The printed table: (row key, header, format)."""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--datasets", nargs="+", default=["fountain", "synthetic"])
    ap.add_argument("--scales", type=float, nargs="*", default=[1.0, 0.5, 0.25, 0.125])
    ap.add_argument("--repeat", type=int, default=1, help="runs of the defaults-vs-plain pair")
    ap.add_argument("--data", type=Path, default=REPO / "bench_out" / "data")
    ap.add_argument("--work", type=Path, default=REPO / "bench_out" / "sfm_work")
    ap.add_argument("--out", type=Path, default=REPO / "bench_out" / "bench_sfm.json")
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    for ds in datasets(args.datasets, args.data):
        work = args.work / ds["name"]
        for scale in args.scales:
            size = max(16, round(ds["longest"] * scale))
            opts = {"downscale": 1.0, "min_image_size": 64, "max_image_size": size}
            run = _FUSION.format(options=opts)
            rows.append(measure(ds, f"fusion 1/{1 / scale:g}", run, work / f"fusion_{size}"))
        rows += peer_pair(ds, args.repeat, work)
    print()
    print_table(rows, COLUMNS)
    write_json(args.out, {"cpus": os.cpu_count(), "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
