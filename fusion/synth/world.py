"""The built scene: geometry, texture and ray caster for one :class:`SceneSpec`."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from fusion.synth._random import STREAM_TEXTURE, stream_rng
from fusion.synth._raycast import SceneCaster
from fusion.synth.meshes import ObjectTruth, SceneGeometry, build_geometry
from fusion.synth.spec import SceneSpec
from fusion.synth.texture import SolidTexture, make_texture

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SyntheticWorld:
    """Everything needed to scan and photograph a scene (lidar_local frame throughout).

    Attributes:
        spec: the validated scene spec.
        geometry: meshes plus wall/object truth.
        texture: the solid texture over ``geometry.parts``.
        caster: a ray caster over all parts.
    """

    spec: SceneSpec
    geometry: SceneGeometry
    texture: SolidTexture
    caster: SceneCaster

    @property
    def offset(self) -> np.ndarray:
        """(3,) float64 georeferenced offset: absolute LiDAR coordinates = lidar_local + this."""
        return np.asarray(self.spec.georef.offset, dtype=np.float64)

    @property
    def target(self) -> ObjectTruth:
        """Truth of the target object."""
        return self.geometry.objects[self.spec.target_index]

    @cached_property
    def part_object_id(self) -> np.ndarray:
        """(P,) uint16 object_id of each part."""
        return np.array([p.object_id for p in self.geometry.parts], dtype=np.uint16)

    @cached_property
    def part_classification(self) -> np.ndarray:
        """(P,) uint8 LAS classification of each part."""
        return np.array([p.classification for p in self.geometry.parts], dtype=np.uint8)

    def caster_without(self, object_id: int) -> SceneCaster:
        """A ray caster over every part except those of ``object_id`` (same part indices)."""
        keep = [i for i, p in enumerate(self.geometry.parts) if p.object_id != object_id]
        return SceneCaster(self.geometry.parts, keep)


def build_world(spec: SceneSpec) -> SyntheticWorld:
    """Build the meshes, texture and ray caster of ``spec`` (deterministic in ``spec.seed``)."""
    geometry = build_geometry(spec)
    materials = [p.material for p in geometry.parts]
    texture = make_texture(materials, spec.texture, stream_rng(spec.seed, STREAM_TEXTURE))
    caster = SceneCaster(geometry.parts)
    n_tri = sum(len(p.triangles) for p in geometry.parts)
    log.info("scene: %d parts, %d triangles", len(geometry.parts), n_tri)
    return SyntheticWorld(spec, geometry, texture, caster)
