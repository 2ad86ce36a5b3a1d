"""Benchmark of axis alignment on synthetic building scans with a known yaw.

For each size (default 5M, 30M, 100M points; the synthetic scene generator streams the scans to
LAS in chunks and they are kept in bench_out/data for reuse), measured side by side, each in a
fresh process (peak = resident memory summed over the process and all its children):

  (a) baseline   laspy.read of the whole file + Open3D voxel_down_sample(0.02) +
                 estimate_normals (KNN 30) + the same folded histogram and peak
  (b) analysis   fusion's align-axes analysis pass (every point read and voxelised)
  (c) full       fusion's align-axes: analysis + rotated write of every point

plus (b) on a LAZ copy of the 30M file, and a yaw sweep at 5M points. Prints a table and
writes JSON. "wall s" / "M pts/s" time the whole command in a fresh process (interpreter
start, imports, the histogram plot, writing); "pass s" / "pass M pts/s" time the analysis
pass itself (worker start-up, reading and analysing every chunk, merging), as the command
reports it. Whether the page cache held the file is in the "cache" column (cold = after
dropping the page cache, as root).

Usage: .venv/bin/python scripts/bench_align.py [--sizes 5 30 100] [--baseline-max 30]
       [--workers 2] [--chunk-points 1000000] [--out bench_out/bench_align.json]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench_common import REPO, print_table, run_measured, write_json

SWEEP_YAWS = (0.0, 0.03, 17.3, 45.0, 89.9)


def _yaw_err(found: float, true: float) -> float:
    return abs((found - true % 90.0 + 45.0) % 90.0 - 45.0)


def make_scan(path: Path, points: int, yaw_deg: float, fmt: str) -> int:
    """Generate the synthetic building scan (cached on disk); returns its point count."""
    if path.exists():
        import laspy

        with laspy.open(path) as r:
            return int(r.header.point_count)
    res = run_measured(f"""
from fusion.synth import SceneSpec, build_world, with_point_count, write_lidar
spec = SceneSpec.model_validate({{"seed": 3, "building": {{"yaw_deg": {yaw_deg}}},
                                  "lidar": {{"format": "{fmt}"}}}})
stats = write_lidar(build_world(with_point_count(spec, {points})), {str(path)!r})
result['points'] = stats.points
""")
    print(f"generated {path.name}: {res['points']:,} points in {res['wall_s']:.0f} s", flush=True)
    return int(res["points"])


def drop_caches() -> bool:
    """Drop the page cache (root only) so the next read is cold; False when not possible."""
    try:
        os.sync()
        with open("/proc/sys/vm/drop_caches", "w") as f:
            f.write("3\n")
        return True
    except OSError:
        return False


def baseline(path: Path) -> dict[str, Any]:
    return run_measured(f"""
import laspy, numpy as np, open3d as o3d
from fusion.align.histogram import accumulate, find_peak
las = laspy.read({str(path)!r})
xyz = np.stack([las.x, las.y, las.z], axis=1)
xyz -= xyz.min(axis=0)
pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
down = pcd.voxel_down_sample(0.02)
down.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(30))
n = np.asarray(down.normals)
wall = np.abs(n[:, 2]) < np.sin(np.radians(10))
hist = accumulate(n[wall], np.ones(int(wall.sum()), np.int64), 0.01)
result['yaw_deg'] = find_peak(hist, 0.01).angle_deg
result['points'] = len(xyz)
""")


def fusion_align(path: Path, out: Path | None, workers: int, chunk: int) -> dict[str, Any]:
    args = ["align-axes", str(path)] + ([str(out)] if out is not None else ["--analyse-only"])
    args += ["--workers", str(workers), "--chunk-points", str(chunk), "-q"]
    res = run_measured(f"""
import json, sys
from fusion.cli import main
from pathlib import Path
code = main({args!r})
assert code == 0, code
side = Path({str(out if out is not None else path)!r})
side = side.with_name(side.stem + ".yaw.json")  # the side outputs are named after OUT (IN)
d = json.loads(side.read_text())
result['yaw_deg'] = d['yaw_deg']
result['points'] = d['counts']['points']
result['confidence'] = d['confidence']
result['analysis_s'] = d['timings_s']['analysis_wall']
""")
    if out is not None:
        out.unlink(missing_ok=True)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[5, 30, 100], help="M points")
    ap.add_argument("--baseline-max", type=int, default=30, help="largest size (M) for (a)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--chunk-points", type=int, default=1_000_000)
    ap.add_argument("--yaw", type=float, default=23.0, help="yaw of the size series, degrees")
    ap.add_argument("--no-sweep", action="store_true", help="skip the 5M yaw sweep")
    ap.add_argument("--data", type=Path, default=REPO / "bench_out" / "data")
    ap.add_argument("--out", type=Path, default=REPO / "bench_out" / "bench_align.json")
    args = ap.parse_args()
    args.data.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []

    def record(size: str, method: str, yaw: float, res: dict[str, Any], cache: str) -> None:
        res.update(size=size, method=method, true_yaw=yaw, cache=cache)
        res["mpts_s"] = res["points"] / res["wall_s"] / 1e6
        if res.get("analysis_s"):
            res["pass_mpts_s"] = res["points"] / res["analysis_s"] / 1e6
        res["yaw_err"] = _yaw_err(res["yaw_deg"], yaw)
        rows.append(res)
        print(
            f"  {size:>5} {method:<28} {res['wall_s']:7.2f} s {res['mpts_s']:6.2f} M pts/s "
            f"peak {res['peak_rss_mb']:6.0f} MiB  yaw err {res['yaw_err']:.4f}°",
            flush=True,
        )

    for m in args.sizes:
        las = args.data / f"building_{m}M_yaw{args.yaw:g}.las"
        make_scan(las, m * 1_000_000, args.yaw, "las")
        label = f"{m}M"
        if m <= args.baseline_max:
            record(label, "(a) baseline single batch", args.yaw, baseline(las), "warm")
        cold = drop_caches()
        record(
            label,
            "(b) fusion analysis",
            args.yaw,
            fusion_align(las, None, args.workers, args.chunk_points),
            "cold" if cold else "warm",
        )
        record(
            label,
            "(b) fusion analysis",
            args.yaw,
            fusion_align(las, None, args.workers, args.chunk_points),
            "warm",
        )
        out = args.data / f"aligned_{m}M.las"
        record(
            label,
            "(c) fusion align + write",
            args.yaw,
            fusion_align(las, out, args.workers, args.chunk_points),
            "warm",
        )
    laz_m = 30 if 30 in args.sizes else args.sizes[0]
    laz = args.data / f"building_{laz_m}M_yaw{args.yaw:g}.laz"
    make_scan(laz, laz_m * 1_000_000, args.yaw, "laz")
    record(
        f"{laz_m}M",
        "(b) fusion analysis, LAZ",
        args.yaw,
        fusion_align(laz, None, args.workers, args.chunk_points),
        "warm",
    )
    if not args.no_sweep:
        for yaw in SWEEP_YAWS:
            las = args.data / f"building_5M_yaw{yaw:g}.las"
            make_scan(las, 5_000_000, yaw, "las")
            record(
                "5M",
                f"(b) yaw sweep {yaw:g}°",
                yaw,
                fusion_align(las, None, args.workers, args.chunk_points),
                "warm",
            )

    print()
    print_table(
        rows,
        [
            ("size", "size", ""),
            ("method", "method", ""),
            ("cache", "cache", ""),
            ("points", "points", ",d"),
            ("wall_s", "wall s", ".2f"),
            ("mpts_s", "M pts/s", ".2f"),
            ("analysis_s", "pass s", ".2f"),
            ("pass_mpts_s", "pass M pts/s", ".1f"),
            ("peak_rss_mb", "peak MiB", ".0f"),
            ("true_yaw", "true yaw", ".3f"),
            ("yaw_deg", "found yaw", ".4f"),
            ("yaw_err", "error °", ".4f"),
        ],
    )
    peaks = [
        r["peak_rss_mb"]
        for r in rows
        if r["method"] == "(b) fusion analysis" and r["cache"] == "warm"
    ]
    spread = (max(peaks) - min(peaks)) / min(peaks) if peaks else 0.0
    print(
        f"\nanalysis peak memory across sizes: {min(peaks):.0f}–{max(peaks):.0f} MiB "
        f"(spread {spread:.0%})"
    )
    write_json(
        args.out,
        {
            "rows": rows,
            "workers": args.workers,
            "chunk_points": args.chunk_points,
            "cpus": os.cpu_count(),
            "analysis_peak_spread": spread,
        },
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
