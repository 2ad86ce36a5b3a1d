"""Small synthetic building clouds with a known yaw, as 1 mm LAS integers (for align tests)."""

from __future__ import annotations

import math

import numpy as np

from fusion.io.las import LasChunkWriter
from fusion.types import Cloud

OFFSET = np.array([500000.0, 5400000.0, 100.0])


def room_points(
    n: int,
    yaw_deg: float,
    *,
    noise_m: float = 0.002,
    seed: int = 0,
    length_m: float = 12.0,
    width_m: float = 8.0,
    height_m: float = 3.0,
    floor: bool = True,
) -> np.ndarray:
    """(n, 3) float64 points on the four walls (and floor) of a room rotated by ``yaw_deg``,
    with Gaussian noise along the surface normals, in metres around the origin."""
    rng = np.random.default_rng(seed)
    side = rng.integers(0, 5 if floor else 4, n)
    u = rng.uniform(-0.5, 0.5, n)
    v = rng.uniform(-0.5, 0.5, n)
    z = rng.uniform(0, height_m, n)
    x = np.where(side < 2, u * length_m, np.where(side == 2, -length_m / 2, length_m / 2))
    y = np.where(side < 2, np.where(side == 0, -width_m / 2, width_m / 2), u * width_m)
    e = rng.normal(0, noise_m, n)
    x = x + e * ((side == 2) | (side == 3))
    y = y + e * (side < 2)
    is_floor = side == 4
    x[is_floor] = u[is_floor] * length_m
    y[is_floor] = v[is_floor] * width_m
    z[is_floor] = e[is_floor]
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    pts = np.stack([c * x - s * y, s * x + c * y, z], axis=1)
    # Scan order, as a terrestrial scanner at the centre records them (azimuth sweeps).
    return pts[np.argsort(np.arctan2(pts[:, 1], pts[:, 0]), kind="stable")]


def cylinder_points(n: int, *, radius_m: float = 6.0, noise_m: float = 0.002, seed: int = 0):
    """(n, 3) points on a round building's wall (no dominant direction) plus a floor."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 2 * np.pi, n)
    r = radius_m + rng.normal(0, noise_m, n)
    z = rng.uniform(0, 3.0, n)
    pts = np.stack([r * np.cos(a), r * np.sin(a), z], axis=1)
    floor = rng.random(n) < 0.2
    pts[floor, :2] = rng.uniform(-radius_m / 1.5, radius_m / 1.5, (floor.sum(), 2))
    pts[floor, 2] = rng.normal(0, noise_m, floor.sum())
    return pts


def write_cloud_las(path, xyz_m: np.ndarray, *, chunk: int = 500_000, **attrs) -> None:
    """Write points (m, around the origin) at the georeferenced OFFSET as 1 mm LAS/LAZ."""
    n = len(xyz_m)
    rng = np.random.default_rng(1)
    attributes = {
        "intensity": rng.integers(0, 65535, n).astype(np.uint16),
        "object_id": (np.arange(n) % 7).astype(np.uint16),
        **attrs,
    }
    with LasChunkWriter(
        path,
        has_rgb=False,
        offset=OFFSET,
        crs_wkt='PROJCS["test"]',
        extra_dims={"object_id": np.uint16},
    ) as w:
        for s in range(0, n, chunk):
            sl = slice(s, min(n, s + chunk))
            w.write(
                Cloud(xyz=xyz_m[sl] + OFFSET, attributes={k: v[sl] for k, v in attributes.items()})
            )
