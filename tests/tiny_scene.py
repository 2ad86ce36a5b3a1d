"""A tiny synthetic scene (a few seconds to generate) shared by the stage tests."""

from __future__ import annotations

from typing import Any


def tiny_scene(
    *, seed: int = 3, yaw_deg: float = 12.0, resolution_deg: float = 0.4, photos: int = 2
) -> dict[str, Any]:
    """A 6 × 5 m room with a bench and a statue, two scanner stations, few small photos."""
    return {
        "seed": seed,
        "building": {
            "length": 6.0,
            "width": 5.0,
            "height": 2.6,
            "yaw_deg": yaw_deg,
            "ground_margin": 1.0,
            "openings": [],
        },
        "objects": [
            {"name": "bench", "type": "bench", "size": [1.6, 0.4, 0.45], "position": [-1.2, 1.4]},
            {"name": "statue", "type": "statue", "size": [0.6, 0.5, 1.4], "position": [0.8, -0.6]},
        ],
        "target_object": "statue",
        "lidar": {
            "format": "las",
            "angular_resolution_deg": resolution_deg,
            "stations": [{"position": [-2.0, -1.5, 1.4]}, {"position": [1.8, 1.2, 1.5]}],
        },
        "photos": {
            "count": photos,
            "width": 64,
            "height": 48,
            "ring_heights": [1.0],
            "distance": 1.9,
        },
        "photo_cloud": {"points": 2000},
    }
