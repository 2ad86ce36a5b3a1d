"""Benchmark: voxel fusion (and clipping) of 5M and 30M points, Open3D beside it, same run.

Every row runs in fresh interpreters: ``--repeat`` times plain for the timings (the fastest
is reported: the machine is shared, and slower runs measure the neighbours), once under
scripts/_bench_common.run_measured for ``peak MiB``, the peak PSS summed over the
process and its workers (fusion.resources.ResourceMonitor, sampled every 20 ms) over the whole
row, interpreter and imports included. (The sampler reads /proc/PID/smaps_rollup of every
process 50 times a second, which costs this 2-core machine ~0.1-0.2 CPU-s per second, so the
monitored run's times, kept in the JSON as ``monitored_time_s``, are not the timings.)
``time s`` is the timed block only (interpreter start and imports excluded; the whole process
is ``process s``); ``cpu s`` is the user + system CPU time of the process tree in that block
(less sensitive to the neighbours than wall time, though shared caches inflate it too);
``load`` is the 1-minute load average after the row.

Rows per size (the same LAS file, uncompressed, read from the page cache):
  fusion stream  end to end: 2 worker processes each read their own point ranges from the
                 file (raw int32 X, Y, Z), reduce them to per-voxel sums, the parent merges
                 the sums and writes the fused LAS (executor start-up included)
  fusion kernel  the voxel kernel alone (`fuse_arrays`, 1 core) on the points in memory
  open3d         `voxel_down_sample` (unweighted, 1 core) on the same in-memory points;
                 ``time s`` = the down-sampling; ``e2e s`` = reading + numpy→Open3D
                 conversion + down-sampling + writing a PLY
  clip           `clip_file` with a convex hull, 2 workers (masks) + the writing parent

Data: bench_out/data/building_{5M,30M}_yaw23.las when present (reused), otherwise a
synthetic LiDAR scan of the requested size is generated once.

Usage: .venv/bin/python scripts/bench_fuse.py [--sizes 5000000 30000000] [--voxel 0.02]
                                              [--repeat 2]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench_common import REPO, print_table, run_measured, run_wrapped, write_json

_PRELUDE = """
import resource, time
import numpy as np
def _cpu():
    a = resource.getrusage(resource.RUSAGE_SELF)
    b = resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime
def _read_xyz(path):
    from fusion.io.las import las_info, read_xyz_range
    info = las_info(path)
    raw = read_xyz_range(path, 0, info.point_count)
    xyz = np.empty((info.point_count, 3))
    for a in range(3):
        xyz[:, a] = raw[a] * info.scale[a] + info.offset[a]
    return xyz
_t_start = time.perf_counter()
"""


def _run_plain(code: str, *, timeout_s: float = 3600) -> dict[str, Any]:
    """Run ``code`` (which sets ``result``) in a fresh interpreter without a memory sampler;
    returns ``result`` plus ``wall_s`` (the whole process)."""
    wrapper = (
        "import json, time\n_t_proc = time.perf_counter()\nresult = {}\n"
        + code.strip()
        + "\nresult['wall_s'] = time.perf_counter() - _t_proc\n"
        "print('@@RESULT@@' + json.dumps(result))\n"
    )
    return run_wrapped(wrapper, timeout_s)


REPEAT = 2
"""Plain (timing) runs per row; the fastest is reported, every time is kept in the JSON."""


def _timed_and_measured(code: str) -> dict[str, Any]:
    """Timings of the fastest of ``REPEAT`` plain runs, peak memory of a monitored run."""
    runs = [_run_plain(code) for _ in range(REPEAT)]
    res = min(runs, key=lambda r: float(r["time_s"]))
    res["all_time_s"] = [r["time_s"] for r in runs]
    mem = run_measured(code)
    res["peak_rss_mb"] = mem["peak_rss_mb"]
    res["monitored_time_s"] = mem["time_s"]
    return res


def _data(data: Path, n: int) -> Path:
    """The LAS file of about ``n`` points (an existing building scan, else generated)."""
    existing = data / f"building_{n // 1_000_000}M_yaw23.las"
    if n % 1_000_000 == 0 and existing.exists():
        return existing
    path = data / f"fuse_lidar_{n}.las"
    if not path.exists():
        run_measured(f"""
from fusion.synth import SceneSpec, write_lidar, with_point_count, build_world
spec = SceneSpec.model_validate({{"lidar": {{"format": "las"}}}})
write_lidar(build_world(with_point_count(spec, {n})), {str(path)!r})
""")
    return path


def _fusion_stream(path: Path, out: Path, voxel: float, workers: int) -> dict[str, Any]:
    return _timed_and_measured(
        _PRELUDE
        + f"""
from pathlib import Path
from fusion.fuse import Source, fuse_files, write_fused
from fusion.parallel import LocalExecutor
result['import_s'] = time.perf_counter() - _t_start
c0, t0 = _cpu(), time.perf_counter()
with LocalExecutor({workers}, {2 * workers}) as ex:
    r = fuse_files([Source(Path({str(path)!r}), "lidar", 1.0)], {voxel}, executor=ex)
t1 = time.perf_counter()
write_fused({str(out)!r}, r.voxels, ["lidar"], crs=r.crs)
t2 = time.perf_counter()
result.update(points=sum(r.points_in), voxels=len(r.voxels), time_s=t2 - t0,
              fuse_s=t1 - t0, write_s=t2 - t1, e2e_s=t2 - t0, cpu_s=_cpu() - c0)
"""
    )


def _fusion_kernel(path: Path, voxel: float) -> dict[str, Any]:
    return _timed_and_measured(
        _PRELUDE
        + f"""
from fusion.fuse import fuse_arrays
t0 = time.perf_counter()
xyz = _read_xyz({str(path)!r})
c0, t1 = _cpu(), time.perf_counter()
f = fuse_arrays([(xyz, np.ones(len(xyz)), None)], {voxel})
t2 = time.perf_counter()
result.update(points=len(xyz), voxels=len(f), read_s=t1 - t0, time_s=t2 - t1,
              cpu_s=_cpu() - c0)
"""
    )


def _open3d(path: Path, out: Path, voxel: float) -> dict[str, Any]:
    return _timed_and_measured(
        _PRELUDE
        + f"""
import open3d as o3d
t0 = time.perf_counter()
xyz = _read_xyz({str(path)!r})
c0, t1 = _cpu(), time.perf_counter()
pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
t2 = time.perf_counter()
down = pc.voxel_down_sample({voxel})
t3 = time.perf_counter()
cpu = _cpu() - c0
o3d.io.write_point_cloud({str(out)!r}, down)
t4 = time.perf_counter()
result.update(points=len(xyz), voxels=len(down.points), read_s=t1 - t0, convert_s=t2 - t1,
              time_s=t3 - t2, write_s=t4 - t3, e2e_s=t4 - t0, cpu_s=cpu)
"""
    )


def _clip(path: Path, out: Path, workers: int) -> dict[str, Any]:
    return _timed_and_measured(
        _PRELUDE
        + f"""
from fusion.clip import ClipInputs, build_region, clip_file
from fusion.io.las import las_info
from fusion.parallel import LocalExecutor
info = las_info({str(path)!r})
c = (info.mins + info.maxs) / 2
half = (info.maxs - info.mins) / 4
ref = c + np.random.default_rng(0).uniform(-1, 1, (5000, 3)) * half
region = build_region({{"type": "convex_hull", "outlier_k": 0}}, ClipInputs(reference=ref))
c0, t0 = _cpu(), time.perf_counter()
with LocalExecutor({workers}, {2 * workers}) as ex:
    k = clip_file({str(path)!r}, {str(out)!r}, region, executor=ex)
t1 = time.perf_counter()
result.update(points=k.points, voxels=k.kept, time_s=t1 - t0, e2e_s=t1 - t0,
              cpu_s=_cpu() - c0)
"""
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[5_000_000, 30_000_000])
    ap.add_argument("--voxel", type=float, default=0.02)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--data", type=Path, default=REPO / "bench_out" / "data")
    ap.add_argument("--out", type=Path, default=REPO / "bench_out" / "bench_fuse.json")
    ap.add_argument("--repeat", type=int, default=REPEAT, help="timing runs per row (best kept)")
    args = ap.parse_args()
    globals()["REPEAT"] = max(1, args.repeat)
    args.data.mkdir(parents=True, exist_ok=True)
    tmp = args.data
    rows: list[dict[str, Any]] = []
    for n in args.sizes:
        path = _data(args.data, n)
        # Warm the page cache so that every row reads the file from memory alike.
        with path.open("rb") as fh:
            while fh.read(1 << 24):
                pass
        measured = [
            (
                f"fusion stream ({args.workers} workers)",
                _fusion_stream(path, tmp / "fused_bench.las", args.voxel, args.workers),
            ),
            ("fusion kernel (1 core)", _fusion_kernel(path, args.voxel)),
            ("open3d voxel_down_sample", _open3d(path, tmp / "o3d_bench.ply", args.voxel)),
            (
                f"clip convex_hull ({args.workers} workers)",
                _clip(path, tmp / "clipped_bench.las", args.workers),
            ),
        ]
        for mode, res in measured:
            res.update(mode=mode, size=n, file=path.name, load=os.getloadavg()[0])
            res["mpts_s"] = res["points"] / res["time_s"] / 1e6
            if "e2e_s" in res:
                res["e2e_mpts_s"] = res["points"] / res["e2e_s"] / 1e6
            rows.append(res)
    print_table(
        rows,
        [
            ("size", "size", ",d"),
            ("mode", "mode", ""),
            ("points", "points", ",d"),
            ("voxels", "out points", ",d"),
            ("time_s", "time s", ".2f"),
            ("mpts_s", "Mpts/s", ".1f"),
            ("e2e_s", "e2e s", ".2f"),
            ("e2e_mpts_s", "e2e Mpts/s", ".1f"),
            ("cpu_s", "cpu s", ".2f"),
            ("wall_s", "process s", ".2f"),
            ("peak_rss_mb", "peak MiB", ".0f"),
            ("load", "load", ".1f"),
        ],
    )
    write_json(args.out, {"voxel_size_m": args.voxel, "workers": args.workers, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
