"""Benchmark: metrics of a 20M-point synthetic LAS in bounded memory.

Rows (each a fresh process; peak = PSS summed over the process and its workers):
  every point   `fusion metrics FILE --max-points 0`: kNN statistics (k = 50) of every point by
                tiles with margins on 2 workers, features and sizes on a 500k subsample
  subsample     `fusion metrics FILE` with the default 500k-point subsample

Usage: .venv/bin/python scripts/bench_metrics.py [--points 20000000] [--k 50]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench_common import REPO, print_table, run_measured, write_json


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--points", type=int, default=20_000_000)
    ap.add_argument("--k", type=int, default=50)
    ap.add_argument("--data", type=Path, default=REPO / "bench_out" / "data")
    ap.add_argument("--out", type=Path, default=REPO / "bench_out" / "bench_metrics.json")
    args = ap.parse_args()
    las = args.data / f"synth_{args.points // 1_000_000}M.las"
    las.parent.mkdir(parents=True, exist_ok=True)
    if not las.exists():
        run_measured(f"""
from fusion.synth import SceneSpec, write_lidar, with_point_count, build_world
spec = SceneSpec.model_validate({{"lidar": {{"format": "las"}}}})
write_lidar(build_world(with_point_count(spec, {args.points})), {str(las)!r})
""")
    rows = []
    for label, extra in (("every point (tiles)", ["--max-points", "0"]), ("500k subsample", [])):
        res = run_measured(f"""
import json
from fusion.cli import main
out = {str(args.data / "metrics_bench.json")!r}
assert main(["-q", "metrics", {str(las)!r}, "--k", "{args.k}", "--out", out, *{extra!r}]) == 0
d = json.load(open(out))
result['points'] = d['points']
result['evaluated'] = d['evaluated_points']
result['knn_mean'] = d['knn']['mean']
result['knn_std'] = d['knn']['std']
result['tiles'] = d['knn'].get('tiles', {{}}).get('tiles')
""")
        res["mode"] = label
        res["mpts_s"] = res["evaluated"] / res["wall_s"] / 1e6
        rows.append(res)
    print(f"file: {las} ({rows[0]['points']:,} points), k = {args.k}\n")
    print_table(
        rows,
        [
            ("mode", "mode", ""),
            ("evaluated", "points evaluated", ",d"),
            ("tiles", "tiles", ""),
            ("wall_s", "wall s", ".1f"),
            ("mpts_s", "M pts/s", ".2f"),
            ("peak_rss_mb", "peak MiB", ".0f"),
            ("knn_mean", "kNN mean (m)", ".5f"),
            ("knn_std", "kNN std (m)", ".5f"),
        ],
    )
    write_json(args.out, {"file": str(las), "k": args.k, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
