"""Dense reconstruction scored as the multi-view stereo benchmarks do (ETH3D, Tanks and Temples).

* accuracy(τ): the share of reconstructed points within τ of the true surface;
* completeness(τ): the share of the true surface's samples within τ of the reconstruction;
* F(τ) = 2 · accuracy · completeness / (accuracy + completeness).

Surfaces are triangle meshes (Open3D ray-casting scenes give exact point-to-triangle
distances). Completeness is counted over surface samples that some camera sees: in its frame,
in front of it, and not hidden by any surface of the scene (an object's face resting on the
floor is never seen and is left out).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from fusion.errors import InputError
from fusion.geometry import estimate_similarity
from fusion.optional import optional_import
from fusion.types import F64, CameraView, Sim3


@dataclass
class Mesh:
    """A triangle mesh: ``vertices`` (V, 3) float64 and ``triangles`` (T, 3) int."""

    vertices: F64
    triangles: np.ndarray

    def area(self) -> float:
        """Total surface area."""
        a, b, c = (self.vertices[self.triangles[:, i]] for i in range(3))
        return float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())


def read_mesh(path: str | Path) -> Mesh:
    """A triangle mesh file (PLY, OBJ, ... as Open3D reads them)."""
    o3d = optional_import("open3d", "open3d", "MVS evaluation against a mesh")
    p = Path(path)
    if not p.is_file():
        raise InputError(p, "mesh file not found", expected="a triangle mesh (PLY)")
    m = o3d.io.read_triangle_mesh(str(p))
    tri = np.asarray(m.triangles)
    if len(tri) == 0:
        raise InputError(p, "no triangles", expected="a triangle mesh")
    return Mesh(np.asarray(m.vertices, dtype=np.float64), tri.astype(np.int64))


def _raycasting_scene(meshes: Sequence[Mesh]) -> Any:
    o3d = optional_import("open3d", "open3d", "MVS evaluation against a mesh")
    scene = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        scene.add_triangles(
            o3d.core.Tensor(m.vertices.astype(np.float32)),
            o3d.core.Tensor(m.triangles.astype(np.uint32)),
        )
    return scene


def surface_distance(points: F64, meshes: Sequence[Mesh]) -> F64:
    """(N,) distance of each point to the nearest triangle of ``meshes``."""
    o3d = optional_import("open3d", "open3d", "MVS evaluation against a mesh")
    scene = _raycasting_scene(meshes)
    q = o3d.core.Tensor(np.asarray(points, dtype=np.float32).reshape(-1, 3))
    return np.asarray(scene.compute_distance(q).numpy(), dtype=np.float64)


def sample_surface(mesh: Mesh, spacing: float, seed: int = 0) -> F64:
    """(S, 3) points uniformly on the surface, about one per ``spacing``² of area."""
    rng = np.random.default_rng(seed)
    a, b, c = (mesh.vertices[mesh.triangles[:, i]] for i in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    n = max(1, round(float(areas.sum()) / spacing**2))
    tri = rng.choice(len(areas), n, p=areas / areas.sum())
    r1 = np.sqrt(rng.random(n))[:, None]
    r2 = rng.random(n)[:, None]
    return (1 - r1) * a[tri] + r1 * (1 - r2) * b[tri] + r1 * r2 * c[tri]


def visible_mask(
    samples: F64, cameras: Sequence[CameraView], occluders: Sequence[Mesh], tol: float
) -> np.ndarray:
    """(S,) True where some camera sees the sample: it projects into the image in front of the
    camera and the ray from the camera's centre first meets a surface within ``tol`` of it."""
    o3d = optional_import("open3d", "open3d", "MVS evaluation against a mesh")
    scene = _raycasting_scene(occluders)
    seen = np.zeros(len(samples), bool)
    for cam in cameras:
        uv, z = cam.project(samples)
        inside = (z > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] < cam.width - 0.5)
        inside &= (uv[:, 1] >= -0.5) & (uv[:, 1] < cam.height - 0.5) & ~seen
        idx = np.nonzero(inside)[0]
        if len(idx) == 0:
            continue
        d = samples[idx] - cam.centre_world
        dist = np.linalg.norm(d, axis=1)
        rays = np.hstack([np.broadcast_to(cam.centre_world, d.shape), d / dist[:, None]])
        hit = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
        seen[idx[hit >= dist - tol]] = True
    return seen


@dataclass
class MvsScore:
    """Accuracy, completeness and F-score at one tolerance (shares 0..1)."""

    tau: float
    accuracy: float
    completeness: float
    f_score: float

    def to_dict(self) -> dict[str, float]:
        """JSON-ready form: every field under its own name (all are plain numbers), so the
        dataclass's own field list is the one place that names them."""
        return asdict(self)


def f_score(accuracy: float, completeness: float) -> float:
    """The harmonic mean of accuracy and completeness (0 when both are 0)."""
    s = accuracy + completeness
    return 0.0 if s <= 0 else 2.0 * accuracy * completeness / s


def score(point_distances: F64, sample_distances: F64, taus: Sequence[float]) -> list[MvsScore]:
    """Scores at each τ from the points' distances to the truth and the truth samples'
    distances to the points."""
    out = []
    for tau in taus:
        acc = float(np.mean(point_distances <= tau)) if len(point_distances) else 0.0
        comp = float(np.mean(sample_distances <= tau)) if len(sample_distances) else 0.0
        out.append(MvsScore(float(tau), acc, comp, f_score(acc, comp)))
    return out


def nearest_distance(queries: F64, points: F64) -> F64:
    """(Q,) distance from each query to its nearest point (inf when there are none)."""
    if len(points) == 0:
        return np.full(len(queries), np.inf)
    return np.asarray(cKDTree(points).query(queries, k=1, workers=-1)[0], dtype=np.float64)


def in_box(points: F64, centre: F64, axes: F64, half_extents: F64, margin: float) -> np.ndarray:
    """(N,) True for points inside an oriented box (rows of ``axes`` are its unit axes) grown
    by ``margin`` on every side."""
    local = (np.asarray(points) - centre) @ np.asarray(axes).T
    return np.all(np.abs(local) <= np.asarray(half_extents) + margin, axis=1)


def align_by_centres(
    sfm: Sequence[CameraView], truth: Sequence[CameraView], pairs: Sequence[tuple[int, int]]
) -> Sim3:
    """``T_truth_sfm``: the similarity taking the SfM camera centres onto the true ones
    (Umeyama) over the (sfm index, truth index) pairs."""
    src = np.stack([sfm[i].centre_world for i, _ in pairs])
    dst = np.stack([truth[j].centre_world for _, j in pairs])
    return estimate_similarity(src, dst)
