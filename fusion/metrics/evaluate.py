"""Every metric the inputs allow, for one cloud: used by the ``metrics`` stage and CLI."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fusion.errors import InputError
from fusion.metrics.c2c import cloud_to_cloud
from fusion.metrics.covariance import feature_stats
from fusion.metrics.knn import knn_stats
from fusion.metrics.sample import read_subsample
from fusion.metrics.sizes import size_errors, standing_object


@dataclass(frozen=True)
class MetricsOptions:
    """See :class:`fusion.stages.metrics.MetricsConfig` for the meaning of each field."""

    k: int = 50
    feature_k: int = 20
    max_points: int = 500_000
    tau_m: float | None = None
    object_sizes: bool = True
    object_margin_m: float = 0.3
    seed: int = 0
    workers: int = 2


FEATURE_SAMPLE = 500_000
"""Points of the subsample used for features, sizes and C2C when every point is evaluated."""

OBJECT_SAMPLE = 400_000
"""At most this many points of an object's crop are measured (a uniform random subset beyond
it): the per-point local planes of the size measure stay within memory on any scan."""


def evaluate(
    cloud_path: Path,
    options: MetricsOptions,
    *,
    reference: Path | None = None,
    truth: Path | None = None,
    registration: Path | None = None,
    alignment: Path | None = None,
    cameras: Path | None = None,
) -> dict[str, Any]:
    """kNN statistics and eigenvalue features of a cloud; with a reference, cloud-to-cloud
    figures; with a synthetic scene's truth: object sizes (each object measured where it
    stands in the cloud; an ``object_id`` attribute, being truth, is not used) and, given a
    ``registration.json``, its errors against the true T_lidar_photo (``alignment``: the
    axis alignment's ``yaw.json`` when the registration's target was the axis-aligned LiDAR;
    ``cameras``: the photo frame's cameras.json when the registration's source came from
    fusion's own SfM, whose frame the truth then places by camera centres).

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
    if truth is not None and options.object_sizes:
        result["objects"] = _objects_in_place(
            truth, cloud_path, alignment, options.object_margin_m, options.seed
        )
    if truth is not None and registration is not None:
        result["registration"] = _registration_error(registration, truth, alignment, cameras)
    return result


def _truth_frame(truth: Any, alignment: Path | None) -> Any:
    """T_cloud_local: the truth's lidar_local frame into the cloud's (the LAS file frame, or
    the axis-aligned one when ``alignment``, a yaw.json, is given)."""
    import json

    from fusion.types import Sim3

    T = Sim3(1.0, np.eye(3), truth.lidar_offset)
    if alignment is None:
        return T
    try:
        T_aligned = Sim3.from_dict(json.loads(Path(alignment).read_text())["T_aligned_input"])
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(alignment, f"not a yaw.json: {exc}", field="T_aligned_input") from exc
    return T_aligned @ T


CROP_BOUNDS_M = 0.03
"""Points this close to a crop's sides or top are the crop's surroundings (see
:func:`_object_crops`)."""


def _object_crops(
    cloud_path: Path, objects: list[dict[str, Any]], T_local_cloud: Any, margin_m: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each object, the (K, 3) points of the cloud (every point: LAS/LAZ streamed by
    chunks) within ``margin_m`` of its true box horizontally, from 0.2 m below its base to
    ``margin_m`` above its top, and a (K,) mask of those within :data:`CROP_BOUNDS_M` of the
    crop's sides or top (a wall or a neighbour the crop cuts; the object lies inside)."""
    from fusion.io import read_cloud
    from fusion.io.las import iter_las_chunks

    chunks: Iterator[np.ndarray]
    if cloud_path.suffix.lower() in (".las", ".laz"):
        chunks = (c.xyz for c in iter_las_chunks(cloud_path, chunk_points=1_000_000))
    else:
        chunks = iter([read_cloud(cloud_path).xyz])
    # Each object's crop as a box in lidar_local (axes: its columns are the box axes) and,
    # to test a chunk cheaply before transforming any point, its bounds in the cloud's frame.
    boxes = []
    for obj in objects:
        axes = np.asarray(obj["box"]["axes"], dtype=np.float64)
        half = np.asarray(obj["box"]["half_extents"], dtype=np.float64)
        lo = np.array([-half[0] - margin_m, -half[1] - margin_m, -half[2] - 0.2])
        hi = half + margin_m
        centre = np.asarray(obj["box"]["centre"], dtype=np.float64)
        corners = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)])
        corners_local = centre + (lo + corners * (hi - lo)) @ axes.T
        corners_cloud = T_local_cloud.inverse().apply(corners_local)
        boxes.append((axes, centre, lo, hi, corners_cloud.min(axis=0), corners_cloud.max(axis=0)))
    parts: list[list[np.ndarray]] = [[] for _ in objects]
    bounds: list[list[np.ndarray]] = [[] for _ in objects]
    for xyz in chunks:
        for k, (axes, centre, lo, hi, c_lo, c_hi) in enumerate(boxes):
            cand = xyz[np.all((xyz >= c_lo) & (xyz <= c_hi), axis=1)]
            rel = (T_local_cloud.apply(cand) - centre) @ axes
            inside = np.all((rel >= lo) & (rel <= hi), axis=1)
            rel = rel[inside]
            near = np.any(rel[:, :2] <= lo[:2] + CROP_BOUNDS_M, axis=1)
            near |= np.any(rel >= hi - CROP_BOUNDS_M, axis=1)
            parts[k].append(cand[inside])
            bounds[k].append(near)
    return [
        (np.concatenate(p), np.concatenate(b)) if p else (np.empty((0, 3)), np.empty(0, bool))
        for p, b in zip(parts, bounds, strict=True)
    ]


def _objects_in_place(
    truth_path: Path, cloud_path: Path, alignment: Path | None, margin_m: float, seed: int = 0
) -> list[dict[str, Any]]:
    """Each of the truth's objects measured on the cloud where it stands: every point within
    ``margin_m`` of its true box (at most :data:`OBJECT_SAMPLE` of them, a random subset), then
    the standing object segmented from them and each of its sides located
    (:func:`~fusion.metrics.sizes.standing_object`). The truth only says where to
    look; the extents come from the points. Objects with too few points there (outside a
    clipped cloud) are left out."""
    from fusion.synth import load_truth

    truth = load_truth(truth_path)
    objects = truth.data["objects"]
    crops = _object_crops(cloud_path, objects, _truth_frame(truth, alignment).inverse(), margin_m)
    rows = []
    rng = np.random.default_rng(seed)
    for obj, (xyz, at_bounds) in zip(objects, crops, strict=True):
        if len(xyz) < 50:
            continue
        if len(xyz) > OBJECT_SAMPLE:
            pick = np.sort(rng.choice(len(xyz), OBJECT_SAMPLE, replace=False))
            xyz, at_bounds = xyz[pick], at_bounds[pick]
        try:
            seg = standing_object(xyz, background=at_bounds)
        except ValueError:
            continue
        true = [obj["size"]["length"], obj["size"]["width"], obj["size"]["height"]]
        rows.append(
            {
                "name": obj["name"],
                "id": obj["id"],
                "points": int(seg.mask.sum()),
                "segmented": f"standing on the floor, within {margin_m:g} m of its true box",
                "floor_z": seg.floor_z,
                "extents": seg.box.extents.tolist(),
                "yaw_deg": seg.box.yaw_deg,
                "sides": dict(zip(("length+", "length-", "width+", "width-", "top"), seg.sides)),
                "sizes": size_errors(seg.box.extents, true),
            }
        )
    if not rows:
        raise InputError(
            cloud_path,
            "none of the truth's objects has points at its true place",
            field="points",
            expected="a cloud in the truth's frame (give the alignment input for an axis-aligned "
            "cloud)",
        )
    return rows


def _registration_error(
    registration: Path, truth_path: Path, alignment: Path | None, cameras: Path | None = None
) -> dict[str, Any]:
    """Errors of a registration.json's T_target_source against the truth's T_lidar_photo,
    mapped into the registration's target frame (the LAS file frame, or the axis-aligned
    one), the translation measured at the true object centre."""
    from fusion.clip.frames import load_transform
    from fusion.metrics.registration_error import photo_truth, transform_error
    from fusion.synth import load_truth

    truth = load_truth(truth_path)
    T_est = load_transform(registration)  # a registration.json's T_target_source
    T_target_local = _truth_frame(truth, alignment)
    frame = "LiDAR file" if alignment is None else "axis-aligned LiDAR"
    # The photo frame: the scene's stand-in cloud's (truth.json), or that of fusion's own SfM
    # (its cameras given), placed by the similarity of the camera centres.
    T_local_photo = truth.T_lidar_photo if cameras is None else photo_truth(cameras, truth)
    T_true = T_target_local @ T_local_photo
    centre_photo = T_local_photo.inverse().apply(
        np.asarray(truth.target["box"]["centre"], dtype=np.float64)[None]
    )[0]
    err = transform_error(T_est, T_true, centre_photo)
    size = 2.0 * float(np.linalg.norm(truth.target["box"]["half_extents"]))
    return {
        **err.to_dict(),
        "translation_rel": err.translation / size,
        "frame": frame,
        "scale_est": T_est.scale,
        "scale_true": T_true.scale,
    }


def summary(result: dict[str, Any]) -> dict[str, Any]:
    """The headline figures of :func:`evaluate`'s result (for the manifest)."""
    out: dict[str, Any] = {"knn_mean": result["knn"]["mean"], "knn_std": result["knn"]["std"]}
    if "c2c" in result:
        out.update(fscore=result["c2c"]["fscore"], chamfer=result["c2c"]["chamfer"])
    if "registration" in result:
        r = result["registration"]
        out.update(
            registration_rotation_deg=r["rotation_deg"],
            registration_translation_m=r["translation"],
            registration_scale_rel=r["scale_rel"],
        )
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
