"""truth.json: everything known about a generated scene, and typed access to it.

Every truth quantity is in the **lidar_local** frame: the LiDAR file's absolute coordinates
minus ``lidar_offset`` (``"frame": "lidar_local"``). File paths are relative to the folder
holding truth.json.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fusion.atomic import read_json_object
from fusion.errors import InputError
from fusion.synth.lidar import LidarStats, station_origins
from fusion.synth.meshes import CLASS_BUILDING, CLASS_GROUND, CLASS_OBJECT
from fusion.synth.photo_cloud import PhotoCloudTruth
from fusion.synth.world import SyntheticWorld
from fusion.types import CameraView, Sim3

TRUTH_FORMAT = "fusion.synth.truth/1"
"""Value of truth.json's ``format`` key."""


def build_truth(
    world: SyntheticWorld,
    lidar: LidarStats,
    cameras: Sequence[CameraView],
    photo_cloud: PhotoCloudTruth,
    files: Mapping[str, Any],
) -> dict[str, Any]:
    """The truth dict written to truth.json (JSON-ready, deterministic for a seed).

    Args:
        world: the scene.
        lidar: statistics of the written scan.
        cameras: the photo cameras (lidar_local world frame).
        photo_cloud: the photo cloud's transform and noise.
        files: output paths relative to the scene folder (``lidar``, ``photo_cloud``, ...).
    """
    spec = world.spec
    b = spec.building
    target = world.target
    origins = station_origins(world)
    building: dict[str, Any] = {
        "length": b.length,
        "width": b.width,
        "height": b.height,
        "wall_thickness": b.wall_thickness,
        "floor_z": 0.0,
        "ceiling": b.ceiling,
        "R_local_building": world.geometry.R_local_building.tolist(),
        "walls": [w.to_dict() for w in world.geometry.walls],
    }
    if world.geometry.partitions:  # absent for one room, as before partitions existed
        building["partitions"] = [p.to_dict() for p in world.geometry.partitions]
    return {
        "format": TRUTH_FORMAT,
        "seed": spec.seed,
        "frame": "lidar_local",
        "lidar_offset": world.offset.tolist(),
        "crs_epsg": spec.georef.epsg,
        "building_yaw_deg": b.yaw_deg,
        "building_yaw_deg_mod90": b.yaw_deg % 90.0,
        "building": building,
        "classification": {
            "object": CLASS_OBJECT,
            "ground": CLASS_GROUND,
            "building": CLASS_BUILDING,
        },
        "objects": [o.to_dict() for o in world.geometry.objects],
        "target_object": {"name": target.name, "id": target.object_id},
        "T_lidar_photo": photo_cloud.T_lidar_photo.to_dict(),
        "cameras": [c.to_dict() for c in cameras],
        "lidar": {
            **lidar.to_dict(),
            "stations": [
                {"id": i, "position": origins[i].tolist(), "points": lidar.station_points[i]}
                for i in range(len(origins))
            ],
            "range_noise_sigma_m": spec.lidar.range_noise_sigma,
            "dropout": spec.lidar.dropout,
        },
        "photo_cloud": photo_cloud.to_dict(),
        "files": dict(files),
        "spec": spec.model_dump(mode="json"),
    }


@dataclass(frozen=True)
class SceneTruth:
    """A loaded truth.json with typed accessors.

    Attributes:
        path: the truth.json file.
        data: its parsed content.
    """

    path: Path
    data: dict[str, Any]

    @property
    def folder(self) -> Path:
        """The scene folder (file paths in the truth are relative to it)."""
        return self.path.parent

    @property
    def lidar_offset(self) -> np.ndarray:
        """(3,) float64: absolute LiDAR coordinates = lidar_local + this."""
        return np.asarray(self.data["lidar_offset"], dtype=np.float64)

    @property
    def T_lidar_photo(self) -> Sim3:
        """Maps photo-cloud coordinates into the lidar_local frame."""
        return Sim3.from_dict(self.data["T_lidar_photo"])

    @property
    def cameras(self) -> list[CameraView]:
        """The photo cameras (lidar_local world frame)."""
        return [CameraView.from_dict(c) for c in self.data["cameras"]]

    @property
    def target(self) -> dict[str, Any]:
        """The target object's entry of ``objects``."""
        name = self.data["target_object"]["name"]
        return next(o for o in self.data["objects"] if o["name"] == name)

    def file(self, key: str) -> Path:
        """Absolute path of output ``key`` (``lidar``, ``photo_cloud``, ``photos_dir``, ...)."""
        return self.folder / self.data["files"][key]

    @property
    def images(self) -> list[Path]:
        """Absolute paths of the photos, in camera order."""
        return [self.folder / p for p in self.data["files"]["images"]]


def load_truth(path: str | Path) -> SceneTruth:
    """Read truth.json (``path`` is the file or the scene folder holding it).

    Raises:
        InputError: missing or unreadable file, or not a fusion.synth truth file.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "truth.json"
    data = read_json_object(p)
    if data.get("format") != TRUTH_FORMAT:
        raise InputError(
            p, "not a fusion.synth truth file", field="format", expected=repr(TRUTH_FORMAT)
        )
    return SceneTruth(p, data)
