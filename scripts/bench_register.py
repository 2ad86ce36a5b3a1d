"""Benchmark of registration with scale: fusion's chains vs an Open3D baseline vs probreg CPD.

Pairs come from one synthetic scene (``_register_pairs``): random scale (log-uniform
0.05–20), any rotation, translation ±100, 2 mm noise, overlap 30–100 % (the source covers the
object, the target the object and its surroundings), 100k-point sources and 500k-point targets,
plus a density sweep (source/target density ratio 0.1–10). Each pair runs in a fresh process
(every method on it, timed inside; fusion's default and the Open3D baseline take turns at
running first, which costs the first one some 0.05–0.1 s); the CPD scaling test (fast CPD vs
probreg at 5k points, fast CPD at 50k) runs each measurement in its own process with its peak
memory.

    .venv/bin/python scripts/bench_register.py --pairs 50 --out bench_out
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench_common import REPO, print_table, run_measured, write_json
from _register_pairs import errors, load_scene, make_pair

METHODS_ALL = ["fusion_default", "open3d_baseline"]
"""open3d_baseline is the naive baseline (one scale guess from the RMS radii, rigid RANSAC)."""
PEERS = ["open3d_peer", "open3d_true_scale"]
"""Fair peers: (a) Open3D over the same scale hypotheses with a similarity RANSAC and scaled
ICP, (b) the same given the true scale (an upper bound)."""
METHODS_SUBSET = ["fusion_p2p_gicp", "fusion_fgr", "fusion_p2p_cpd", "fusion_small_gicp"]
CHAINS: dict[str, dict[str, Any]] = {
    "fusion_default": {},
    "fusion_p2p_gicp": {"fine": [{"type": "icp_point_to_point"}, {"type": "gicp"}]},
    "fusion_fgr": {"coarse": {"type": "fgr_fpfh"}},
    "fusion_p2p_cpd": {"fine": [{"type": "icp_point_to_point"}, {"type": "cpd"}]},
    "fusion_small_gicp": {"fine": [{"type": "icp_point_to_point"}, {"type": "small_gicp"}]},
}


def _o3d_ransac(
    xs: np.ndarray, xt: np.ndarray, voxel: float, *, normal_factor: float, with_scaling: bool
) -> tuple[Any, Any, Any]:
    """Both clouds voxelised at ``voxel``, normals at ``normal_factor`` and FPFH at 5 voxels,
    then Open3D's feature RANSAC (rigid or similarity): (source, target, RANSAC result)."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    pcs = []
    for x in (xs, xt):
        p = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(x)).voxel_down_sample(voxel)
        p.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(normal_factor * voxel, 30))
        f = reg.compute_fpfh_feature(p, o3d.geometry.KDTreeSearchParamHybrid(5 * voxel, 100))
        pcs.append((p, f))
    (ps, fs), (pt, ft) = pcs
    dist = 1.5 * voxel
    ransac = reg.registration_ransac_based_on_feature_matching(
        ps,
        pt,
        fs,
        ft,
        True,
        dist,
        reg.TransformationEstimationPointToPoint(with_scaling),
        3,
        [
            reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
            reg.CorrespondenceCheckerBasedOnDistance(dist),
        ],
        reg.RANSACConvergenceCriteria(100000, 0.999),
    )
    return ps, pt, ransac


def open3d_baseline(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Scale normalised by RMS radius → FPFH + RANSAC → ICP with scaling (Open3D). 4×4."""
    import open3d as o3d

    reg = o3d.pipelines.registration

    def norm(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        c = x.mean(axis=0)
        r = float(np.sqrt(np.mean(np.sum((x - c) ** 2, axis=1))))
        return (x - c) / r, c, r

    xs, cs, rs = norm(source)
    xt, ct, rt = norm(target)
    voxel = 0.05
    ps, pt, ransac = _o3d_ransac(xs, xt, voxel, normal_factor=2.0, with_scaling=False)
    icp = reg.registration_icp(
        ps,
        pt,
        2 * voxel,
        ransac.transformation,
        reg.TransformationEstimationPointToPoint(True),
        reg.ICPConvergenceCriteria(max_iteration=50),
    )
    M = np.asarray(icp.transformation)
    N_s = np.eye(4)
    N_s[:3, :3] /= rs
    N_s[:3, 3] = -cs / rs
    D_t = np.eye(4)
    D_t[:3, :3] *= rt
    D_t[:3, 3] = ct
    return D_t @ M @ N_s


def open3d_peer(
    source: np.ndarray, target: np.ndarray, scales: list[float] | None = None
) -> tuple[np.ndarray, float]:
    """Peer (a), what a competent Open3D user would write: for each scale hypothesis (fusion's
    grid over 0.2–1.25 × the ratio of robust radii, or ``scales``) the source scaled about its
    median, both clouds voxelised at the same physical voxel (0.16 × the scaled source's robust
    radius), normals at 2.5 and FPFH at 5 voxels, RANSAC with the similarity estimator and a
    scaled ICP on the voxelised clouds (a hypothesis whose scale drifts beyond ×1.5 is skipped);
    the hypothesis with the best fitness is refined at a
    quarter of its voxel (scaled ICP at the coarse, then ever finer distances, then
    point-to-plane). Returns the 4×4 and the final
    fitness."""
    import open3d as o3d

    from fusion.registration.classical.ransac import scale_hypotheses
    from fusion.registration.preprocess import robust_radius

    reg = o3d.pipelines.registration
    o3d.utility.random.seed(0)  # RANSAC's samples: the same run twice
    c_s, c_t = np.median(source, axis=0), np.median(target, axis=0)
    r_s, r_t = robust_radius(source, c_s), robust_radius(target, c_t)
    grid = scales or scale_hypotheses(r_t / r_s, 0.2, 1.25, 1.7)
    scaled_icp = reg.TransformationEstimationPointToPoint(True)
    best: tuple[float, float, np.ndarray] = (-1.0, 1.0, np.eye(4))
    for s in grid:
        voxel = 0.16 * r_s * s
        ps, pt, ransac = _o3d_ransac(
            (source - c_s) * s, target - c_t, voxel, normal_factor=2.5, with_scaling=True
        )
        icp = reg.registration_icp(
            ps,
            pt,
            1.5 * voxel,
            ransac.transformation,
            scaled_icp,
            reg.ICPConvergenceCriteria(max_iteration=30),
        )
        # A scale that drifted far from the hypothesis is a collapse (a source shrunk onto a
        # patch fits anything), not a better hypothesis: skipped, as fusion skips them.
        drift = float(np.cbrt(max(np.linalg.det(np.asarray(icp.transformation)[:3, :3]), 0.0)))
        if icp.fitness > best[0] and 1 / 1.5 <= drift <= 1.5:
            best = (float(icp.fitness), s, np.asarray(icp.transformation))
    _, s, M = best
    fine_voxel = 0.04 * r_s * s
    fs, ft = (
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(x)).voxel_down_sample(fine_voxel)
        for x in ((source - c_s) * s, target - c_t)
    )
    for q in (fs, ft):
        q.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(3 * fine_voxel, 30))
    # Coarse to fine: the coarse match is only good to about its voxel (a few degrees), out of
    # reach of an ICP at the fine distance alone.
    for dist in (1.5 * 0.16 * r_s * s, 4 * fine_voxel, 2 * fine_voxel):
        icp = reg.registration_icp(
            fs, ft, dist, M, scaled_icp, reg.ICPConvergenceCriteria(max_iteration=30)
        )
        M = np.asarray(icp.transformation)
    icp = reg.registration_icp(
        fs,
        ft,
        2 * fine_voxel,
        icp.transformation,
        reg.TransformationEstimationPointToPlane(),
        reg.ICPConvergenceCriteria(max_iteration=30),
    )
    S = np.eye(4)
    S[:3, :3] *= s
    S[:3, 3] = -s * c_s
    U = np.eye(4)
    U[:3, 3] = c_t
    return U @ np.asarray(icp.transformation) @ S, float(icp.fitness)


PEER_MIN_FITNESS = 0.7
"""Peers (a) and (b) refuse a result whose final ICP fitness is below this (as fusion does)."""


def probreg_global(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """probreg rigid CPD with scale from the RMS-normalised clouds (≤ 2k points each). 4×4."""
    from probreg import cpd

    rng = np.random.default_rng(0)
    s = source[rng.choice(len(source), min(2000, len(source)), replace=False)]
    t = target[rng.choice(len(target), min(2000, len(target)), replace=False)]
    cs, ct = s.mean(0), t.mean(0)
    rs = float(np.sqrt(np.mean(np.sum((s - cs) ** 2, 1))))
    rt = float(np.sqrt(np.mean(np.sum((t - ct) ** 2, 1))))
    res = cpd.registration_cpd(
        (s - cs) / rs, (t - ct) / rt, "rigid", w=0.1, maxiter=60, update_scale=True
    )
    tf = res.transformation
    from fusion.types import Sim3

    T = (
        Sim3(1.0, np.eye(3), ct)
        @ Sim3(rt, np.eye(3), np.zeros(3))
        @ Sim3(float(tf.scale), np.asarray(tf.rot), np.asarray(tf.t))
        @ Sim3(1.0 / rs, np.eye(3), np.zeros(3))
        @ Sim3(1.0, np.eye(3), -cs)
    )
    return T.matrix


def run_pair(pair_file: str, methods: list[str]) -> dict[str, Any]:
    """Worker: every method on one pair (fresh process); returns per-method records."""
    import logging

    from fusion.errors import RegistrationFailed
    from fusion.registration import RegistrationConfig, register_clouds
    from fusion.types import Sim3

    logging.disable(logging.WARNING)
    z = np.load(pair_file)
    source, target = z["source"], z["target"]
    T_true = Sim3.from_matrix(z["T"])
    size = float(z["size"])
    out: dict[str, Any] = {}
    try:  # warm-up (imports, caches), not timed
        register_clouds(source[::20], target[::20])
    except RegistrationFailed:
        pass
    for m in methods:
        t0 = time.perf_counter()
        refused = False
        extra: dict[str, Any] = {}
        try:
            if m in CHAINS:
                outcome = register_clouds(
                    source, target, RegistrationConfig.model_validate(CHAINS[m])
                )
                T = outcome.result.T_target_source
                extra = _covariance_record(outcome, T_true)
            elif m == "open3d_baseline":
                T = Sim3.from_matrix(open3d_baseline(source, target))
            elif m in ("open3d_peer", "open3d_true_scale"):
                scales = [T_true.scale] if m == "open3d_true_scale" else None
                M, fit = open3d_peer(source, target, scales)
                if fit < PEER_MIN_FITNESS:
                    raise RegistrationFailed(f"peer fitness {fit:.3f}")
                try:
                    T = Sim3.from_matrix(M)
                except ValueError as exc:  # a scale that ran away to 0: a user would see it
                    raise RegistrationFailed(f"peer: {exc}") from exc
            else:
                T = Sim3.from_matrix(probreg_global(source, target))
            e = errors(T, T_true, source, size)
        except RegistrationFailed as exc:
            refused = True
            extra = {"message": str(exc)[:400]}
            e = {"rot_deg": math.inf, "trans_rel": math.inf, "scale_rel": math.inf}
        except ValueError:  # a degenerate matrix from a baseline
            e = {"rot_deg": math.inf, "trans_rel": math.inf, "scale_rel": math.inf}
        dt = time.perf_counter() - t0
        ok = e["rot_deg"] < 1.0 and e["trans_rel"] < 0.01 and e["scale_rel"] < 0.01
        out[m] = {**e, "time_s": dt, "success": ok, "refused": refused, **extra}
    return out


def _covariance_record(outcome: Any, T_true: Any) -> dict[str, Any]:
    """The true error in the covariance's parameterisation over its reported σ, per
    component (|error| / σ), and the verdict."""
    from fusion.registration.degeneracy import pose_error

    cov = outcome.covariance
    if cov is None:
        return {}
    sd = np.sqrt(np.diag(cov.matrix))
    err = pose_error(outcome.result.T_target_source, T_true, cov.pivot)[: len(sd)]
    verdict = outcome.result.diagnostics["degeneracy"]["verdict"]
    return {"z": (np.abs(err) / sd).tolist(), "verdict": verdict}


def summarise(records: list[dict[str, Any]], method: str) -> dict[str, Any]:
    rows = [r[method] for r in records if method in r]
    ok = [r for r in rows if r["success"]]
    med = lambda k: float(np.median([r[k] for r in ok])) if ok else math.nan  # noqa: E731
    times = [r["time_s"] for r in rows]
    wrong = [r for r in rows if not r["success"] and not r["refused"]]
    return {
        "method": method,
        "pairs": len(rows),
        "success_pct": 100.0 * len(ok) / max(1, len(rows)),
        "refused_pct": 100.0 * sum(r["refused"] for r in rows) / max(1, len(rows)),
        "wrong_pct": 100.0 * len(wrong) / max(1, len(rows)),
        "rot_deg_med": med("rot_deg"),
        "trans_pct_med": 100 * med("trans_rel"),
        "scale_pct_med": 100 * med("scale_rel"),
        "time_med_s": float(np.median(times)) if times else math.nan,
        "time_p95_s": float(np.percentile(times, 95)) if times else math.nan,
    }


def cpd_scaling() -> list[dict[str, Any]]:
    """Fast CPD vs probreg at 5k points; fast CPD at 50k (own process each, peak memory)."""
    code = """
import sys, time
sys.path.insert(0, 'tests/registration')
from golden import make_pair, T_TRUE, errors, perturbed
from fusion.registration import build_registrator
p = make_pair(0.003, seed=2, n_target={n}, n_source={n})
init = perturbed(T_TRUE, deg=4.0, scale=1.03, shift=0.05)
t = time.perf_counter()
r = build_registrator({cfg}).register(p.source, p.target, init, resolution=0.03)
result['time_s'] = time.perf_counter() - t
result['rot_deg'], result['scale_rel'], result['trans_m'] = errors(r.T_target_source, T_TRUE)
"""
    rows = []
    for name, n, cfg in (
        ("cpd (fusion)", 5000, {"type": "cpd"}),
        ("cpd_probreg", 5000, {"type": "cpd_probreg", "max_points": 5000}),
        ("cpd (fusion)", 50000, {"type": "cpd"}),
    ):
        r = run_measured(code.format(n=n, cfg=repr(cfg)))
        rows.append({"method": name, "points": n, **r})
        print(f"  {name} at {n}: {r['time_s']:.2f} s, peak {r['peak_rss_mb']:.0f} MB", flush=True)
    return rows


INTERIOR_KINDS = ["corridor", "corner", "wall_floor", "bays"]
"""The degenerate or repetitive kinds, in turn on every third pair; the others are rooms."""


def run_worker(f: Path, methods: list[str]) -> dict[str, Any]:
    """Every method on one pair file in a fresh process."""
    proc = subprocess.run(
        [sys.executable, __file__, "--worker", str(f), ",".join(methods)],
        capture_output=True,
        text=True,
        cwd=REPO,
        check=False,
    )
    line = [x for x in proc.stdout.splitlines() if x.startswith("@@")]
    if not line:
        raise RuntimeError(proc.stderr[-3000:])
    return dict(json.loads(line[-1][2:]))


def interiors_main(args: argparse.Namespace) -> None:
    """The interiors set: ``args.interiors`` pairs, every third degenerate or repetitive (the
    kinds in turn), the others rooms; fusion on each, the peers and the naive baseline on the
    first ``args.peers``."""
    from fusion.synth.interiors import make_interior_pair

    rng = np.random.default_rng(args.seed + 7)
    pair_dir = args.out / "interior_pairs"
    pair_dir.mkdir(parents=True, exist_ok=True)
    records = []
    for i in range(args.interiors):
        kind = INTERIOR_KINDS[(i // 3) % 4] if i % 3 == 0 else "room"
        p = make_interior_pair(  # type: ignore[arg-type]
            kind, rng, target_points=args.interior_target_points, source_points=20_000
        )
        if not args.first <= i < args.last or (args.only and i not in args.only):
            continue  # drawn all the same: the same pairs in any range or selection
        f = pair_dir / f"interior_{i:03d}.npz"
        np.savez(f, source=p.source, target=p.target, T=p.T_target_source.matrix, size=p.size)
        meta = {"pair": i, "kind": kind, "degenerate": p.degenerate, "overlap": p.overlap}
        meta |= {"scale": p.T_target_source.scale, "source_points": len(p.source)}
        methods = ["fusion_default"]
        if i < args.peers and args.methods == "all":
            methods += [*PEERS, "open3d_baseline"]
        rec = {**meta, **run_worker(f, methods)}
        records.append(rec)
        d = rec["fusion_default"]
        state = "ok" if d["success"] else ("refused" if d["refused"] else "WRONG")
        peers = " ".join(
            f"{m} {'ok' if r['success'] else ('refused' if r['refused'] else 'WRONG')}"
            for m, r in rec.items()
            if isinstance(r, dict) and m != "fusion_default"
        )
        print(
            f"interior {i:3d} {kind:10s} s={meta['scale']:.3g}: fusion {state} "
            f"{d['time_s']:.1f} s max|err|/σ {max(d.get('z', [0.0])):.2f}; {peers}; "
            f"{d.get('message', '')[:160]}",
            flush=True,
        )
    tables = interior_tables(records)
    name = (
        f"bench_register_interiors_{args.first}.json"
        if args.first
        else "bench_register_interiors.json"
    )
    write_json(args.out / name, {"pairs": records, "tables": tables})


def interior_tables(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Per method: success / refused / wrong-accepted on the structured and degenerate pairs,
    refusals naming a weak direction or a rival, and fusion's covariance calibration."""
    cols = [
        ("method", "method", ""),
        ("pairs", "pairs", "d"),
        ("success_pct", "success %", ".1f"),
        ("refused_pct", "refused %", ".1f"),
        ("wrong_pct", "wrong-accepted %", ".1f"),
        ("time_med_s", "time med s", ".2f"),
    ]
    tables: dict[str, Any] = {}
    for name, sel in (
        ("interiors, all", records),
        ("interiors, structured", [r for r in records if not r["degenerate"]]),
        ("interiors, degenerate or repetitive", [r for r in records if r["degenerate"]]),
    ):
        methods = sorted({m for r in sel for m in r if isinstance(r[m], dict)})
        tables[name] = [summarise(sel, m) for m in methods]
        print(f"\n{name}:")
        print_table(tables[name], cols)
    deg = [r["fusion_default"] for r in records if r["degenerate"]]
    named = [
        r
        for r in deg
        if r["refused"]
        and ("not constrained" in r.get("message", "") or "ambiguous" in r.get("message", ""))
    ]
    accepted = [r["fusion_default"] for r in records if not r["fusion_default"]["refused"]]
    z = np.array([r["z"] for r in accepted if "z" in r and len(r["z"]) == 7])
    within = (100.0 * (z <= 3.0).mean(axis=0)).round(1).tolist() if len(z) else []
    tables["fusion degenerate refused naming a direction or rival %"] = (
        100.0 * len(named) / max(1, len(deg))
    )
    tables["fusion accepted: true error within 3 sigma %, per component"] = within
    print(
        f"\nfusion: degenerate pairs refused naming a weak direction or a rival: "
        f"{len(named)}/{len(deg)}"
    )
    print(
        f"fusion: accepted pairs {len(z)}, true error within 3σ per component "
        f"[rx ry rz tx ty tz log s] %: {within}"
    )
    return tables


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--pairs", type=int, default=50, help="100k/500k pairs (every method of METHODS_ALL)"
    )
    ap.add_argument("--subset", type=int, default=10, help="pairs that also run the other chains")
    ap.add_argument(
        "--peers", type=int, default=1000, help="pairs that also run the fair Open3D peers"
    )
    ap.add_argument(
        "--set",
        choices=["statue", "interiors"],
        default="statue",
        help="statue: the scene's 100k/500k pairs and density sweep; interiors: the "
        "building-interior set (fusion.synth.interiors)",
    )
    ap.add_argument("--interiors", type=int, default=62, help="interior pairs (a third degenerate)")
    ap.add_argument(
        "--interior-target-points", type=int, default=60_000, help="points per interior target"
    )
    ap.add_argument("--first", type=int, default=0, help="first interior pair to run")
    ap.add_argument(
        "--only",
        type=lambda v: {int(x) for x in v.split(",")},
        default=set(),
        help="run only these interior pairs (comma-separated indices, e.g. 4,10,13)",
    )
    ap.add_argument(
        "--methods",
        choices=["all", "fusion"],
        default="all",
        help="interiors: every method, or fusion alone (to iterate on it)",
    )
    ap.add_argument("--last", type=int, default=10**9, help="interior pairs from --first to this")
    ap.add_argument("--probreg", type=int, default=6, help="pairs that also run probreg CPD (slow)")
    ap.add_argument("--density", type=int, default=12, help="density-sweep pairs (0.1–10)")
    ap.add_argument("--scene", type=Path, default=Path("bench_out/register_scene"))
    ap.add_argument("--out", type=Path, default=Path("bench_out"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-cpd", action="store_true", help="skip the CPD scaling test")
    ap.add_argument(
        "--reuse-pairs",
        action="store_true",
        help="reuse the pair files of an earlier run with the same --pairs/--density/--seed",
    )
    args = ap.parse_args()
    if args.set == "interiors":
        interiors_main(args)
        return
    if not (args.scene / "truth.json").exists():
        from fusion.synth import SceneSpec, generate_scene

        print("generating the scene ...", flush=True)
        generate_scene(
            SceneSpec.model_validate(
                {
                    "seed": args.seed,
                    "photos": {"count": 8, "width": 320, "height": 240},
                    # dense enough that every target holds 500k points near the object
                    "lidar": {
                        "format": "las",
                        "angular_resolution_deg": 0.1,
                        "stations": [
                            {"position": [-4.0, -2.4, 1.5]},
                            {"position": [-0.5, 2.0, 1.7]},
                            {"position": [4.0, -2.5, 1.4]},
                            {"position": [3.2, 0.9, 1.6]},  # two close to the statue
                            {"position": [0.2, -2.2, 1.5]},
                        ],
                    },
                    "photo_cloud": {"points": 600_000},
                }
            ),
            args.scene,
            progress=False,
        )
    rng = np.random.default_rng(args.seed)
    pair_dir = args.out / "register_pairs"
    pair_dir.mkdir(parents=True, exist_ok=True)
    jobs = []
    n_all = args.pairs + args.density
    files = [pair_dir / f"pair_{i:03d}.npz" for i in range(n_all)]
    reuse = args.reuse_pairs and all(f.exists() for f in files)
    if not reuse:
        lidar, photo, centre, size = load_scene(args.scene)
    for i, f in enumerate(files):
        sweep = i >= args.pairs
        if reuse:  # the same seed made them: the same pairs
            meta = json.loads(str(np.load(f)["meta"]))
        else:
            k = i - args.pairs  # density sweep: ratios log-spaced over 0.1–10
            ratio = 0.1 * 100 ** (k / max(args.density - 1, 1)) if sweep else None
            p = make_pair(
                lidar,
                photo,
                centre,
                size,
                rng,
                source_points=None if sweep else 100_000,
                density_ratio=ratio,
            )
            meta = {
                "pair": i,
                "set": "density" if sweep else "main",
                "scale": p.T_target_source.scale,
                "overlap": p.overlap,
                "density_ratio": p.density_ratio,
                "source_points": len(p.source),
                "target_points": len(p.target),
            }
            np.savez(
                f,
                source=p.source,
                target=p.target,
                T=p.T_target_source.matrix,
                size=size,
                meta=json.dumps(meta),
            )
        # Whichever method runs first in a fresh process pays for growing its memory (some
        # 0.05–0.1 s here): fusion and the baseline take turns at going first.
        methods = list(METHODS_ALL) if i % 2 == 0 else list(reversed(METHODS_ALL))
        if i < args.peers:
            methods += PEERS
        if not sweep and i < args.subset:
            methods += METHODS_SUBSET
        if not sweep and i < args.probreg:
            methods.append("probreg_cpd")
        jobs.append((f, methods, meta))
    records = []
    for f, methods, meta in jobs:
        rec = {**meta, **run_worker(f, methods)}
        records.append(rec)
        d, b = rec["fusion_default"], rec["open3d_baseline"]
        print(
            f"pair {meta['pair']:3d} {meta['set']:7s} s={meta['scale']:.3g} "
            f"ov={meta['overlap']:.2f} dr={meta['density_ratio']:.2f}: fusion "
            f"{'ok' if d['success'] else 'FAIL'} {d['rot_deg']:.3f}° "
            f"{100 * d['scale_rel']:.3f}% {d['time_s']:.2f} s; baseline "
            f"{'ok' if b['success'] else 'FAIL'} {b['time_s']:.2f} s",
            flush=True,
        )
    cols = [
        ("method", "method", ""),
        ("pairs", "pairs", "d"),
        ("success_pct", "success %", ".1f"),
        ("refused_pct", "refused %", ".1f"),
        ("wrong_pct", "wrong-accepted %", ".1f"),
        ("rot_deg_med", "rot° med", ".4f"),
        ("trans_pct_med", "trans % med", ".4f"),
        ("scale_pct_med", "scale % med", ".4f"),
        ("time_med_s", "time med s", ".2f"),
        ("time_p95_s", "time p95 s", ".2f"),
    ]
    tables = {}
    for name, sel in (
        ("main (100k source, 500k target)", [r for r in records if r["set"] == "main"]),
        ("density sweep (0.1–10)", [r for r in records if r["set"] == "density"]),
        (
            "main, subset with every chain",
            [r for r in records if r["set"] == "main" and r["pair"] < args.subset],
        ),
        (
            "main, subset with probreg",
            [r for r in records if r["set"] == "main" and r["pair"] < args.probreg],
        ),
    ):
        methods = sorted({m for r in sel for m in r if isinstance(r[m], dict)})
        rows = [summarise(sel, m) for m in methods]
        tables[name] = rows
        print(f"\n{name}:")
        print_table(rows, cols)
    cpd_rows = [] if args.no_cpd else cpd_scaling()
    if cpd_rows:
        print("\nCPD scaling:")
        print_table(
            cpd_rows,
            [
                ("method", "method", ""),
                ("points", "points", "d"),
                ("time_s", "time s", ".2f"),
                ("rot_deg", "rot°", ".4f"),
                ("scale_rel", "scale err", ".5f"),
                ("trans_m", "trans m", ".5f"),
                ("peak_rss_mb", "peak MB", ".0f"),
            ],
        )
    write_json(
        args.out / "bench_register.json", {"pairs": records, "tables": tables, "cpd": cpd_rows}
    )


if __name__ == "__main__":
    if len(sys.argv) >= 2 and sys.argv[1] == "--worker":
        res = run_pair(sys.argv[2], sys.argv[3].split(","))
        print("@@" + json.dumps(res))
    else:
        main()
