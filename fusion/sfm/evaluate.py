"""Accuracy of a reconstruction against known cameras and surfaces (synthetic truth, benchmarks).

The SfM frame is arbitrary, so recovered camera centres are first mapped onto the true ones by
a least-squares similarity (Umeyama); errors are then in the true frame's units.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fusion.geometry import estimate_similarity
from fusion.types import F64, CameraView, Sim3


@dataclass(frozen=True)
class CentreErrors:
    """Camera-centre accuracy after a similarity alignment.

    Attributes:
        T_true_sfm: the similarity mapping SfM coordinates into the true frame.
        errors: (M,) centre errors of the M common images, true-frame units.
        median: median of ``errors``.
        extent: the camera extent: largest distance between two true centres.
        names: the common image names, in the order of ``errors``.
    """

    T_true_sfm: Sim3
    errors: F64
    median: float
    extent: float
    names: list[str]

    @property
    def median_relative(self) -> float:
        """``median / extent`` (0.001 = 0.1 % of the camera extent)."""
        return self.median / self.extent


def centre_errors(recovered: Sequence[CameraView], truth: Sequence[CameraView]) -> CentreErrors:
    """Align the recovered centres to the true ones (matched by image name) and measure.

    Raises:
        ValueError: fewer than 3 images in common.
    """
    true_by_name = {c.name: c for c in truth}
    common = [c for c in recovered if c.name in true_by_name]
    if len(common) < 3:
        raise ValueError(f"need 3 images in common with the truth, got {len(common)}")
    src = np.array([c.centre_world for c in common])
    dst = np.array([true_by_name[c.name].centre_world for c in common])
    T = estimate_similarity(src, dst)
    err = np.linalg.norm(T.apply(src) - dst, axis=1)
    all_true = np.array([c.centre_world for c in truth])
    extent = float(np.max(np.linalg.norm(all_true[:, None] - all_true[None], axis=2)))
    return CentreErrors(T, err, float(np.median(err)), extent, [c.name for c in common])


def distance_to_mesh(xyz: F64, mesh_path: str | Path) -> F64:
    """(N,) unsigned distance of points (mesh frame) to the nearest triangle of a mesh file."""
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(Path(mesh_path))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    q = o3d.core.Tensor.from_numpy(np.ascontiguousarray(xyz, dtype=np.float32))
    return np.asarray(scene.compute_distance(q).numpy(), dtype=np.float64)


def knn_distance_stats(xyz: F64, k: int = 50) -> tuple[float, float]:
    """Mean and standard deviation of the mean distance of each point to its ``k`` nearest
    neighbours (scipy cKDTree), in the cloud's units."""
    from scipy.spatial import cKDTree

    pts = np.asarray(xyz, dtype=np.float64)
    k_eff = min(k, len(pts) - 1)
    if k_eff < 1:
        return float("nan"), float("nan")
    d, _ = cKDTree(pts).query(pts, k=k_eff + 1)
    per_point = d[:, 1:].mean(axis=1)
    return float(per_point.mean()), float(per_point.std())


def read_strecha_cameras(folder: str | Path) -> list[CameraView]:
    """Ground-truth cameras of the Strecha benchmark (``NNNN.jpg.camera``: K, 3 zeros, R
    camera → world, centre t, width height; metres). Names are the image names."""
    views = []
    for p in sorted(Path(folder).glob("*.camera")):
        v = np.array(p.read_text().split(), dtype=np.float64)
        K = v[:9].reshape(3, 3)
        R_world_cam = v[12:21].reshape(3, 3)
        c = v[21:24]
        R = R_world_cam.T
        views.append(CameraView(p.name[: -len(".camera")], K, int(v[24]), int(v[25]), R, -R @ c))
    return views
