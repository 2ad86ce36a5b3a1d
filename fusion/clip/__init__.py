"""Clipping clouds to the object: a registry of clippers selected by ``type``.

``build_region(section, ClipInputs(reference=..., cameras=...))`` returns a picklable region
whose ``contains(xyz)`` is vectorised; :func:`clip_file` streams LAS/LAZ through it in chunks.
Built-in types: ``convex_hull`` (3D hull of the reference, outliers removed, grown by a
margin), ``camera_hull`` (2D hull of the camera centres between a floor and a ceiling),
``camera_plane`` (in front of the cameras and inside their image frames).
"""

from fusion.clip.base import (
    CLIPPERS,
    ClipInputs,
    ClipperConfig,
    Region,
    build_region,
    known_names,
    register_clipper,
    registry,
    validate_clipper_config,
)
from fusion.clip.frames import CameraSet, load_cameras, load_transform, map_camera
from fusion.clip.regions import (
    CameraHullConfig,
    CameraPlaneConfig,
    ConvexHullConfig,
    grown_hull_vertices,
    remove_outliers,
)
from fusion.clip.run import ClipCounts, check_overlap, clip_file, las_bounds, read_whole

__all__ = [
    "CLIPPERS",
    "CameraHullConfig",
    "CameraPlaneConfig",
    "CameraSet",
    "ClipCounts",
    "ClipInputs",
    "ClipperConfig",
    "ConvexHullConfig",
    "Region",
    "build_region",
    "check_overlap",
    "clip_file",
    "grown_hull_vertices",
    "known_names",
    "las_bounds",
    "load_cameras",
    "load_transform",
    "map_camera",
    "read_whole",
    "register_clipper",
    "registry",
    "remove_outliers",
    "validate_clipper_config",
]
