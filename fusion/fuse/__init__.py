"""Fusing clouds: weighted voxel centroids (density-adaptive voxel size), colour onto geometry.

* :func:`fuse_files` streams LAS/LAZ (and reads smaller formats whole) in chunks on an
  executor, reducing each chunk to mergeable per-voxel sums (:mod:`fusion.fuse.voxel`).
* :func:`colour_from_nearest` / :func:`colour_from_views` colour uncoloured points from nearby
  photo points or from the photos, with an occlusion test against the LiDAR depth.
* :func:`write_fused` writes LAS (extra dims ``source``, ``weight``, ``count``, ...) or PLY.
"""

from fusion.fuse.colour import (
    ProjectionOptions,
    colour_from_nearest,
    colour_from_views,
    colour_voxels,
    sample_bilinear,
    zbuffer,
)
from fusion.fuse.output import (
    COLOUR_NEAREST,
    COLOUR_NONE,
    COLOUR_OWN,
    COLOUR_PROJECTION,
    fused_cloud,
    write_fused,
)
from fusion.fuse.stream import FuseResult, PointWeight, Source, fuse_files
from fusion.fuse.voxel import (
    FusedVoxels,
    VoxelGrid,
    VoxelSums,
    accumulate,
    coarsen,
    finalise,
    fuse_arrays,
    merge,
)

__all__ = [
    "COLOUR_NEAREST",
    "COLOUR_NONE",
    "COLOUR_OWN",
    "COLOUR_PROJECTION",
    "FuseResult",
    "FusedVoxels",
    "PointWeight",
    "ProjectionOptions",
    "Source",
    "VoxelGrid",
    "VoxelSums",
    "accumulate",
    "coarsen",
    "colour_from_nearest",
    "colour_from_views",
    "colour_voxels",
    "finalise",
    "fuse_arrays",
    "fuse_files",
    "fused_cloud",
    "merge",
    "sample_bilinear",
    "write_fused",
    "zbuffer",
]
