"""Benchmark of the learned registrators against FPFH + RANSAC and ICP on held-out pairs.

    .venv/bin/python scripts/bench_learned.py            # 60 pairs, about 4 minutes

Pairs: synthetic objects and small scenes (fusion.registration.learned.data, seed 20000: a
stream neither training nor validation draws; 3000-6000 target points), any rotation,
partial overlap (source keeps 60-100 %), noise up to 1 % of the object size, density ratio up
to 3, scale 0.2-5. Each method chain runs on the same pairs from the identity (icp:
point-to-point with scale; icp_plane: point-to-plane with scale; "icp + icp_plane": the
two in turn, as a registration's fine chain does; resolution 1.5 × the target's median
spacing). Errors: rotation (deg), translation at the source centroid (share of the object's
size), scale (share), each against the pair's equivalent truth nearest in rotation: a box or
a bench looks the same after a half turn, so each of its self-symmetries S gives an equally
true answer S ∘ T (fusion.metrics.symmetry; the "1 truth" column scores against the plain
truth alone). Success: rot < 1°, trans < 1 %, scale < 1 %. "deepgmr" is the registrator's
default (the network's closed form, then its maximum-likelihood solve under the target's
mixture, see fusion.registration.learned.mixture); "deepgmr (closed form)" the paper's
weighted Procrustes alone. Then each model alone on as many pairs with rotations up to 45°
(RPM-Net's regime) and at full overlap (DeepGMR's, as in its paper), and the time of each
on a pair of 1,024-point clouds (network alone, and the whole register()). Writes
bench_out/bench_learned.json.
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

from fusion.metrics.registration_error import transform_error
from fusion.metrics.symmetry import symmetric_transform_error
from fusion.registration.learned.data import Pair, PairSpec

SPEC = PairSpec(sample_points=(3000, 6000), symmetry_points=4000)
"""The benchmark's pairs (symmetries from a denser sample than training's)."""

ICP = {"type": "icp_point_to_point", "with_scale": True}
PLANE = {"type": "icp_point_to_plane", "with_scale": True}
METHODS: dict[str, list[dict[str, Any]]] = {
    "deepgmr": [{"type": "deepgmr"}],
    "deepgmr (closed form)": [{"type": "deepgmr", "solve": "closed_form"}],
    "rpmnet": [{"type": "rpmnet"}],
    "ransac_fpfh": [{"type": "ransac_fpfh"}],
    "icp (identity)": [ICP],
    "deepgmr + icp": [{"type": "deepgmr"}, ICP],
    "rpmnet + icp": [{"type": "rpmnet"}, ICP],
    "ransac_fpfh + icp": [{"type": "ransac_fpfh"}, ICP],
    "deepgmr + icp_plane": [{"type": "deepgmr"}, PLANE],
    "rpmnet + icp_plane": [{"type": "rpmnet"}, PLANE],
    "ransac_fpfh + icp_plane": [{"type": "ransac_fpfh"}, PLANE],
    "deepgmr + rpmnet + icp_plane": [{"type": "deepgmr"}, {"type": "rpmnet"}, PLANE],
    "deepgmr + icp + icp_plane": [{"type": "deepgmr"}, ICP, PLANE],
    "ransac_fpfh + icp + icp_plane": [{"type": "ransac_fpfh"}, ICP, PLANE],
}
"""Each method is a chain: the first step from the identity, each next from the previous."""


def with_weights(cfg: dict[str, Any], weights: dict[str, str]) -> dict[str, Any]:
    """``cfg`` with ``weights[type]`` (a checkpoint of your own instead of the committed
    model) when its type has one."""
    return cfg | {"weights": weights[cfg["type"]]} if cfg["type"] in weights else cfg


def chain_configs(name: str, weights: dict[str, str]) -> list[dict[str, Any]]:
    """The step configs of method ``name``, learned steps with ``weights``."""
    return [with_weights(c, weights) for c in METHODS[name]]


def parse_weights(items: list[str]) -> dict[str, str]:
    """``MODEL=PATH`` items as a dict; a bad item or model is an error naming it."""
    out = {}
    for item in items:
        model, sep, path = item.partition("=")
        if not sep or model not in ("deepgmr", "rpmnet") or not path:
            raise SystemExit(f"--weights {item!r}: expected deepgmr=PATH or rpmnet=PATH")
        out[model] = path
    return out


def pair_errors(T: Any, p: Pair) -> dict[str, float]:
    """Errors of ``T`` against the pair's equivalent truth nearest in rotation (its object's
    self-symmetries: a box seen after a half turn is the same box), and the rotation error
    against the plain truth (``rot_one_truth_deg``)."""
    e, _ = symmetric_transform_error(T, p.T_target_source, p.symmetries, p.source.mean(axis=0))
    return {
        "rot_deg": e.rotation_deg,
        "trans_rel": e.translation / p.object_size,
        "scale_rel": e.scale_rel,
        "rot_one_truth_deg": transform_error(T, p.T_target_source).rotation_deg,
    }


def main(argv: list[str] | None = None) -> int:
    """Run every method on the pairs; print the table; write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pairs", type=int, default=60)
    ap.add_argument("--seed", type=int, default=20000)
    ap.add_argument("--methods", nargs="*", default=list(METHODS))
    ap.add_argument("--repeats", type=int, default=20, help="runs of the inference timing")
    ap.add_argument("--out", type=Path, default=REPO / "bench_out" / "bench_learned.json")
    ap.add_argument(
        "--weights",
        nargs="*",
        default=[],
        metavar="MODEL=PATH",
        help="checkpoints of your own (scripts/train_learned.py), e.g. deepgmr=runs/x/best.pt",
    )
    ap.add_argument(
        "--clouds",
        nargs="*",
        default=[],
        metavar="PATH",
        help="cut the pairs from these point clouds instead of synthetic shapes",
    )
    ap.add_argument(
        "--region-points", type=int, default=20_000, help="points of each region cut from --clouds"
    )
    args = ap.parse_args(argv)
    weights = parse_weights(args.weights)
    unknown = [m for m in args.methods if m not in METHODS]
    if unknown:
        ap.error(f"unknown method(s) {unknown}; known: {', '.join(METHODS)}")

    import torch
    from pydantic import ValidationError

    from fusion.errors import FusionError
    from fusion.registration import build_registrator
    from fusion.registration.learned.data import held_out_pairs
    from fusion.registration.preprocess import median_spacing
    from fusion.types import Sim3

    torch.set_num_threads(2)
    spec = SPEC
    if args.clouds:
        try:
            spec = PairSpec.model_validate(
                SPEC.model_dump() | {"clouds": args.clouds, "region_points": args.region_points}
            )
        except ValidationError as exc:
            raise SystemExit(f"--clouds: {exc.errors()[0]['msg']}") from None
    pairs = held_out_pairs(args.pairs, spec, args.seed)
    n_sym = sum(len(p.symmetries) > 1 for p in pairs)
    # First, before Open3D's thread pool (RANSAC, normals) has run: its idle threads spin for
    # a while after each parallel region and would be timed along with the networks.
    speed = inference_times(pairs[0], args.repeats, weights)
    rows, per_pair = [], {}
    for name in args.methods:
        chain = [build_registrator(c) for c in chain_configs(name, weights)]
        recs = []
        for i, p in enumerate(pairs):
            res_m = 1.5 * median_spacing(p.target)
            t0 = time.perf_counter()
            try:
                T, net = Sim3.identity(), 0.0
                for reg in chain:
                    r = reg.register(p.source, p.target, T, resolution=res_m, seed=i)
                    T = r.T_target_source
                    net += float(r.diagnostics.get("network_s", 0.0))
            except FusionError as exc:
                T, net = None, None
                print(f"{name} pair {i}: {exc}", file=sys.stderr)
            dt = time.perf_counter() - t0
            e = (
                pair_errors(T, p)
                if T is not None
                else {
                    "rot_deg": 180.0,
                    "trans_rel": 1.0,
                    "scale_rel": 1.0,
                    "rot_one_truth_deg": 180.0,
                }
            )
            ok = e["rot_deg"] < 1.0 and e["trans_rel"] < 0.01 and e["scale_rel"] < 0.01
            recs.append({**e, "success": ok, "time_s": dt, "network_s": net})
            print(
                f"{name:16s} pair {i:2d}: rot {e['rot_deg']:7.2f}° trans "
                f"{100 * e['trans_rel']:6.2f} % scale {100 * e['scale_rel']:6.2f} % "
                f"{dt:6.2f} s",
                file=sys.stderr,
            )
        per_pair[name] = recs
        rot = np.array([r["rot_deg"] for r in recs])
        rot1 = np.array([r["rot_one_truth_deg"] for r in recs])
        nets = [r["network_s"] for r in recs if r["network_s"]]
        rows.append(
            {
                "method": name,
                "success": float(np.mean([r["success"] for r in recs])),
                "rot_lt5": float(np.mean(rot < 5.0)),
                "rot_median_deg": float(np.median(rot)),
                "rot_median_one_truth_deg": float(np.median(rot1)),
                "trans_median_pct": 100 * float(np.median([r["trans_rel"] for r in recs])),
                "scale_median_pct": 100 * float(np.median([r["scale_rel"] for r in recs])),
                "time_mean_s": float(np.mean([r["time_s"] for r in recs])),
                "network_mean_s": float(np.mean(nets)) if nets else None,
            }
        )
    print(
        f"\n{args.pairs} held-out pairs (seed {args.seed}; {n_sym} of symmetric objects); "
        "errors against the nearest equivalent truth (1 truth: against the plain one); "
        "success: rot < 1°, trans < 1 % of object size, scale < 1 %\n"
    )
    print_table(
        rows,
        [
            ("method", "method", "s"),
            ("success", "success", ".0%"),
            ("rot_lt5", "rot<5°", ".0%"),
            ("rot_median_deg", "rot med (°)", ".2f"),
            ("rot_median_one_truth_deg", "1 truth (°)", ".2f"),
            ("trans_median_pct", "trans med (%)", ".2f"),
            ("scale_median_pct", "scale med (%)", ".2f"),
            ("time_mean_s", "time/pair (s)", ".3f"),
            ("network_mean_s", "network (s)", ".3f"),
        ],
    )
    moderate = networks_alone(
        args.pairs,
        args.seed + 1,
        spec.model_copy(update={"max_rotation_deg": 45.0}),
        "with rotations up to 45°",
        weights,
    )
    full = networks_alone(
        args.pairs,
        args.seed + 2,
        spec.model_copy(update={"min_overlap": 1.0, "target_crop": 1.0}),
        "at full overlap (any rotation; noise, density change, independent samples)",
        weights,
    )
    write_json(
        args.out,
        {
            "pairs": args.pairs,
            "seed": args.seed,
            "clouds": args.clouds,
            "weights": weights,
            "symmetric_pairs": n_sym,
            "symmetries_deg": [[S.rotation_angle_deg() for S in p.symmetries] for p in pairs],
            "summary": rows,
            "per_pair": per_pair,
            "moderate_rotations": moderate,
            "full_overlap": full,
            "inference_1024": speed,
            "torch_threads": torch.get_num_threads(),
        },
    )
    return 0


def networks_alone(
    n: int, seed: int, spec: PairSpec, title: str, weights: dict[str, str]
) -> list[dict[str, Any]]:
    """Each model alone on ``n`` held-out pairs of ``spec`` (the benchmark's, with rotations
    up to 45°: RPM-Net's regime; at full overlap: DeepGMR's, as in its paper): median
    rotation error and share under 3° / 5°; prints a table."""
    from fusion.registration import build_registrator
    from fusion.registration.learned.data import held_out_pairs
    from fusion.types import Sim3

    pairs = held_out_pairs(n, spec, seed)
    rows = []
    for name in ("deepgmr", "deepgmr (closed form)", "rpmnet"):
        reg, T0 = build_registrator(chain_configs(name, weights)[0]), Sim3.identity()
        errs = [
            pair_errors(reg.register(p.source, p.target, T0, seed=i).T_target_source, p)
            for i, p in enumerate(pairs)
        ]
        rot = np.array([e["rot_deg"] for e in errs])
        rot1 = np.array([e["rot_one_truth_deg"] for e in errs])
        rows.append(
            {
                "method": name,
                "rot_median_deg": float(np.median(rot)),
                "rot_median_one_truth_deg": float(np.median(rot1)),
                "rot_lt3": float(np.mean(rot < 3.0)),
                "rot_lt5": float(np.mean(rot < 5.0)),
            }
        )
    n_sym = sum(len(p.symmetries) > 1 for p in pairs)
    print(f"\n{n} held-out pairs {title} (seed {seed}; {n_sym} symmetric), each model alone\n")
    print_table(
        rows,
        [
            ("method", "method", "s"),
            ("rot_median_deg", "rot med (°)", ".2f"),
            ("rot_median_one_truth_deg", "1 truth (°)", ".2f"),
            ("rot_lt3", "rot<3°", ".0%"),
            ("rot_lt5", "rot<5°", ".0%"),
        ],
    )
    return rows


def inference_times(pair: Any, repeats: int, weights: dict[str, str]) -> list[dict[str, Any]]:
    """Time of each model on a pair of 1,024-point clouds (after 10 warm-up runs): its
    network alone on all 1,024 normalised points of each, and the whole ``register()`` (point
    picking, normalisation, network, DeepGMR's ``ml`` solve, the fitness); median and
    minimum of ``repeats`` runs, in ms; prints a table. DeepGMR twice: by default its network
    sees 384 of the points (its ``ml`` solve all 1,024), and with ``points: 1024``."""
    from fusion.registration import build_registrator
    from fusion.registration.learned.common import normalise, pick_points
    from fusion.types import Sim3

    rng = np.random.default_rng(0)
    src, tgt = pick_points(pair.source, 1024, rng), pick_points(pair.target, 1024, rng)
    xs, xt = normalise(src)[0], normalise(tgt)[0]
    rows = []
    for label, cfg in (
        ("deepgmr", {"type": "deepgmr"}),
        ("deepgmr, points: 1024", {"type": "deepgmr", "points": 1024}),
        ("rpmnet", {"type": "rpmnet"}),
    ):
        reg = build_registrator(with_weights(cfg, weights))
        net, whole = [], []
        for i in range(10 + repeats):  # 10 warm-up runs: allocator and thread pool
            t0 = time.perf_counter()
            reg.estimate(xs, xt)  # type: ignore[attr-defined]
            if i >= 10:
                net.append(1000 * (time.perf_counter() - t0))
        for i in range(10 + repeats):
            t0 = time.perf_counter()
            reg.register(src, tgt, Sim3.identity(), seed=i)
            if i >= 10:
                whole.append(1000 * (time.perf_counter() - t0))
        hp = reg.hparams  # type: ignore[attr-defined]
        rows.append(
            {
                "method": label,
                "points": 1024,
                "network_points": reg.points,  # type: ignore[attr-defined]
                "iterations": hp.get("iterations", 1),
                "median_ms": float(np.median(net)),
                "min_ms": float(np.min(net)),
                "register_median_ms": float(np.median(whole)),
                "register_min_ms": float(np.min(whole)),
            }
        )
    print("\ntime on a pair of 1,024-point clouds\n")
    print_table(
        rows,
        [
            ("method", "method", "s"),
            ("iterations", "iterations", "d"),
            ("median_ms", "network on 1,024 (ms)", ".1f"),
            ("min_ms", "min (ms)", ".1f"),
            ("network_points", "register(): network points", "d"),
            ("register_median_ms", "register() (ms)", ".1f"),
            ("register_min_ms", "min (ms)", ".1f"),
        ],
    )
    return rows


if __name__ == "__main__":
    from fusion.errors import FusionError

    try:
        sys.exit(main())
    except FusionError as exc:  # e.g. a --weights checkpoint that is missing or not a model
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
