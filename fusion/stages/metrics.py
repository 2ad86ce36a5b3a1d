"""The ``metrics`` stage: accuracy figures of a cloud, against a reference and the truth."""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from fusion.atomic import write_json_atomic
from fusion.config import StageConfig
from fusion.errors import InputError
from fusion.metrics import cloud_to_cloud, feature_stats, knn_stats, oriented_box, size_errors
from fusion.metrics.sample import read_subsample
from fusion.pipeline import Stage, StageContext, StageResult, register_stage


class MetricsConfig(StageConfig):
    """Options of the quality metrics."""

    type: str = "metrics"
    k: int = Field(default=50, gt=0)
    """Neighbours of the kNN distance statistics (the seed study uses 50)."""
    feature_k: int = Field(default=20, ge=3)
    """Neighbours of the covariance (eigenvalue) features."""
    max_points: int = Field(default=500_000, ge=0)
    """Evaluate a uniform random subset of at most this many points (0 = all); LAS files are
    streamed, so memory stays bounded."""
    tau_m: float | None = Field(default=None, gt=0)
    """Threshold of precision / recall / F-score, in the clouds' units; unset: 5 × the
    reference's median nearest-neighbour spacing."""
    object_sizes: bool = True
    """With a truth file and an `object_id` attribute: measure each object's oriented
    bounding box and compare it with the true sizes."""


@register_stage
class MetricsStage(Stage):
    """kNN statistics, eigenvalue features, cloud-to-cloud scores and object sizes."""

    type_name = "metrics"
    Config = MetricsConfig
    inputs: ClassVar[dict[str, bool]] = {"cloud": True, "reference": False, "truth": False}
    outputs = ("metrics",)
    summary = "quality metrics of a cloud (kNN, covariance features, C2C, P/R/F, sizes)"

    def run(self, ctx: StageContext) -> StageResult:
        """Compute every metric the inputs allow and write metrics.json."""
        cfg = ctx.config
        assert isinstance(cfg, MetricsConfig)
        cloud, total = read_subsample(
            ctx.inputs["cloud"], cfg.max_points, seed=ctx.seed, keep_attributes=("object_id",)
        )
        if len(cloud) <= cfg.k:
            raise InputError(
                ctx.inputs["cloud"],
                f"{len(cloud)} points: too few for metrics with k={cfg.k}",
                field="points",
            )
        result: dict[str, Any] = {
            "cloud": str(ctx.inputs["cloud"]),
            "points": total,
            "evaluated_points": len(cloud),
            "knn": knn_stats(cloud.xyz, cfg.k).to_dict(),
            "features": feature_stats(cloud.xyz, cfg.feature_k).to_dict(),
        }
        if "reference" in ctx.inputs:
            result["c2c"] = _c2c(cloud.xyz, ctx.inputs["reference"], cfg, ctx.seed)
        if "truth" in ctx.inputs and cfg.object_sizes and "object_id" in cloud.attributes:
            result["objects"] = _object_sizes(
                cloud.xyz, cloud.attributes["object_id"], ctx.inputs["truth"]
            )
        out = write_json_atomic(ctx.out_dir / "metrics.json", result)
        summary = {"knn_mean": result["knn"]["mean"], "knn_std": result["knn"]["std"]}
        if "c2c" in result:
            summary.update(fscore=result["c2c"]["fscore"], chamfer=result["c2c"]["chamfer"])
        for obj in result.get("objects", []):
            summary[f"{obj['name']}_length_pct_diff"] = obj["sizes"][0]["pct_diff"]
        return StageResult(artefacts={"metrics": out}, metrics=summary)


def _c2c(xyz: np.ndarray, reference: Path, cfg: MetricsConfig, seed: int) -> dict[str, Any]:
    ref, _ = read_subsample(reference, cfg.max_points, seed=seed + 1)
    if len(ref) < 2:
        raise InputError(reference, "the reference has fewer than 2 points", field="points")
    tau = cfg.tau_m
    if tau is None:
        tau = 5.0 * knn_stats(ref.xyz, 1).percentiles[50]
    return cloud_to_cloud(xyz, ref.xyz, tau).to_dict()


def _object_sizes(xyz: np.ndarray, ids: np.ndarray, truth_path: Path) -> list[dict[str, Any]]:
    from fusion.synth import load_truth

    truth = load_truth(truth_path)
    rows = []
    for obj in truth.data["objects"]:
        mask = ids == obj["id"]
        if mask.sum() < 3:
            continue
        box = oriented_box(xyz[mask], trim=0.001)
        true = [obj["size"]["length"], obj["size"]["width"], obj["size"]["height"]]
        rows.append(
            {
                "name": obj["name"],
                "id": obj["id"],
                "points": int(mask.sum()),
                "extents": box.extents.tolist(),
                "yaw_deg": box.yaw_deg,
                "sizes": size_errors(box.extents, true),
            }
        )
    return rows
