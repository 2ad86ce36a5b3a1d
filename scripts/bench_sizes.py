"""Object sizes against the truth on finished runs, as the metrics stage measures them.

For each run folder (a ``fusion run`` output with ``scene/truth.json``), the axis-aligned LiDAR
(``align/aligned.laz``) and the fused cloud (``fuse/fused.las`` or ``.laz``), those it has, are
evaluated by the function behind ``fusion metrics CLOUD --truth scene/truth.json --alignment
align/yaw.json`` (without ``align/yaw.json`` the clouds are taken in the LAS file's frame);
every object's length, width and height error is printed, with the mean absolute and the
largest error over all of them.

    .venv/bin/python scripts/bench_sizes.py runs/demo runs/experiments/objects/*/default/rep*
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from fusion.metrics.evaluate import MetricsOptions, evaluate


def _clouds(run: Path) -> list[tuple[str, Path]]:
    found = [("lidar", run / "align" / "aligned.laz")]
    found += [("fused", run / "fuse" / f"fused.{ext}") for ext in ("las", "laz")]
    return [(kind, path) for kind, path in found if path.exists()]


def measure(run: Path, options: MetricsOptions) -> list[dict[str, Any]]:
    """One row per object and cloud of ``run``: its name, the cloud, the errors in %."""
    rows = []
    yaw = run / "align" / "yaw.json"
    for kind, cloud in _clouds(run):
        result = evaluate(
            cloud,
            options,
            truth=run / "scene" / "truth.json",
            alignment=yaw if yaw.exists() else None,
        )
        for obj in result["objects"]:
            rows.append(
                {
                    "run": str(run),
                    "cloud": kind,
                    "object": obj["name"],
                    "pct": [s["pct_diff"] for s in obj["sizes"]],
                    "sides": obj["sides"],
                }
            )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders")
    ap.add_argument("--max-points", type=int, default=200_000, help="the metrics' subsample")
    ap.add_argument("--out", type=Path, default=Path("bench_out/sizes.json"))
    args = ap.parse_args()
    options = MetricsOptions(k=10, feature_k=10, max_points=args.max_points)
    rows = [row for run in args.runs for row in measure(run, options)]
    print(f"| run | cloud | object | length % | width % | height % |\n|{'---|' * 6}")
    for r in rows:
        cells = " | ".join(f"{p:+.2f}" for p in r["pct"])
        print(f"| {r['run']} | {r['cloud']} | {r['object']} | {cells} |")
    err = np.abs([p for r in rows for p in r["pct"]])
    print(f"\n{len(err)} sizes: mean |error| {err.mean():.3f} %, max {err.max():.3f} %")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
