"""Reading a cloud for metrics in bounded memory: a uniform random subset, streamed."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fusion.io import cloud_format, read_cloud
from fusion.io.las import iter_las_chunks, las_info
from fusion.types import Cloud


def read_subsample(
    path: str | Path, max_points: int, *, seed: int = 0, keep_attributes: tuple[str, ...] = ()
) -> tuple[Cloud, int]:
    """At most ``max_points`` points of a cloud chosen uniformly at random (all when it has
    fewer, or when ``max_points`` is 0), and the cloud's total point count.

    LAS/LAZ files are streamed chunk by chunk, so memory is bounded by ``max_points`` and the
    chunk size; other formats are read whole. Only xyz, rgb and ``keep_attributes`` are kept.
    """
    p = Path(path)
    rng = np.random.default_rng(seed)
    if cloud_format(p) in ("las", "laz"):
        total = las_info(p).point_count
        share = 1.0 if max_points <= 0 or total <= max_points else max_points / total
        parts = []
        for chunk in iter_las_chunks(p, chunk_points=1_000_000):
            keep = np.ones(len(chunk), bool) if share >= 1 else rng.random(len(chunk)) < share
            parts.append(_slim(chunk.select(keep), keep_attributes))
        cloud = Cloud.concat(parts) if parts else Cloud(xyz=np.empty((0, 3)))
        return cloud, total
    cloud = read_cloud(p)
    total = len(cloud)
    if max_points > 0 and total > max_points:
        cloud = cloud.select(np.sort(rng.choice(total, max_points, replace=False)))
    return _slim(cloud, keep_attributes), total


def _slim(cloud: Cloud, keep: tuple[str, ...]) -> Cloud:
    return Cloud(
        xyz=cloud.xyz,
        rgb=cloud.rgb,
        attributes={k: v for k, v in cloud.attributes.items() if k in keep},
        crs=cloud.crs,
        offset=cloud.offset,
        scale=cloud.scale,
    )
