"""Helpers of the synth tests: the small scene spec (fixed seed) and small utilities."""

from __future__ import annotations

from typing import Any

import numpy as np

from fusion.synth import SceneSpec, SyntheticWorld
from fusion.synth.lidar import iter_lidar_chunks
from fusion.types import Cloud

SMALL: dict[str, Any] = {
    "seed": 7,
    "building": {
        "length": 6.0,
        "width": 5.0,
        "height": 2.6,
        "yaw_deg": 31.0,
        "ground_margin": 2.0,
        "openings": [
            {"wall": "south", "centre": -1.5, "width": 0.9, "sill": 0.0, "height": 2.0},
            {"wall": "north", "centre": 1.0, "width": 1.0, "sill": 0.9, "height": 1.0},
        ],
    },
    "objects": [
        {
            "name": "bench",
            "type": "bench",
            "size": [1.6, 0.4, 0.45],
            "position": [-1.5, 1.6],
            "yaw_deg": 10.0,
        },
        {
            "name": "statue",
            "type": "statue",
            "size": [0.6, 0.5, 1.4],
            "position": [0.6, -0.3],
            "yaw_deg": -30.0,
        },
    ],
    "target_object": "statue",
    "lidar": {
        "format": "las",
        "angular_resolution_deg": 0.8,
        "stations": [{"position": [-2.0, -1.5, 1.4]}, {"position": [1.8, 1.2, 1.5]}],
        "chunk_rays": 50_000,
    },
    "photos": {
        "count": 12,
        "width": 320,
        "height": 240,
        "ring_heights": [1.0, 1.6],
        "distance": 1.9,
    },
    "photo_cloud": {"points": 20_000},
}
"""The small test scene (a plain dict, as parsed from YAML)."""


def small_spec(**updates: Any) -> SceneSpec:
    """The small spec with top-level or ``section.key`` updates, e.g. ``{"lidar.dropout": 0}``."""
    data: dict[str, Any] = {k: (dict(v) if isinstance(v, dict) else v) for k, v in SMALL.items()}
    for key, value in updates.items():
        section, _, name = key.partition("__")
        if name:
            data[section] = {**data.get(section, {}), name: value}
        else:
            data[section] = value
    return SceneSpec.model_validate(data)


def scan(world: SyntheticWorld | SceneSpec, **kwargs: Any) -> Cloud:
    """The whole scan of ``world`` as one Cloud."""
    return Cloud.concat(list(iter_lidar_chunks(world, **kwargs)))


def local(cloud: Cloud, world: SyntheticWorld) -> np.ndarray:
    """The cloud's absolute coordinates in the lidar_local frame."""
    return cloud.xyz - world.offset
