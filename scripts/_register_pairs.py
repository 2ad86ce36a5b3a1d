"""Registration benchmark pairs derived from one synthetic scene (no scene per pair).

The target is the LiDAR (lidar_local frame) cropped to a sphere about the target object, the
source the scene's photogrammetry-style cloud (mapped into lidar_local by the truth) cropped to
a smaller sphere, resampled to a density ratio, then moved by a random similarity plus noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fusion.geometry import random_rotation
from fusion.types import Sim3


@dataclass
class Pair:
    """One pair: source (photo-style, random frame), target (LiDAR), and the truth."""

    source: np.ndarray
    target: np.ndarray
    T_target_source: Sim3
    object_size: float
    overlap: float
    density_ratio: float


def load_scene(folder: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """LiDAR points and photo points, both in lidar_local; object centre and size (m)."""
    from fusion.io import read_cloud
    from fusion.synth import load_truth

    truth = load_truth(folder)
    lidar = read_cloud(truth.file("lidar")).xyz - truth.lidar_offset
    photo = truth.T_lidar_photo.apply(read_cloud(truth.file("photo_cloud")).xyz)
    box = truth.target["box"]
    size = 2.0 * float(np.linalg.norm(box["half_extents"]))
    return lidar, photo, np.asarray(box["centre"]), size


def make_pair(
    lidar: np.ndarray,
    photo: np.ndarray,
    centre: np.ndarray,
    size: float,
    rng: np.random.Generator,
    *,
    source_points: int | None = None,
    target_points: int = 500_000,
    overlap: float | None = None,
    density_ratio: float | None = None,
    scale_range: tuple[float, float] = (0.05, 20.0),
    noise: float = 0.002,
) -> Pair:
    """A pair with log-uniform scale, uniform rotation, overlap (share of the target region
    the source region covers, by points) and density ratio (source / target points per area).

    With ``source_points`` the target holds ``target_points`` points (random subset; fewer only
    when the region has fewer) and the density ratio follows from the counts. Without it the
    density ratio is drawn log-uniform in 0.1–10 (or given): the source keeps 100k points where
    it can and the target is thinned to match (``target_points`` is then an upper bound).
    """
    ov = overlap if overlap is not None else rng.uniform(0.3, 1.0)
    r_s = 0.75 * size
    d_l = np.linalg.norm(lidar - centre, axis=1)
    inner = int((d_l <= r_s).sum())
    r_t = float(np.quantile(d_l, min(1.0, inner / ov / len(lidar)))) if ov < 1 else r_s
    tgt = lidar[d_l <= r_t]
    src_all = photo[np.linalg.norm(photo - centre, axis=1) <= r_s]
    inner_share = inner / max(len(tgt), 1)  # share of the target region on the object
    if source_points is not None:
        n_t = min(target_points, len(tgt))
        n_s = source_points
        dr = n_s / max(n_t * inner_share, 1)
    else:
        dr = (
            density_ratio
            if density_ratio is not None
            else math.exp(rng.uniform(math.log(0.1), math.log(10)))
        )
        n_t_inner = min(100_000 / dr, min(target_points, len(tgt)) * inner_share)
        n_t = int(n_t_inner / inner_share)
        n_s = round(dr * n_t_inner)
    if n_t < len(tgt):
        tgt = tgt[rng.choice(len(tgt), n_t, replace=False)]
    pick = rng.choice(len(src_all), n_s, replace=n_s > len(src_all))
    src = src_all[pick] + rng.normal(0, noise, (n_s, 3))
    s = math.exp(rng.uniform(math.log(scale_range[0]), math.log(scale_range[1])))
    T_photo_lidar = Sim3(1.0 / s, random_rotation(rng), rng.uniform(-100, 100, 3))
    source = T_photo_lidar.apply(src)
    return Pair(source, tgt, T_photo_lidar.inverse(), size, ov, dr)


def errors(T_est: Sim3, T_true: Sim3, source: np.ndarray, object_size: float) -> dict[str, float]:
    """Rotation error (deg), translation error at the source centroid (share of object size),
    scale error (share)."""
    dR = (T_est.inverse() @ T_true).rotation_angle_deg()
    c = source.mean(axis=0)
    dt = float(np.linalg.norm(T_est.apply(c) - T_true.apply(c))) / object_size
    ds = abs(T_est.scale / T_true.scale - 1.0)
    return {"rot_deg": dR, "trans_rel": dt, "scale_rel": ds}
