"""The photogrammetry-style cloud: surface points seen by the photos, noisy, in a "photo" frame.

It stands in for a NeRF/3DGS/SfM export: points are sampled from the pixel-centre hits of the
rendered photos (so it covers what the cameras saw: the target and the floor and walls near
it), coloured by texture × shading, perturbed by isotropic Gaussian noise (sigma relative to
the target's size), mixed with uniform outliers, and finally mapped into an arbitrary frame by
a known random similarity: ``xyz_photo = T_lidar_photo.inverse().apply(xyz_local)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import random_rotation
from fusion.synth._random import STREAM_PHOTO_CLOUD, STREAM_TRANSFORM, stream_rng
from fusion.synth.photos import RenderedView, Shading, shade_points
from fusion.synth.spec import SceneSpec
from fusion.synth.world import SyntheticWorld
from fusion.types import CameraView, Cloud, Sim3


def random_similarity(spec: SceneSpec) -> Sim3:
    """``T_lidar_photo`` of the scene: log-uniform scale in ``photo_cloud.scale_range``,
    uniform random rotation, translation uniform in ±``translation_range`` m per axis."""
    rng = stream_rng(spec.seed, STREAM_TRANSFORM)
    lo, hi = spec.photo_cloud.scale_range
    scale = math.exp(rng.uniform(math.log(lo), math.log(hi))) if hi > lo else lo
    R = random_rotation(rng)
    tr = spec.photo_cloud.translation_range
    t = rng.uniform(-tr, tr, 3) if tr > 0 else np.zeros(3)
    return Sim3(scale, R, t)


@dataclass
class PhotoCloudTruth:
    """What is known about the photo cloud.

    Attributes:
        T_lidar_photo: maps photo-frame points into the lidar_local frame.
        sigma_m: noise standard deviation per axis in the lidar_local frame, m.
        points: surface points (before outliers).
        outliers: outlier points added.
        crop_centre: (3,) lidar_local centre of the region sampled, m.
        crop_radius_m: radius of that region, m.
    """

    T_lidar_photo: Sim3
    sigma_m: float
    points: int
    outliers: int
    crop_centre: NDArray[np.float64]
    crop_radius_m: float

    @property
    def sigma_photo(self) -> float:
        """Noise standard deviation per axis in photo-frame units."""
        return self.sigma_m / self.T_lidar_photo.scale

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "points": self.points,
            "outliers": self.outliers,
            "noise_sigma_m": self.sigma_m,
            "noise_sigma_photo": self.sigma_photo,
            "crop_centre": self.crop_centre.tolist(),
            "crop_radius_m": self.crop_radius_m,
        }


@dataclass
class PhotoCloudSampler:
    """Collects surface samples from rendered views, then builds the photo cloud.

    Args:
        world: the scene.
        n_views: how many views will be added (each contributes an equal share of points).
    """

    world: SyntheticWorld
    n_views: int
    _xyz: list[NDArray[np.float64]] = field(default_factory=list)
    _part: list[NDArray[np.int32]] = field(default_factory=list)
    _normal: list[NDArray[np.float32]] = field(default_factory=list)

    @property
    def crop_centre(self) -> NDArray[np.float64]:
        """(3,) centre of the sampled region (the target's box centre), lidar_local, m."""
        return self.world.target.centre

    @property
    def crop_radius(self) -> float:
        """Radius of the sampled region, m."""
        return self.world.spec.photo_cloud.crop_radius * self.world.target.half_diagonal

    def add(self, index: int, camera: CameraView, view: RenderedView) -> int:
        """Sample points seen by view ``index``; returns how many were taken."""
        quota = self._quota(index)
        xyz = view.points(camera).reshape(-1, 3)
        part = view.part.reshape(-1)
        with np.errstate(invalid="ignore"):
            near = np.linalg.norm(xyz - self.crop_centre, axis=1) <= self.crop_radius
        candidates = np.flatnonzero((part >= 0) & near)
        rng = stream_rng(self.world.spec.seed, STREAM_PHOTO_CLOUD, index)
        take = min(quota, len(candidates))
        pick = np.sort(rng.choice(candidates, size=take, replace=False))
        self._xyz.append(xyz[pick])
        self._part.append(part[pick])
        self._normal.append(view.normal.reshape(-1, 3)[pick])
        return take

    def _quota(self, index: int) -> int:
        total = self.world.spec.photo_cloud.points
        return total // self.n_views + (1 if index < total % self.n_views else 0)

    def build(self) -> tuple[Cloud, PhotoCloudTruth]:
        """The photo cloud (photo frame) and its truth.

        Returns:
            A Cloud with xyz (N, 3) in photo-frame units, rgb (N, 3) uint8 and attributes
            ``object_id`` (uint16, 0 for outliers and the building) and ``outlier`` (uint8),
            shuffled; and the :class:`PhotoCloudTruth`.
        """
        world = self.world
        pc = world.spec.photo_cloud
        rng = stream_rng(world.spec.seed, STREAM_PHOTO_CLOUD, 1 << 30)
        xyz = np.concatenate(self._xyz) if self._xyz else np.empty((0, 3))
        part = np.concatenate(self._part) if self._part else np.empty(0, dtype=np.int32)
        normal = (
            np.concatenate(self._normal) if self._normal else np.empty((0, 3), dtype=np.float32)
        )
        rgb = shade_points(world, xyz, part, normal, Shading.from_spec(world.spec.photos))
        object_id = world.part_object_id[part]
        sigma = pc.noise * float(np.linalg.norm(world.target.size))
        noisy = xyz + rng.normal(0.0, sigma, xyz.shape) if sigma > 0 else xyz
        n_out = round(pc.outlier_fraction * len(xyz))
        r = self.crop_radius
        out_xyz = self.crop_centre + rng.uniform(-r, r, (n_out, 3))
        out_rgb = rng.uniform(0.0, 1.0, (n_out, 3)).astype(np.float32)
        order = rng.permutation(len(xyz) + n_out)
        T = random_similarity(world.spec)
        all_xyz = np.concatenate([noisy, out_xyz])[order]
        cloud = Cloud(
            xyz=T.inverse().apply(all_xyz),
            rgb=np.round(np.concatenate([rgb, out_rgb])[order] * 255.0).astype(np.uint8),
            attributes={
                "object_id": np.concatenate([object_id, np.zeros(n_out, np.uint16)])[order],
                "outlier": np.concatenate([np.zeros(len(xyz), np.uint8), np.ones(n_out, np.uint8)])[
                    order
                ],
            },
        )
        truth = PhotoCloudTruth(T, sigma, len(xyz), n_out, self.crop_centre, r)
        return cloud, truth
