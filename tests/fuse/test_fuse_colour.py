"""Colour onto geometry: occlusion test with an occluder, and true texture colours on a scene."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fusion.fuse import colour_from_nearest, colour_from_views
from fusion.types import CameraView


def _cam(cx: float, name: str) -> CameraView:
    K = np.array([[40.0, 0, 39.5], [0, 40.0, 29.5], [0, 0, 1]])
    return CameraView(name, K, 80, 60, np.eye(3), -np.array([cx, 0.0, 0.0]))


def _grid(x0: float, x1: float, z: float, step: float = 0.02) -> np.ndarray:
    xs, ys = np.meshgrid(np.arange(x0, x1, step), np.arange(-1.0, 1.0, step))
    return np.c_[xs.ravel(), ys.ravel(), np.full(xs.size, z)]


def test_occluded_points_are_not_coloured_from_a_view_that_cannot_see_them() -> None:
    wall = _grid(-3.0, 3.0, 4.0)  # a wall 4 m in front of the cameras
    occluder = _grid(-0.8, 0.0, 2.0)  # a board 2 m in front of camera A, left of its axis
    depth = np.vstack([wall, occluder])
    near = _cam(0.0, "A")  # nearest to the wall points below, but blocked on the left
    far = _cam(-2.5, "B")  # sees the wall behind the board from the side
    red = np.zeros((60, 80, 3), np.uint8)
    red[..., 0] = 255
    green = np.zeros((60, 80, 3), np.uint8)
    green[..., 1] = 255
    behind = (np.abs(wall[:, 0] + 0.4) < 0.15) & (np.abs(wall[:, 1]) < 0.2)
    open_part = (np.abs(wall[:, 0] - 0.6) < 0.15) & (np.abs(wall[:, 1]) < 0.2)
    query = wall[behind | open_part]
    is_behind = behind[behind | open_part]
    rgb, seen, used = colour_from_views(query, [near, far], [red, green], depth)
    assert seen.all()
    assert np.all(used[~is_behind] == 0) and np.all(rgb[~is_behind, 0] == 255)
    # behind the board: camera A is nearer but cannot see them; B colours them
    assert np.all(used[is_behind] == 1) and np.all(rgb[is_behind, 1] == 255)
    assert np.all(rgb[is_behind, 0] == 0)
    # without the occluder in the depth, A (nearest) would have been used
    _, _, used_no_occ = colour_from_views(query, [near, far], [red, green], wall)
    assert np.all(used_no_occ == 0)


def test_nearest_colour_transfer_respects_the_radius() -> None:
    ref = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    ref_rgb = np.array([[255, 0, 0], [0, 0, 255]], np.uint8)
    rgb, found = colour_from_nearest(
        np.array([[0.01, 0, 0], [0.99, 0, 0], [0.5, 0, 0]]),
        ref,
        ref_rgb,
        k=1,
        max_distance_m=0.05,
    )
    assert found.tolist() == [True, True, False]
    assert rgb[0].tolist() == [255, 0, 0] and rgb[1].tolist() == [0, 0, 255]


def colour_errors(scene_dir: Path) -> dict[str, float]:
    """Projection-colour the target object's LiDAR points of a scene (truth cameras and photos,
    occlusion against the whole LiDAR) and compare with (a) the true texture colour (the LAS
    colours of a scene scanned with `lidar.rgb`) and (b) texture × the photos' Lambert shading.
    Returns mean absolute errors in 8-bit levels and the share of points coloured."""
    from fusion.clip import load_cameras
    from fusion.io import read_cloud
    from fusion.synth import SceneSpec
    from fusion.synth.photos import Shading
    from fusion.synth.truth import load_truth
    from fusion.synth.world import build_world

    truth = load_truth(scene_dir)
    lidar = read_cloud(truth.file("lidar"))
    cams = load_cameras(truth.path)
    obj = np.flatnonzero(lidar.attributes["object_id"] == truth.data["target_object"]["id"])
    rgb, seen, _ = colour_from_views(lidar.xyz[obj], cams.views, cams.images, lidar.xyz)
    assert lidar.rgb is not None
    texture = lidar.rgb[obj].astype(float)
    # shading of each point: recast its LiDAR ray to get the surface normal
    world = build_world(SceneSpec.model_validate(truth.data["spec"]))
    local = lidar.xyz[obj] - truth.lidar_offset
    origins = np.array([s["position"] for s in truth.data["lidar"]["stations"]])
    station = lidar.attributes["scanner_id"][obj].astype(int)
    shade = np.empty(len(obj))
    for s in np.unique(station):
        m = station == s
        dirs = local[m] - origins[s]
        dirs /= np.linalg.norm(dirs, axis=1)[:, None]
        hits = world.caster.cast(origins[s], dirs.astype(np.float32))
        n = hits.normal.astype(np.float32)
        flip = np.einsum("ij,ij->i", n, dirs) > 0
        n[flip] *= -1
        shade[m] = Shading.from_spec(world.spec.photos)(n)
    shaded = np.clip(texture * shade[:, None], 0, 255)
    got = rgb[seen].astype(float)
    return {
        "coloured_share": float(seen.mean()),
        "mae_vs_texture": float(np.abs(got - texture[seen]).mean()),
        "mae_vs_shaded": float(np.abs(got - shaded[seen]).mean()),
    }


def test_projection_colours_match_the_shaded_texture(tiny_scene_dir: Path) -> None:
    e = colour_errors(tiny_scene_dir)
    assert e["coloured_share"] > 0.5
    assert e["mae_vs_shaded"] < 25.0
    assert e["mae_vs_shaded"] < e["mae_vs_texture"]
