"""Reading registration inputs: any format the I/O layer reads; LAS/LAZ streamed and subsampled."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fusion.io import read_cloud
from fusion.types import Cloud


def read_points(path: str | Path, *, max_points: int, seed: int = 0) -> Cloud:
    """The cloud at ``path``; LAS/LAZ files with more than ``max_points`` points are streamed in
    chunks and every k-th point kept (even subsampling, bounded memory)."""
    p = Path(path)
    if p.suffix.lower() in (".las", ".laz"):
        from fusion.io.las import iter_las_chunks, las_info

        count = int(las_info(p).point_count)
        if count > max_points:
            step = math.ceil(count / max_points)
            parts = []
            for chunk in iter_las_chunks(p, chunk_points=1_000_000):
                parts.append(chunk.xyz[::step])
            return Cloud(xyz=np.concatenate(parts))
    cloud = read_cloud(p)
    if len(cloud) > max_points:
        rng = np.random.default_rng(seed)
        cloud = cloud.select(np.sort(rng.choice(len(cloud), max_points, replace=False)))
    return cloud
