"""Rendered photos: camera poses, the object where its pose says, texture, overlap."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from synth_helpers import local, small_spec

from fusion.errors import ConfigError
from fusion.synth import SceneOutputs, SyntheticWorld, build_world, camera_poses, render_view
from fusion.synth.photos import RenderedView, look_at
from fusion.types import CameraView, Cloud


@pytest.fixture(scope="module")
def cameras(world: SyntheticWorld) -> list[CameraView]:
    return camera_poses(world)


@pytest.fixture(scope="module")
def views(world: SyntheticWorld, cameras: list[CameraView]) -> list[RenderedView]:
    return [render_view(world, c) for c in cameras]


def _visible(
    camera: CameraView, view: RenderedView, xyz: np.ndarray, tol: float = 0.01
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (M, 2) int (row, col) and the index (M,) of the points of ``xyz`` (N, 3) that the
    view sees: in the image and in front, at the rendered depth (within tol + 1 %)."""
    uv, z = camera.project(xyz)
    col, row = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    ok = (z > 0) & (col >= 0) & (col < camera.width) & (row >= 0) & (row < camera.height)
    idx = np.flatnonzero(ok)
    depth = view.depth[row[idx], col[idx]]
    seen = np.abs(depth - z[idx]) < tol + 0.01 * z[idx]
    idx = idx[seen]
    return np.stack([row[idx], col[idx]], axis=1), idx


def test_look_at_follows_the_colmap_convention() -> None:
    c = np.array([0.0, 0.0, 1.0])
    R = look_at(c, np.array([5.0, 0.0, 1.0]))
    assert np.allclose(R @ np.array([1.0, 0.0, 0.0]), [0, 0, 1])  # z forward
    assert np.allclose(R @ np.array([0.0, 0.0, 1.0]), [0, -1, 0])  # world up is image -y
    assert np.allclose(R @ np.array([0.0, -1.0, 0.0]), [1, 0, 0])  # x right
    assert np.isclose(np.linalg.det(R), 1.0)


def test_cameras_ring_the_target_inside_the_room(
    world: SyntheticWorld, cameras: list[CameraView]
) -> None:
    spec = world.spec
    assert len(cameras) == spec.photos.count
    assert [c.name for c in cameras] == [f"IMG_{i:04d}.jpg" for i in range(len(cameras))]
    target = world.target
    b = spec.building
    for cam in cameras:
        uv, z = cam.project(target.centre[None])
        assert z[0] > 0.5
        assert abs(uv[0, 0] - cam.K[0, 2]) < 0.15 * cam.width
        assert abs(uv[0, 1] - cam.K[1, 2]) < 0.15 * cam.height
        inb = world.geometry.R_local_building.T @ cam.centre_world
        assert abs(inb[0]) < b.length / 2 and abs(inb[1]) < b.width / 2
        assert 0 < inb[2] < b.height
        assert not target.contains(cam.centre_world[None], margin=0.2)[0]
    azimuths = [np.arctan2(*(c.centre_world - target.centre)[1::-1]) for c in cameras]
    assert np.ptp(np.unwrap(sorted(azimuths))) > np.radians(200)  # all around the object


def test_object_appears_where_its_pose_says(
    world: SyntheticWorld,
    clean_world: SyntheticWorld,
    clean_scan: Cloud,
    cameras: list[CameraView],
    views: list[RenderedView],
) -> None:
    target = world.target
    mine = clean_scan.attributes["object_id"] == target.object_id
    pts = local(clean_scan, clean_world)[mine]
    without = world.caster_without(target.object_id)
    for k in (0, len(cameras) - 1):
        cam, view = cameras[k], views[k]
        px, _ = _visible(cam, view, pts)
        assert len(px) > 200
        ids = view.object_id[px[:, 0], px[:, 1]]
        assert np.mean(ids == target.object_id) > 0.97
        empty = render_view(world, cam, caster=without)
        assert not np.any(empty.object_id == target.object_id)
        diff = np.abs(view.rgb.astype(int) - empty.rgb.astype(int)).sum(axis=2)
        assert np.mean(diff[px[:, 0], px[:, 1]] > 20) > 0.9
        # away from the object's silhouette the two renders are the same
        sil = (view.object_id == target.object_id).astype(np.uint8)
        far = cv2.dilate(sil, np.ones((5, 5), np.uint8)) == 0
        assert np.mean(diff[far] == 0) > 0.99
        assert 0.05 < sil.mean() < 0.8


def test_depth_and_points_agree_with_the_camera(
    cameras: list[CameraView], views: list[RenderedView], world: SyntheticWorld
) -> None:
    cam, view = cameras[1], views[1]
    xyz = view.points(cam).reshape(-1, 3)
    hit = view.part.reshape(-1) >= 0
    assert hit.mean() > 0.99  # the ceiling closes the room
    uv, z = cam.project(xyz[hit])
    rows, cols = np.divmod(np.flatnonzero(hit), cam.width)
    assert np.allclose(uv[:, 0], cols, atol=1e-3) and np.allclose(uv[:, 1], rows, atol=1e-3)
    assert np.allclose(z, view.depth.reshape(-1)[hit], rtol=1e-5)
    assert float(np.max(world.caster.distance(xyz[hit][::50]))) < 1e-3


def test_images_are_textured(scene: SceneOutputs) -> None:
    sift = cv2.SIFT_create()
    for path in scene.images:
        grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        assert grey is not None and grey.shape == (240, 320)
        assert cv2.Laplacian(grey, cv2.CV_64F).var() > 100
        assert len(sift.detect(grey, None)) > 150


def test_consecutive_views_overlap(
    world: SyntheticWorld, cameras: list[CameraView], views: list[RenderedView]
) -> None:
    heights = np.asarray(world.spec.photos.ring_heights)
    ring = [int(np.argmin(np.abs(heights - c.centre_world[2]))) for c in cameras]
    pairs = [(a, a + 1) for a in range(len(cameras) - 1) if ring[a] == ring[a + 1]]
    assert len(pairs) >= len(cameras) - len(heights)
    for a, b in pairs:
        xyz = views[a].points(cameras[a])[::4, ::4].reshape(-1, 3)
        xyz = xyz[np.isfinite(xyz).all(axis=1)]
        _, seen = _visible(cameras[b], views[b], xyz)
        assert len(seen) / len(xyz) > 0.3, f"views {a} and {b} share too little"


def test_a_ring_without_room_is_an_error() -> None:
    crowded = small_spec(
        objects=[
            {"name": "statue", "type": "statue", "size": [0.6, 0.5, 1.4], "position": [0, 0]},
            {"name": "wall", "type": "box", "size": [0.3, 4.0, 2.0], "position": [0.5, 0]},
        ]
    )
    with pytest.raises(ConfigError, match="no room for the camera ring"):
        camera_poses(build_world(crowded))


def test_a_long_object_in_a_narrow_hall_gets_its_ring_pulled_in_but_clear_of_it() -> None:
    # A 4 m plinth across a 5 m wide room: the ring wanted is far wider than the room, so the
    # cameras are pulled in by the walls, yet each stands outside the plinth's box.
    spec = small_spec(
        objects=[{"name": "plinth", "type": "box", "size": [4.0, 0.8, 0.8], "position": [0, 0]}],
        target_object="plinth",
    )
    world = build_world(spec)
    cameras = camera_poses(world)
    assert len(cameras) == spec.photos.count
    target = world.target
    for cam in cameras:
        offset = (cam.centre_world - target.centre) @ target.axes
        assert np.any(np.abs(offset[:2]) > 0.5 * target.size[:2] + 0.2)
