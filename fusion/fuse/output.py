"""Writing a fused cloud: LAS/LAZ (extra dimensions ``source``, ``weight``, ``count``, per-source
counts, ``colour_source``, ``voxel_size_m``; the CRS of the inputs kept) or PLY, atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fusion.errors import InputError
from fusion.fuse.voxel import FusedVoxels
from fusion.resources import check_disk_space
from fusion.types import Cloud

COLOUR_NONE, COLOUR_OWN, COLOUR_NEAREST, COLOUR_PROJECTION = 0, 1, 2, 3
"""Values of the ``colour_source`` attribute."""
_WRITE_CHUNK = 1_000_000


def fused_cloud(
    voxels: FusedVoxels,
    names: list[str],
    colour_source: NDArray[np.uint8] | None = None,
    crs: str | None = None,
    sl: slice = slice(None),
) -> Cloud:
    """The fused voxels (optionally a slice of them) as a Cloud with the fusion attributes."""
    counts = voxels.counts[sl]
    attrs: dict[str, np.ndarray] = {
        "source": voxels.source_mask[sl],
        "weight": voxels.weight[sl].astype(np.float32),
        "count": counts.sum(axis=1).astype(np.uint32),
    }
    for i, name in enumerate(names):
        attrs[f"count_{name}"] = counts[:, i].astype(np.uint32)
    cs = colour_source if colour_source is not None else voxels.coloured.astype(np.uint8)
    attrs["colour_source"] = np.asarray(cs[sl], dtype=np.uint8)
    attrs["voxel_size_m"] = voxels.voxel_size_m[sl].astype(np.float32)
    return Cloud(xyz=voxels.xyz[sl], rgb=voxels.rgb[sl], attributes=attrs, crs=crs)


def write_fused(
    path: str | Path,
    voxels: FusedVoxels,
    names: list[str],
    *,
    colour_source: NDArray[np.uint8] | None = None,
    crs: str | None = None,
    scale_m: float = 0.001,
) -> Path:
    """Write the fused cloud to ``path`` (``.las``/``.laz`` in chunks, ``.ply`` whole).

    Raises:
        InputError: an unsupported extension or an empty fused cloud.
    """
    from fusion.io import write_cloud
    from fusion.io.las import LasChunkWriter

    p = Path(path)
    if len(voxels) == 0:
        raise InputError(p, "the fused cloud would be empty", expected="points with weight > 0")
    suffix = p.suffix.lower()
    probe = fused_cloud(voxels, names, colour_source, crs, slice(0, 1))
    # A LAS point format 7 record (36 B) or PLY's xyz float64 + colour, plus the attributes.
    per_point = 40 + sum(v.dtype.itemsize for v in probe.attributes.values())
    check_disk_space(p.parent, len(voxels) * per_point + 65536, what=f"writing {p}")
    if suffix == ".ply":
        write_cloud(p, fused_cloud(voxels, names, colour_source, crs))
        return p
    if suffix not in (".las", ".laz"):
        raise InputError(
            p, f"cannot write fused clouds as '{suffix}'", expected=".las, .laz or .ply"
        )
    extra = {k: v.dtype for k, v in probe.attributes.items()}
    offset = np.floor(voxels.xyz.min(axis=0))
    with LasChunkWriter(
        p, has_rgb=True, scale=(scale_m,) * 3, offset=offset, crs_wkt=crs, extra_dims=extra
    ) as writer:
        for s in range(0, len(voxels), _WRITE_CHUNK):
            writer.write(fused_cloud(voxels, names, colour_source, crs, slice(s, s + _WRITE_CHUNK)))
    return p
