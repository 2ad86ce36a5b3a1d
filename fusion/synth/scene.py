"""Generate a whole ground-truth scene into a folder: LiDAR, photos, photo cloud, truth.

Layout of ``out_dir``::

    lidar.laz            simulated scan (or lidar.las), absolute georeferenced coordinates
    photos/IMG_0000.jpg  rendered photos of the target object
    depth/IMG_0000.png   optional 16-bit depth maps (mm)
    masks/IMG_0000.png   optional 16-bit object-id masks
    photo_cloud.ply      photogrammetry-style cloud in an arbitrary similarity frame
    mesh_scene.ply       every mesh of the scene (lidar_local frame)
    mesh_target.ply      the target object's meshes (lidar_local frame)
    truth.json           seed, frames, T_lidar_photo, objects, cameras, statistics, file names

The demo scene (``SceneSpec()``: 2.5 M LiDAR points from 3 stations at 0.25°, 24 photos of
800×600 with 2×2 supersampling, 303 k photo-cloud points) is dominated by rendering: time grows
with ``photos.count × width × height × supersample²``.
"""

from __future__ import annotations

import logging
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d
from PIL import Image
from tqdm.auto import tqdm

from fusion.atomic import atomic_path, write_json_atomic
from fusion.synth.lidar import write_lidar
from fusion.synth.photo_cloud import PhotoCloudSampler
from fusion.synth.photos import (
    camera_poses,
    depth_png,
    render_view,
    write_jpeg,
    write_png16,
)
from fusion.synth.spec import SceneSpec
from fusion.synth.truth import build_truth
from fusion.synth.world import SyntheticWorld, build_world

log = logging.getLogger(__name__)

_IMAGE_NAME = re.compile(r"^IMG_\d{4}\.(jpg|png)$")


@dataclass(frozen=True)
class SceneOutputs:
    """What :func:`generate_scene` wrote.

    Attributes:
        out_dir: the scene folder.
        lidar: the LAS/LAZ scan.
        photos_dir: folder of the JPEG photos.
        video: the photos as a video with blurred in-between frames (``photos.avi``).
        photo_cloud: the photogrammetry-style PLY.
        mesh: all scene meshes as one PLY (lidar_local frame).
        target_mesh: the target object's meshes as PLY (lidar_local frame).
        truth_path: truth.json.
        images: the photos, in camera order.
        truth: the content of truth.json.
        timings_s: wall time per step, seconds (not part of the truth: it varies run to run).
    """

    out_dir: Path
    lidar: Path
    photos_dir: Path
    video: Path
    photo_cloud: Path
    mesh: Path
    target_mesh: Path
    truth_path: Path
    images: list[Path]
    truth: dict[str, Any]
    timings_s: dict[str, float] = field(default_factory=dict)


def _write_mesh(path: Path, mesh: o3d.geometry.TriangleMesh) -> None:
    with atomic_path(path) as tmp:
        if not o3d.io.write_triangle_mesh(tmp, mesh, write_ascii=False):
            raise OSError(f"Open3D could not write {path}")


def _remove_stale(folder: Path, keep: set[str]) -> None:
    """Delete images of an earlier run (``IMG_dddd.*``) that this run did not write."""
    if not folder.is_dir():
        return
    for p in folder.iterdir():
        if _IMAGE_NAME.match(p.name) and p.name not in keep:
            p.unlink()


def _render_photos(
    world: SyntheticWorld, out: Path, progress: bool
) -> tuple[list[Path], PhotoCloudSampler, list[Any]]:
    photos = world.spec.photos
    cameras = camera_poses(world)
    sampler = PhotoCloudSampler(world, len(cameras))
    photos_dir = out / "photos"
    images = []
    for i, cam in enumerate(
        tqdm(cameras, desc="photos", unit="img", disable=not progress, leave=False)
    ):
        view = render_view(world, cam)
        images.append(write_jpeg(photos_dir / cam.name, view.rgb, photos.jpeg_quality))
        stem = Path(cam.name).stem
        if photos.depth_maps:
            write_png16(out / "depth" / f"{stem}.png", depth_png(view.depth))
        if photos.object_masks:
            write_png16(out / "masks" / f"{stem}.png", view.object_id)
        sampler.add(i, cam, view)
    names = {c.name for c in cameras}
    _remove_stale(photos_dir, names)
    pngs = {f"{Path(n).stem}.png" for n in names}
    _remove_stale(out / "depth", pngs if photos.depth_maps else set())
    _remove_stale(out / "masks", pngs if photos.object_masks else set())
    return images, sampler, cameras


def write_video(images: list[Path], path: Path, frames_per_photo: int) -> Path:
    """An MJPG video of the photos (10 fps): each photo sharp once, then increasingly blurred.

    Written to a temporary name and renamed when complete.
    """
    import cv2

    frames = [np.asarray(Image.open(p).convert("RGB"))[:, :, ::-1] for p in images]
    h, w = frames[0].shape[:2]
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fourcc = cv2.VideoWriter.fourcc(*"MJPG")
    writer = cv2.VideoWriter(str(tmp), fourcc, 10.0, (w, h))
    try:
        for frame in frames:
            bgr = np.ascontiguousarray(frame)
            writer.write(bgr)
            for j in range(1, frames_per_photo):
                writer.write(cv2.GaussianBlur(bgr, (0, 0), 1.5 * j))
    finally:
        writer.release()
    tmp.replace(path)
    return path


def generate_scene(spec: SceneSpec, out_dir: str | Path, *, progress: bool = True) -> SceneOutputs:
    """Build the scene of ``spec`` and write its LiDAR scan, photos, photo cloud and truth.

    Deterministic: the same spec (seed included) gives identical files (timings aside).
    Rendering the photos dominates the time (see the module docstring).

    Args:
        spec: the scene spec (``SceneSpec.model_validate(dict_from_yaml)``).
        out_dir: output folder (created; files of an earlier run are replaced).
        progress: show progress bars.

    Returns:
        The paths written and the truth dict (also in ``out_dir/truth.json``).
    """
    from fusion.io import write_cloud

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    world = build_world(spec)
    timings["world"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    lidar_path = out / f"lidar.{spec.lidar.format}"
    stats = write_lidar(world, lidar_path, progress=progress)
    timings["lidar"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    images, sampler, cameras = _render_photos(world, out, progress)
    video_path = write_video(images, out / "photos.avi", spec.photos.video_frames_per_photo)
    timings["photos"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    cloud, cloud_truth = sampler.build()
    photo_cloud_path = out / "photo_cloud.ply"
    write_cloud(photo_cloud_path, cloud)
    mesh_path, target_mesh_path = out / "mesh_scene.ply", out / "mesh_target.ply"
    _write_mesh(mesh_path, world.geometry.to_open3d())
    _write_mesh(target_mesh_path, world.geometry.to_open3d([world.target.object_id]))
    timings["photo_cloud"] = time.perf_counter() - t0

    files: dict[str, Any] = {
        "lidar": lidar_path.name,
        "photos_dir": "photos",
        "video": video_path.name,
        "images": [f"photos/{c.name}" for c in cameras],
        "photo_cloud": photo_cloud_path.name,
        "mesh": mesh_path.name,
        "target_mesh": target_mesh_path.name,
    }
    if spec.photos.depth_maps:
        files["depth"] = [f"depth/{Path(c.name).stem}.png" for c in cameras]
    if spec.photos.object_masks:
        files["masks"] = [f"masks/{Path(c.name).stem}.png" for c in cameras]
    truth = build_truth(world, stats, cameras, cloud_truth, files)
    truth_path = write_json_atomic(out / "truth.json", truth)
    log.info(
        "scene written to %s in %.1f s (%s)",
        out,
        sum(timings.values()),
        ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()),
    )
    return SceneOutputs(
        out_dir=out,
        lidar=lidar_path,
        photos_dir=out / "photos",
        video=video_path,
        photo_cloud=photo_cloud_path,
        mesh=mesh_path,
        target_mesh=target_mesh_path,
        truth_path=truth_path,
        images=images,
        truth=truth,
        timings_s=timings,
    )
