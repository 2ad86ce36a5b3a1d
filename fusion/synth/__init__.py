"""Ground-truth synthetic scenes: meshes, simulated LiDAR, rendered photos, a photo cloud.

``generate_scene(SceneSpec(), "out/")`` writes a metric, georeferenced LiDAR scan (LAS/LAZ)
of a textured room with objects, photos of the target object with their true cameras, a
photogrammetry-style cloud in an arbitrary similarity frame, and truth.json relating them all
in the ``lidar_local`` frame (the LiDAR's absolute coordinates minus ``georef.offset``).
"""

from __future__ import annotations

from fusion.synth.lidar import (
    LidarStats,
    iter_lidar_chunks,
    resolution_for_point_count,
    scan_resolution,
    with_point_count,
    write_lidar,
)
from fusion.synth.meshes import (
    ObjectTruth,
    PartitionTruth,
    SceneGeometry,
    WallTruth,
    build_geometry,
)
from fusion.synth.photo_cloud import random_similarity
from fusion.synth.photos import camera_poses, render_view
from fusion.synth.scene import SceneOutputs, generate_scene
from fusion.synth.spec import (
    BuildingSpec,
    GeorefSpec,
    LidarSpec,
    ObjectSpec,
    OpeningSpec,
    PartitionOpeningSpec,
    PartitionSpec,
    PhotoCloudSpec,
    PhotoSpec,
    SceneSpec,
    StationSpec,
    TextureSpec,
)
from fusion.synth.truth import SceneTruth, load_truth
from fusion.synth.world import SyntheticWorld, build_world

__all__ = [
    "BuildingSpec",
    "GeorefSpec",
    "LidarSpec",
    "LidarStats",
    "ObjectSpec",
    "ObjectTruth",
    "OpeningSpec",
    "PartitionOpeningSpec",
    "PartitionSpec",
    "PartitionTruth",
    "PhotoCloudSpec",
    "PhotoSpec",
    "SceneGeometry",
    "SceneOutputs",
    "SceneSpec",
    "SceneTruth",
    "StationSpec",
    "SyntheticWorld",
    "TextureSpec",
    "WallTruth",
    "build_geometry",
    "build_world",
    "camera_poses",
    "generate_scene",
    "iter_lidar_chunks",
    "load_truth",
    "random_similarity",
    "render_view",
    "resolution_for_point_count",
    "scan_resolution",
    "with_point_count",
    "write_lidar",
]
