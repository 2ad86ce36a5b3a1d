"""Photos of the target object: camera rings, ray-cast rendering with supersampling, JPEGs.

Cameras follow :class:`fusion.types.CameraView` (COLMAP axes: x right, y down, z forward;
``x_cam = R_cam_world @ x_world + t_cam_world``; pixel centres at integer coordinates) with the
world being the lidar_local frame. Each pixel is the mean of ``supersample²`` rays; a ray's
colour is the solid texture at its hit point times Lambert shading (a key light, a weak fill
light from the other side and ambient); rays that miss see a sky gradient. A further ray
through each pixel centre gives the depth map, the part/object-id mask and the hit points the
photogrammetry-style cloud is sampled from.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from fusion.atomic import atomic_path
from fusion.errors import ConfigError
from fusion.synth._random import STREAM_CAMERAS, stream_rng
from fusion.synth._raycast import SceneCaster
from fusion.synth.spec import PhotoSpec
from fusion.synth.world import SyntheticWorld
from fusion.types import CameraView

log = logging.getLogger(__name__)

SKY_OBJECT_ID = 65535
"""Object id of mask pixels that see the sky."""
_CLEARANCE_M = 0.35
_BLOCK_RAYS = 1 << 20
_SKY_HORIZON = np.array([0.78, 0.84, 0.9], dtype=np.float32)
_SKY_ZENITH = np.array([0.36, 0.54, 0.84], dtype=np.float32)


@dataclass(frozen=True)
class Shading:
    """Lambert shading: ``ambient + key * max(0, n·l) + fill * max(0, n·f)``.

    Attributes:
        light: (3,) unit direction towards the key light, lidar_local frame.
        fill: (3,) unit direction towards the fill light.
        ambient: ambient share (0..1); key and fill share the rest 3:1.
    """

    light: NDArray[np.float32]
    fill: NDArray[np.float32]
    ambient: float

    @staticmethod
    def from_spec(photos: PhotoSpec) -> Shading:
        """The shading of ``photos.light_direction`` and ``photos.ambient``."""
        light = np.asarray(photos.light_direction, dtype=np.float64)
        norm = np.linalg.norm(light)
        if norm == 0:
            raise ValueError("photos.light_direction must not be zero")
        light /= norm
        fill = np.array([-light[0], -light[1], 0.4])
        fill /= np.linalg.norm(fill)
        return Shading(light.astype(np.float32), fill.astype(np.float32), photos.ambient)

    def __call__(self, normals: NDArray[np.float32]) -> NDArray[np.float32]:
        """Brightness factor (N,) float32 for unit normals (N, 3) facing the viewer."""
        diffuse = 1.0 - self.ambient
        key = np.maximum(normals @ self.light, 0.0)
        fill = np.maximum(normals @ self.fill, 0.0)
        return (self.ambient + diffuse * (0.75 * key + 0.25 * fill)).astype(np.float32)


def intrinsics(width: int, height: int, hfov_deg: float) -> NDArray[np.float64]:
    """(3, 3) pinhole matrix: square pixels, principal point at the image centre."""
    f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])


def look_at(
    centre: NDArray[np.float64], target: NDArray[np.float64], roll_deg: float = 0.0
) -> NDArray[np.float64]:
    """``R_cam_world`` (3, 3) of a camera at ``centre`` (3,) looking at ``target`` (3,), z up.

    Raises:
        ValueError: the viewing direction is vertical (the image's up is undefined).
    """
    forward = np.asarray(target, dtype=np.float64) - np.asarray(centre, dtype=np.float64)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-6:
        raise ValueError("look_at: viewing direction is vertical")
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    R = np.stack([right, down, forward])
    c, s = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    roll = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return roll @ R


def _auto_distance(world: SyntheticWorld, K: NDArray[np.float64], photos: PhotoSpec) -> float:
    size = world.target.size
    r_h = float(np.hypot(size[0], size[1]) / 2)
    tan_h = (photos.width / 2) / K[0, 0]
    tan_v = (photos.height / 2) / K[1, 1]
    d = max((size[2] / 2) / tan_v, r_h / tan_h) / photos.fill
    return d + r_h


def camera_poses(world: SyntheticWorld) -> list[CameraView]:
    """The photo cameras: rings at ``photos.ring_heights`` around the target object.

    Cameras look at the target's box centre (with jitter), are spread evenly in azimuth (rings
    staggered by half a step) and are pulled in where a wall or another object is nearer than
    the ring's radius (never into the target's own box). Deterministic in ``spec.seed``.

    Raises:
        ConfigError: something stands so close to the target that a camera cannot stand clear
            of the target's box.
    """
    spec = world.spec
    photos = spec.photos
    rng = stream_rng(spec.seed, STREAM_CAMERAS)
    K = intrinsics(photos.width, photos.height, photos.hfov_deg)
    target = world.target
    centre = target.centre
    radius = photos.distance if photos.distance is not None else _auto_distance(world, K, photos)
    around = world.caster_without(target.object_id)
    rings = len(photos.ring_heights)
    start = rng.uniform(0.0, 2.0 * math.pi)
    cameras: list[CameraView] = []
    for k, height in enumerate(photos.ring_heights):
        n = photos.count // rings + (1 if k < photos.count % rings else 0)
        if n == 0:
            continue
        az = start + 2.0 * math.pi * (np.arange(n) + 0.5 * k) / n
        dirs = np.stack([np.cos(az), np.sin(az), np.zeros(n)], axis=1)
        origin = np.array([centre[0], centre[1], height])
        free = around.cast(origin, dirs).t.astype(np.float64)
        # A photographer stands outside the object (its box's reach along each direction,
        # plus the clearance), pulled in where a wall or another object is nearer.
        reach = np.abs(dirs @ target.axes[:, :2]) @ (0.5 * target.size[:2]) + _CLEARANCE_M
        r = np.minimum(np.maximum(radius, reach), free - _CLEARANCE_M)
        if np.any(r < reach):
            k_min = int(np.argmin(r - reach))
            raise ConfigError(
                f"no room for the camera ring at {height} m: a wall or object is "
                f"{float(free[k_min]):.2f} m from the target's centre, inside the "
                f"{float(reach[k_min]):.2f} m the cameras need to stand clear of it (ring radius "
                f"{radius:.2f} m)",
                key="photos.ring_heights",
            )
        if np.any(r < 0.5 * radius):
            log.warning(
                "photos: ring %d cameras pulled in to %.2f m (wanted %.2f m)",
                k,
                float(r.min()),
                radius,
            )
        for i in range(n):
            c = origin + r[i] * dirs[i] + rng.normal(0.0, photos.jitter_m, 3)
            dist = float(np.linalg.norm(centre - c))
            look = centre + rng.normal(0.0, dist * math.tan(math.radians(photos.jitter_deg)), 3)
            R = look_at(c, look, roll_deg=float(rng.normal(0.0, photos.jitter_deg)))
            name = f"IMG_{len(cameras):04d}.jpg"
            cameras.append(CameraView(name, K, photos.width, photos.height, R, -R @ c))
    return cameras


@dataclass
class RenderedView:
    """One rendered photo and its per-pixel truth (H × W pixels).

    Attributes:
        rgb: (H, W, 3) uint8 image (supersampled).
        depth: (H, W) float32 z-depth of the pixel-centre ray, m (``inf`` where it sees sky).
        part: (H, W) int32 part index seen by the pixel-centre ray (-1: sky).
        object_id: (H, W) uint16 object id seen by the pixel-centre ray (65535: sky).
        normal: (H, W, 3) float32 unit surface normal facing the camera (0: sky).
    """

    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32]
    part: NDArray[np.int32]
    object_id: NDArray[np.uint16]
    normal: NDArray[np.float32]

    def points(self, camera: CameraView) -> NDArray[np.float64]:
        """(H, W, 3) lidar_local points seen by the pixel centres (``inf`` where sky)."""
        h, w = self.depth.shape
        dirs = _pixel_dirs(camera, np.arange(h, dtype=np.float64), np.arange(w, dtype=np.float64))
        return camera.centre_world + self.depth[..., None].astype(np.float64) * dirs


def _pixel_dirs(camera: CameraView, v: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray:
    """(len(v), len(u), 3) world ray directions with unit camera-z through pixels (v, u)."""
    K = camera.K
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    d_cam = np.empty((len(v), len(u), 3))
    d_cam[..., 0] = x[None, :]
    d_cam[..., 1] = y[:, None]
    d_cam[..., 2] = 1.0
    return d_cam @ camera.R_cam_world


def _facing(normal: NDArray[np.float32], dirs: NDArray[np.floating]) -> NDArray[np.float32]:
    flip = np.einsum("ij,ij->i", normal, dirs) > 0
    out = normal.copy()
    out[flip] *= -1.0
    return out


def _sky(dirs: NDArray[np.floating]) -> NDArray[np.float32]:
    up = dirs[:, 2] / np.linalg.norm(dirs, axis=1)
    a = np.clip(up, 0.0, 1.0).astype(np.float32)[:, None]
    return (1.0 - a) * _SKY_HORIZON + a * _SKY_ZENITH


def shade_points(
    world: SyntheticWorld,
    xyz: NDArray[np.floating],
    part: NDArray[np.integer],
    normal: NDArray[np.float32],
    shading: Shading,
) -> NDArray[np.float32]:
    """Colour (N, 3) float32 in [0, 1]: texture × Lambert at (N, 3) points with facing normals."""
    return world.texture.colour(xyz, part) * shading(normal)[:, None]


def _render_rgb(
    world: SyntheticWorld, caster: SceneCaster, camera: CameraView, ss: int, shading: Shading
) -> NDArray[np.uint8]:
    H, W = camera.height, camera.width
    rows = max(1, _BLOCK_RAYS // (W * ss * ss))
    u = (np.arange(W * ss) + 0.5) / ss - 0.5
    out = np.empty((H, W, 3), dtype=np.uint8)
    centre = camera.centre_world
    for i0 in range(0, H, rows):
        i1 = min(H, i0 + rows)
        v = (np.arange(i0 * ss, i1 * ss) + 0.5) / ss - 0.5
        # float32 is ample for shading rays a few metres long (µm-level positions)
        dirs = _pixel_dirs(camera, v, u).reshape(-1, 3).astype(np.float32)
        hits = caster.cast(centre, dirs)
        colour = np.empty((len(dirs), 3), dtype=np.float32)
        miss = ~hits.hit
        colour[miss] = _sky(dirs[miss])
        h = np.flatnonzero(hits.hit)
        xyz = centre.astype(np.float32) + hits.t[h][:, None] * dirs[h]
        normal = _facing(hits.normal[h], dirs[h])
        colour[h] = shade_points(world, xyz, hits.part[h], normal, shading)
        block = colour.reshape(i1 - i0, ss, W, ss, 3).mean(axis=(1, 3))
        out[i0:i1] = np.clip(np.round(block * 255.0), 0, 255).astype(np.uint8)
    return out


def render_view(
    world: SyntheticWorld,
    camera: CameraView,
    *,
    caster: SceneCaster | None = None,
    supersample: int | None = None,
) -> RenderedView:
    """Render one photo of the scene and its per-pixel truth.

    Args:
        world: the scene.
        camera: intrinsics and pose (lidar_local world frame).
        caster: what to render (default: every part; e.g. :meth:`SyntheticWorld.caster_without`
            renders the scene without an object).
        supersample: rays per pixel along each axis (default ``photos.supersample``).
    """
    caster = world.caster if caster is None else caster
    ss = world.spec.photos.supersample if supersample is None else supersample
    shading = Shading.from_spec(world.spec.photos)
    rgb = _render_rgb(world, caster, camera, ss, shading)
    H, W = camera.height, camera.width
    dirs = _pixel_dirs(camera, np.arange(H, dtype=np.float64), np.arange(W, dtype=np.float64))
    dirs = dirs.reshape(-1, 3)
    hits = caster.cast(camera.centre_world, dirs)
    part = hits.part
    object_id = np.full(len(part), SKY_OBJECT_ID, dtype=np.uint16)
    object_id[hits.hit] = world.part_object_id[part[hits.hit]]
    normal = np.zeros((len(part), 3), dtype=np.float32)
    normal[hits.hit] = _facing(hits.normal[hits.hit], dirs[hits.hit])
    return RenderedView(
        rgb=rgb,
        depth=hits.t.reshape(H, W),
        part=part.reshape(H, W),
        object_id=object_id.reshape(H, W),
        normal=normal.reshape(H, W, 3),
    )


def write_jpeg(path: str | Path, rgb: NDArray[np.uint8], quality: int = 95) -> Path:
    """Write an (H, W, 3) uint8 RGB image as JPEG, atomically; returns the path."""
    ok, buf = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError(f"OpenCV could not encode {path} as JPEG")
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.tobytes())
    return Path(path)


def write_png16(path: str | Path, image: NDArray[np.uint16]) -> Path:
    """Write an (H, W) uint16 image as 16-bit PNG, atomically; returns the path."""
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image, dtype=np.uint16))
    if not ok:
        raise RuntimeError(f"OpenCV could not encode {path} as PNG")
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.tobytes())
    return Path(path)


def depth_png(depth: NDArray[np.float32]) -> NDArray[np.uint16]:
    """(H, W) depth in m → uint16 millimetres (0 where no hit or beyond 65.534 m)."""
    mm = np.where(np.isfinite(depth), np.round(depth * 1000.0), 0.0)
    return np.where(mm < 65535, mm, 0).astype(np.uint16)
