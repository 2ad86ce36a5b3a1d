"""Every metric the inputs allow, for one cloud: used by the ``metrics`` stage and CLI."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fusion.errors import InputError
from fusion.metrics.c2c import cloud_to_cloud
from fusion.metrics.covariance import feature_stats
from fusion.metrics.knn import knn_stats
from fusion.metrics.sample import read_subsample
from fusion.metrics.sizes import oriented_box, size_errors


@dataclass(frozen=True)
class MetricsOptions:
    """See :class:`fusion.stages.metrics.MetricsConfig` for the meaning of each field."""

    k: int = 50
    feature_k: int = 20
    max_points: int = 500_000
    tau_m: float | None = None
    object_sizes: bool = True
    seed: int = 0
    workers: int = 2


FEATURE_SAMPLE = 500_000
"""Points of the subsample used for features, sizes and C2C when every point is evaluated."""


def evaluate(
    cloud_path: Path,
    options: MetricsOptions,
    *,
    reference: Path | None = None,
    truth: Path | None = None,
) -> dict[str, Any]:
    """kNN statistics and eigenvalue features of a cloud; with a reference, cloud-to-cloud
    figures; with a synthetic scene's truth and an ``object_id`` attribute, object sizes.

    Raises:
        InputError: unreadable inputs, or too few points.
    """
    every_point = options.max_points == 0 and cloud_path.suffix.lower() in (".las", ".laz")
    # Every point of a LAS file: kNN statistics by tiles (bounded memory); the features, the
    # sizes and the cloud-to-cloud figures then use a subsample of FEATURE_SAMPLE points.
    cloud, total = read_subsample(
        cloud_path,
        FEATURE_SAMPLE if every_point else options.max_points,
        seed=options.seed,
        keep_attributes=("object_id",),
    )
    if len(cloud) <= options.k:
        raise InputError(
            cloud_path,
            f"{len(cloud)} points: too few for metrics with k={options.k}",
            field="points",
        )
    result: dict[str, Any] = {
        "cloud": str(cloud_path),
        "points": total,
        "evaluated_points": total if every_point else len(cloud),
    }
    if every_point:
        from fusion.metrics.tiled import knn_stats_tiled
        from fusion.parallel import LocalExecutor

        with LocalExecutor(options.workers, max_in_flight=options.workers) as ex:
            stats, tiles = knn_stats_tiled(cloud_path, ex, k=options.k)
        result["knn"] = {**stats.to_dict(), "tiles": tiles}
    else:
        result["knn"] = knn_stats(cloud.xyz, options.k).to_dict()
    result["features"] = feature_stats(cloud.xyz, options.feature_k).to_dict()
    if reference is not None:
        result["c2c"] = _c2c(cloud.xyz, reference, options)
    if truth is not None and options.object_sizes and "object_id" in cloud.attributes:
        result["objects"] = _object_sizes(cloud.xyz, cloud.attributes["object_id"], truth)
    return result


def summary(result: dict[str, Any]) -> dict[str, Any]:
    """The headline figures of :func:`evaluate`'s result (for the manifest)."""
    out: dict[str, Any] = {"knn_mean": result["knn"]["mean"], "knn_std": result["knn"]["std"]}
    if "c2c" in result:
        out.update(fscore=result["c2c"]["fscore"], chamfer=result["c2c"]["chamfer"])
    for obj in result.get("objects", []):
        for dim, row in zip(("length", "width", "height"), obj["sizes"], strict=True):
            out[f"{obj['name']}.{dim}_m"] = row["measured"]
            out[f"{obj['name']}.{dim}_true_m"] = row["true"]
            out[f"{obj['name']}.{dim}_pct_diff"] = row["pct_diff"]
    return out


def _c2c(xyz: np.ndarray, reference: Path, options: MetricsOptions) -> dict[str, Any]:
    ref, _ = read_subsample(reference, options.max_points, seed=options.seed + 1)
    if len(ref) < 2:
        raise InputError(reference, "the reference has fewer than 2 points", field="points")
    tau = options.tau_m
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
