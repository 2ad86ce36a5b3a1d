"""The one place where :class:`~fusion.types.Cloud` meets Open3D point clouds.

Open3D is imported lazily, so modules that never touch it do not pay for its import.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from fusion.types import Cloud

if TYPE_CHECKING:
    import open3d as o3d


def to_open3d(cloud: Cloud) -> o3d.geometry.PointCloud:
    """An Open3D point cloud with the points, colours (0..1) and normals of ``cloud``.

    Attributes, CRS and offsets have no Open3D counterpart and are not carried.
    """
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.xyz))
    if cloud.rgb is not None:
        pcd.colors = o3d.utility.Vector3dVector(cloud.rgb.astype(np.float64) / 255.0)
    if cloud.normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(cloud.normals.astype(np.float64))
    return pcd


def from_open3d(pcd: o3d.geometry.PointCloud) -> Cloud:
    """A :class:`Cloud` from an Open3D point cloud (colours rounded to uint8)."""
    xyz = np.asarray(pcd.points, dtype=np.float64)
    rgb = None
    if pcd.has_colors():
        rgb = np.clip(np.rint(np.asarray(pcd.colors) * 255.0), 0, 255).astype(np.uint8)
    normals = np.asarray(pcd.normals, dtype=np.float32) if pcd.has_normals() else None
    return Cloud(xyz=xyz, rgb=rgb, normals=normals)
