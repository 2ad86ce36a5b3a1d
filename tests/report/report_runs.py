"""Small, hand-made run directories for the report's tests: a demo-like run (synth → sfm →
align → register → clip → fuse → metrics → report) whose figures a test sets, written as the
stages write them (manifest.json, each stage's JSON artefacts, a fused LAS cloud)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from fusion.io.las import writer_for_cloud
from fusion.types import Cloud, Sim3

WKT = (
    'PROJCRS["WGS 84 / UTM zone 32N",BASEGEOGCRS["WGS 84",DATUM["World Geodetic System 1984",'
    'ELLIPSOID["WGS 84",6378137,298.257223563]]],CONVERSION["UTM zone 32N",METHOD["Transverse '
    'Mercator"]],CS[Cartesian,2],ID["EPSG",32632]]'
)
OFFSET = np.array([500_000.0, 5_400_000.0, 100.0])
STAGES = {
    "scene": "synth",
    "sfm": "sfm",
    "dense": "dense",
    "align": "align_axes",
    "register": "register",
    "clip": "clip",
    "fuse": "fuse",
    "metrics": "metrics",
    "report": "report",
}


def statue_cloud(n: int = 20_000, seed: int = 0) -> Cloud:
    """A coloured cylinder standing on a floor patch, in georeferenced coordinates, with the
    fused ``source`` code (1 LiDAR, 2 photo, 3 both)."""
    rng = np.random.default_rng(seed)
    m = n // 2
    a = rng.uniform(0, 2 * np.pi, m)
    z = rng.uniform(0, 1.6, m)
    body = np.c_[0.3 * np.cos(a), 0.3 * np.sin(a), z]
    floor = np.c_[rng.uniform(-1, 1, n - m), rng.uniform(-1, 1, n - m), np.zeros(n - m)]
    xyz = np.vstack([body, floor]) + OFFSET + [1.4, -0.6, 0.9]
    rgb = np.vstack(
        [np.c_[200 * np.ones(m), 120 + 80 * z / 1.6, 60 * np.ones(m)], np.full((n - m, 3), 140)]
    ).astype(np.uint8)
    source = rng.integers(1, 4, n).astype(np.uint8)
    return Cloud(xyz=xyz, rgb=rgb, attributes={"source": source})


def _figures(over: dict[str, Any]) -> dict[str, Any]:
    f = {
        "images_given": 24,
        "images_registered": 24,
        "reprojection_px": 0.62,
        "align_confidence": 0.93,
        "second_ratio": 0.12,
        "fitness": 0.97,
        "rmse": 0.004,
        "resolution": 0.01,
        "sigma": True,
        "verdict": "constrained",
        "rival_share": 0.62,
        "both": 4000,
        "dense_points": 250_000,
        "dense": True,
    }
    f.update(over)
    return f


def _artefacts(run: Path, f: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Write each stage's artefacts; return stage → {artefacts, metrics, transforms}."""
    out: dict[str, dict[str, Any]] = {}

    def put(stage: str, name: str, data: dict[str, Any]) -> str:
        path = run / stage / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data))
        return name

    T = Sim3(2.5, np.eye(3), OFFSET + [1.4, -0.6, 0.9]).to_dict()
    out["scene"] = {
        "artefacts": {},
        "metrics": {"lidar_points": 3_000_000, "photos": 24},
        "transforms": {"T_lidar_photo": Sim3(2.5, np.eye(3), np.zeros(3)).to_dict()},
    }
    sfm = {
        "images_given": f["images_given"],
        "images_registered": f["images_registered"],
        "points": 5000,
        "mean_reprojection_error_px": f["reprojection_px"],
        "timings_s": {"extraction": 1.0},
    }
    out["sfm"] = {
        "artefacts": {"sfm_summary": put("sfm", "sfm/sfm_summary.json", sfm)},
        "metrics": sfm,
    }
    dense = {"path": "cpu", "images": 24, "points": f["dense_points"], "time_s": 30.0}
    out["dense"] = {
        "artefacts": {"dense_summary": put("dense", "dense_summary.json", dense)},
        "metrics": {},
    }
    yaw = {
        "yaw_deg": 23.0,
        "confidence": f["align_confidence"],
        "second_peak_deg": 45.0,
        "second_peak_ratio": f["second_ratio"],
    }
    out["align"] = {
        "artefacts": {"yaw": put("align", "yaw.json", yaw)},
        "metrics": yaw,
        "transforms": {"T_aligned_lidar": Sim3(1.0, np.eye(3), np.zeros(3)).to_dict()},
    }
    reg: dict[str, Any] = {
        "T_target_source": T,
        "fitness": f["fitness"],
        "inlier_rmse": f["rmse"],
        "resolution": f["resolution"],
        "diagnostics": {
            "restart": {"share": f["rival_share"], "rotation_deg": 180.0, "scale_ratio": 1.0}
        },
    }
    if f["sigma"]:
        reg["sigma"] = {
            "rotation_deg": [0.02, 0.03, 0.05],
            "translation": [0.002, 0.001, 0.004],
            "scale_pct": 0.1,
        }
        reg["covariance"] = {
            "parameterisation": "rotation vector (rad), translation (m), log scale",
            "matrix": np.eye(7).tolist(),
        }
        weak = (
            []
            if f["verdict"] == "constrained"
            else [
                {
                    "kind": "translation",
                    "axis": [0, 0, 1],
                    "sigma": 0.03,
                    "unit": "m",
                    "words": "sliding along z (a plain floor)",
                }
            ]
        )
        reg["degeneracy"] = {"verdict": f["verdict"], "weak_directions": weak, "tolerance": {}}
    out["register"] = {
        "artefacts": {"registration": put("register", "registration.json", reg)},
        "metrics": {"fitness": f["fitness"], "inlier_rmse": f["rmse"], "steps": {"coarse": 1.0}},
        "transforms": {"T_lidar_photo": T},
    }
    clip = {
        "cloud": {"kept": 20_000, "removed": 2_980_000},
        "reference": {"kept": 9_500, "removed": 500},
    }
    out["clip"] = {
        "artefacts": {"clip_report": put("clip", "clip.json", clip)},
        "metrics": {
            "cloud_kept": 20_000,
            "cloud_removed": 2_980_000,
            "reference_kept": 9_500,
            "reference_removed": 500,
            "memory": {"estimate_bytes": 1},
        },
    }
    fuse = {
        "voxels": 10_000,
        "voxels_with": {"lidar": 8_000, "photo": 2_000 + f["both"]},
        "colour_source": {"nearest": 5},
    }
    (run / "fuse").mkdir(parents=True, exist_ok=True)
    cloud = statue_cloud()
    with writer_for_cloud(
        run / "fuse" / "fused.las",
        cloud,
        offset=OFFSET,
        crs_wkt=WKT,
        extra_dims={"source": np.uint8},
    ) as w:
        w.write(cloud)
    out["fuse"] = {
        "artefacts": {"fuse_report": put("fuse", "fuse.json", fuse), "fused": "fused.las"},
        "metrics": fuse,
    }
    metrics = {
        "cloud": str(run / "fuse" / "fused.las"),
        "points": 20_000,
        "knn": {"mean": 0.004},
        "registration": {
            "rotation_deg": 0.08,
            "translation": 0.0031,
            "translation_rel": 0.0015,
            "scale_rel": 0.0004,
            "scale_est": 2.501,
            "scale_true": 2.5,
            "frame": "axis-aligned LiDAR",
        },
        "objects": [
            {
                "name": "statue",
                "points": 9000,
                "sizes": [
                    {"measured": 0.602, "true": 0.6, "abs_diff": 0.002, "pct_diff": 0.33},
                    {"measured": 0.598, "true": 0.6, "abs_diff": -0.002, "pct_diff": -0.33},
                    {"measured": 1.61, "true": 1.6, "abs_diff": 0.01, "pct_diff": 0.62},
                ],
            }
        ],
        "c2c": {
            "tau": 0.02,
            "precision": 0.95,
            "recall": 0.93,
            "fscore": 0.94,
            "to_reference": {
                "mean": 0.003,
                "median": 0.002,
                "rms": 0.004,
                "p95": 0.008,
                "max": 0.05,
            },
            "from_reference": {
                "mean": 0.004,
                "median": 0.003,
                "rms": 0.005,
                "p95": 0.009,
                "max": 0.06,
            },
        },
    }
    out["metrics"] = {
        "artefacts": {"metrics": put("metrics", "metrics.json", metrics)},
        "metrics": {"knn_mean": 0.004, "statue.length_m": 0.602},
    }
    return out


def make_run(root: Path, *, fail: tuple[str, str, str] | None = None, **figures: Any) -> Path:
    """A demo-like run directory under ``root``; ``figures`` override the defaults of
    :func:`_figures`; ``fail`` = (stage, error type, message) makes that stage the failed one
    (later stages did not run), as the pipeline records it."""
    run = root / "run"
    run.mkdir(parents=True)
    f = _figures(figures)
    written = _artefacts(run, f)
    stages = {n: t for n, t in STAGES.items() if f["dense"] or n != "dense"}
    config = {
        "name": "demo",
        "seed": 0,
        "stages": {n: {"type": t, "inputs": {}} for n, t in stages.items()},
    }
    config["stages"]["report"]["inputs"] = {"cloud": "fuse.fused"}
    manifest: dict[str, Any] = {
        "config": config,
        "started": "2026-01-01T10:00:00+0000",
        "status": "running",
        "stages": [],
        "fusion_version": "0.1.0",
    }
    for i, (name, stype) in enumerate(stages.items()):
        if fail and name == fail[0]:
            manifest.update(status="failed", error=f"{fail[1]}: {fail[2]}")
            manifest["failed_stage"] = name
            break
        if name == "report":
            break
        w = written[name]
        manifest["stages"].append(
            {
                "name": name,
                "type": stype,
                "status": "ran",
                "wall_s": 1.5 + i,
                "peak_rss_mb": 300.0,
                "artefacts": w["artefacts"],
                "inputs": {} if name == "scene" else {"lidar": str(run / "scene" / "lidar.laz")},
                "metrics": w["metrics"],
                "transforms": w.get("transforms", {}),
            }
        )
    (run / "manifest.json").write_text(json.dumps(manifest))
    return run
