"""Benchmark: generate a 20M-point synthetic LAS in chunks, then read it in chunks.

Measures (each in a fresh process; peak = resident memory of the process and its children):
  generate   the synthetic scene's LiDAR scan streamed to LAS in chunks
  chunked    iter_las_chunks over the whole file (fusion's bounded-memory read)
  whole      laspy.read of the whole file (the baseline that does not scale)

Usage: .venv/bin/python scripts/bench_io.py [--points 20000000] [--chunk-points 1000000]
       [--out bench_out/bench_io.json] [--keep]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench_common import REPO, print_table, run_measured, write_json


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--points", type=int, default=20_000_000, help="target point count")
    ap.add_argument("--chunk-points", type=int, default=1_000_000, help="points per read chunk")
    ap.add_argument("--out", type=Path, default=REPO / "bench_out" / "bench_io.json")
    ap.add_argument("--data", type=Path, default=REPO / "bench_out" / "data")
    ap.add_argument("--keep", action="store_true", help="keep the generated LAS")
    args = ap.parse_args()
    las = args.data / f"synth_{args.points // 1_000_000}M.las"
    las.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    gen = run_measured(f"""
from fusion.synth import SceneSpec, write_lidar, with_point_count, build_world
spec = SceneSpec.model_validate({{"lidar": {{"format": "las"}}}})
stats = write_lidar(build_world(with_point_count(spec, {args.points})), {str(las)!r},
                    progress=False)
result['points'] = stats.points
""")
    gen["step"] = "generate (stream to LAS)"
    rows.append(gen)
    n = gen["points"]
    chunked = run_measured(f"""
from fusion.io.las import iter_las_chunks
total = 0
for c in iter_las_chunks({str(las)!r}, chunk_points={args.chunk_points}):
    total += len(c)
result['points'] = total
""")
    chunked["step"] = f"read in chunks of {args.chunk_points:,}"
    rows.append(chunked)
    whole = run_measured(f"""
import laspy
result['points'] = len(laspy.read({str(las)!r}).points)
""")
    whole["step"] = "laspy.read (whole file)"
    rows.append(whole)
    for r in rows:
        r["mpts_per_s"] = r["points"] / r["wall_s"] / 1e6
    print(f"file: {las} ({las.stat().st_size / 2**20:.0f} MiB, {n:,} points)\n")
    print_table(
        rows,
        [
            ("step", "step", ""),
            ("points", "points", ",d"),
            ("wall_s", "wall s", ".2f"),
            ("mpts_per_s", "M pts/s", ".1f"),
            ("peak_rss_mb", "peak MiB", ".0f"),
        ],
    )
    ok = chunked["peak_rss_mb"] < 500 and chunked["points"] == n
    print(
        f"\nchunked read peak {chunked['peak_rss_mb']:.0f} MiB "
        f"({'under' if ok else 'OVER'} the 500 MiB bound), all {n:,} points read: "
        f"{chunked['points'] == n}"
    )
    write_json(
        args.out,
        {
            "file": str(las),
            "file_bytes": las.stat().st_size,
            "rows": rows,
            "chunked_under_500mb": ok,
        },
    )
    if not args.keep:
        las.unlink()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
