"""Accuracy of fusion's fast CPD against probreg's CPD at 5k points, over several golden pairs.

Each pair is the registration tests' golden pair (3 mm noise, 5,000 points each) with its own
seed, started 4° / 3 % / 5 cm off the truth; both CPDs run from that start. Prints one row per
pair and method (time, rotation / scale / translation errors) and the means, and writes JSON.

    .venv/bin/python scripts/bench_cpd_accuracy.py --seeds 2 3 4 5
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench_common import REPO, print_table, write_json

METHODS = {"cpd (fusion)": {"type": "cpd"}, "cpd_probreg": {"type": "cpd_probreg"}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, nargs="+", default=[2, 3, 4, 5])
    ap.add_argument("--points", type=int, default=5000)
    ap.add_argument("--out", type=Path, default=REPO / "bench_out" / "bench_cpd_accuracy.json")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(REPO / "tests" / "registration"))
    from golden import T_TRUE, errors, make_pair, perturbed

    from fusion.registration import build_registrator

    rows: list[dict[str, Any]] = []
    for seed in args.seeds:
        pair = make_pair(0.003, seed=seed, n_target=args.points, n_source=args.points)
        init = perturbed(T_TRUE, deg=4.0, scale=1.03, shift=0.05)
        for name, cfg in METHODS.items():
            t0 = time.perf_counter()
            res = build_registrator(cfg).register(pair.source, pair.target, init, resolution=0.03)
            dt = time.perf_counter() - t0
            rot, scale, trans = errors(res.T_target_source, T_TRUE)
            rows.append(
                {
                    "seed": str(seed),
                    "method": name,
                    "time_s": dt,
                    "rot_deg": rot,
                    "scale_err": scale,
                    "trans_mm": 1000 * trans,
                }
            )
            print(f"seed {seed} {name}: {dt:.2f} s, rot {rot:.4f}°", file=sys.stderr)
    for name in METHODS:
        mine = [r for r in rows if r["method"] == name]
        rows.append(
            {
                "seed": "mean",
                "method": name,
                **{
                    k: float(np.mean([r[k] for r in mine]))
                    for k in ("time_s", "rot_deg", "scale_err", "trans_mm")
                },
            }
        )
    print(f"\ngolden pairs, {args.points} points each, 3 mm noise, start 4°/3 %/5 cm off:\n")
    print_table(
        rows,
        [
            ("seed", "seed", "s"),
            ("method", "method", "s"),
            ("time_s", "time s", ".2f"),
            ("rot_deg", "rot°", ".4f"),
            ("scale_err", "scale err", ".5f"),
            ("trans_mm", "trans mm", ".3f"),
        ],
    )
    write_json(args.out, {"points": args.points, "seeds": args.seeds, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
