"""Writing a fused cloud: LAS/LAZ (extra dimensions ``source``, ``weight``, ``count``, per-source
counts, ``colour_source``, ``voxel_size_m``; the CRS of the inputs kept) or PLY, atomically."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fusion.errors import InputError
from fusion.fuse.voxel import FusedVoxels
from fusion.resources import check_disk_space
from fusion.types import Cloud

REGISTRATION_VLR = ("fusion", 20)
"""(user id, record id) of the VLR holding the registration's σ and verdict (JSON)."""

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
    registration: dict[str, Any] | None = None,
) -> Path:
    """Write the fused cloud to ``path`` (``.las``/``.laz`` in chunks, ``.ply`` whole).

    ``registration``: the registration's ``sigma`` and ``degeneracy`` verdict (registration.json),
    stored in a LAS VLR :data:`REGISTRATION_VLR` as JSON.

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
    vlrs = [] if registration is None else [registration_vlr(registration)]
    with LasChunkWriter(
        p,
        has_rgb=True,
        scale=(scale_m,) * 3,
        offset=offset,
        crs_wkt=crs,
        extra_dims=extra,
        vlrs=vlrs,
    ) as writer:
        for s in range(0, len(voxels), _WRITE_CHUNK):
            writer.write(fused_cloud(voxels, names, colour_source, crs, slice(s, s + _WRITE_CHUNK)))
    return p


def registration_vlr(registration: dict[str, Any]) -> Any:
    """A laspy VLR holding ``registration`` (σ and verdict) as UTF-8 JSON."""
    import json

    import laspy

    user_id, record_id = REGISTRATION_VLR
    return laspy.VLR(
        user_id=user_id,
        record_id=record_id,
        description="registration sigma",
        record_data=json.dumps(registration).encode("utf-8"),
    )
