"""Ray casting against the scene's parts (Open3D ``RaycastingScene``), with part lookup."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from fusion.synth.meshes import Part

_INVALID = o3d.t.geometry.RaycastingScene.INVALID_ID


@dataclass(frozen=True)
class Hits:
    """What a batch of N rays hit.

    Attributes:
        t: (N,) float32 ray parameter of the hit in units of the ray direction's length
            (``inf`` on a miss).
        part: (N,) int32 index of the part hit (-1 on a miss).
        normal: (N, 3) float32 unit normal of the triangle hit (outward winding; 0 on a miss).
    """

    t: NDArray[np.float32]
    part: NDArray[np.int32]
    normal: NDArray[np.float32]

    @property
    def hit(self) -> NDArray[np.bool_]:
        """(N,) mask of the rays that hit something."""
        return self.part >= 0


class SceneCaster:
    """A ``RaycastingScene`` over a fixed list of parts (all, or a subset by part index).

    Args:
        parts: every part of the scene; hits report indices into this list.
        include: indices of the parts to put in the scene (default: all).
    """

    def __init__(self, parts: Sequence[Part], include: Sequence[int] | None = None) -> None:
        self._scene = o3d.t.geometry.RaycastingScene()
        self.n_parts = len(parts)
        keep = range(len(parts)) if include is None else include
        geom_to_part: list[int] = []
        for i in keep:
            p = parts[i]
            gid = self._scene.add_triangles(
                o3d.core.Tensor.from_numpy(np.ascontiguousarray(p.vertices, dtype=np.float32)),
                o3d.core.Tensor.from_numpy(np.ascontiguousarray(p.triangles, dtype=np.uint32)),
            )
            if gid != len(geom_to_part):
                raise RuntimeError("RaycastingScene geometry ids are not sequential")
            geom_to_part.append(i)
        self._geom_to_part = np.asarray(geom_to_part + [-1], dtype=np.int32)

    def cast(self, origins: NDArray[np.floating], directions: NDArray[np.floating]) -> Hits:
        """Cast N rays: origins (N, 3) or (3,), directions (N, 3), lidar_local frame, m."""
        d = np.asarray(directions, dtype=np.float32)
        rays = np.empty((len(d), 6), dtype=np.float32)
        rays[:, :3] = np.asarray(origins, dtype=np.float32)
        rays[:, 3:] = d
        ans = self._scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
        gid = ans["geometry_ids"].numpy()
        index = np.where(gid == _INVALID, len(self._geom_to_part) - 1, gid)
        index = np.minimum(index, len(self._geom_to_part) - 1).astype(np.intp)
        part = self._geom_to_part[index]
        return Hits(
            t=ans["t_hit"].numpy().astype(np.float32, copy=False),
            part=part,
            normal=ans["primitive_normals"].numpy().astype(np.float32, copy=False),
        )

    def distance(self, xyz: NDArray[np.floating]) -> NDArray[np.float32]:
        """(N,) unsigned distance of (N, 3) points to the nearest triangle, m."""
        q = o3d.core.Tensor.from_numpy(np.ascontiguousarray(xyz, dtype=np.float32))
        return self._scene.compute_distance(q).numpy()
