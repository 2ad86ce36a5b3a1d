"""Clippers on exact geometry, degenerate inputs, chunked files and the synthetic scene."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fusion.clip import (
    ClipInputs,
    build_region,
    clip_file,
    known_names,
    load_cameras,
    load_transform,
    remove_outliers,
)
from fusion.errors import ConfigError, InputError
from fusion.io import read_cloud, write_cloud
from fusion.types import CameraView, Cloud


def _cube(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 3))


def test_registry_lists_the_three_methods_and_rejects_unknown() -> None:
    assert known_names() == ["camera_hull", "camera_plane", "convex_hull"]
    with pytest.raises(ConfigError, match="known types: camera_hull, camera_plane, convex_hull"):
        build_region({"type": "convex_hul"}, ClipInputs(reference=_cube(10)))


def test_convex_hull_margin_and_outliers() -> None:
    ref = _cube(4000)
    ref = np.vstack([ref, [[9.0, 9.0, 9.0]]])  # one far outlier would inflate the hull
    region = build_region({"type": "convex_hull", "margin_m": 0.1}, ClipInputs(reference=ref))
    probe = np.array([[0, 0, 0], [1.05, 0, 0], [1.2, 0, 0], [4.0, 4.0, 4.0], [0, 0, -1.08]])
    assert region.contains(probe).tolist() == [True, True, False, False, True]
    assert region.describe()["reference_outliers_removed"] >= 1


def test_remove_outliers_drops_sparse_points() -> None:
    dense = _cube(2000) * 0.2
    far = np.random.default_rng(1).uniform(-5, 5, (20, 3))
    keep = remove_outliers(np.vstack([dense, far]), 8, 3.0)
    assert keep[:2000].mean() > 0.97
    assert keep[2000:].mean() < 0.2


@pytest.mark.parametrize(
    "points, shape",
    [
        (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), "at least 4"),
        (np.c_[np.linspace(0, 1, 50), np.linspace(0, 2, 50), np.zeros(50)], "collinear"),
        (np.c_[np.random.default_rng(2).uniform(size=(50, 2)), np.zeros(50)], "coplanar"),
    ],
)
def test_degenerate_hull_is_a_clear_error(points: np.ndarray, shape: str) -> None:
    with pytest.raises(InputError, match=f"degenerate hull.*{shape}|{shape}.*"):
        build_region(
            {"type": "convex_hull", "outlier_k": 0},
            ClipInputs(reference=points, reference_name="ref.ply"),
        )


def _camera(centre: np.ndarray, target: np.ndarray, name: str) -> CameraView:
    z = target - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    K = np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]])
    return CameraView(name, K, 64, 48, R, -R @ centre)


def _ring(n: int, radius: float = 2.0, height: float = 1.0) -> list[CameraView]:
    out = []
    for i in range(n):
        a = 2 * np.pi * i / n
        c = np.array([radius * np.cos(a), radius * np.sin(a), height])
        out.append(_camera(c, np.zeros(3), f"IMG_{i:04d}.jpg"))
    return out


def test_camera_hull_prism() -> None:
    cams = _ring(8)
    region = build_region(
        {"type": "camera_hull", "margin_m": 0.5, "floor_z_m": -0.1, "ceiling_z_m": 2.0},
        ClipInputs(cameras=cams),
    )
    probe = np.array([[0, 0, 0], [2.3, 0, 0.5], [2.8, 0, 0.5], [0, 0, -0.5], [0, 0, 2.5]])
    assert region.contains(probe).tolist() == [True, True, False, False, False]


def test_camera_hull_collinear_cameras_is_an_error() -> None:
    cams = [_camera(np.array([x, 0.0, 1.0]), np.array([x, 3.0, 0.0]), "a") for x in (0, 1, 2)]
    with pytest.raises(InputError, match="cams.json.*degenerate hull.*collinear"):
        build_region({"type": "camera_hull"}, ClipInputs(cameras=cams, cameras_name="cams.json"))


def test_camera_plane_frustum() -> None:
    cam = _camera(np.array([0.0, -3.0, 0.0]), np.zeros(3), "a")
    region = build_region({"type": "camera_plane"}, ClipInputs(cameras=[cam]))
    probe = np.array([[0, 0, 0], [0, -4, 0], [5, 0, 0], [0.5, 0, 0.3]])
    assert region.contains(probe).tolist() == [True, False, False, True]


def test_clip_file_chunked_equals_whole(tmp_path: Path) -> None:
    xyz = _cube(30_000, seed=4) * 2 + 100.0
    src = tmp_path / "in.las"
    write_cloud(src, Cloud(xyz=xyz, attributes={"intensity": np.arange(30_000, dtype=np.uint16)}))
    region = build_region(
        {"type": "convex_hull", "margin_m": 0.0, "outlier_k": 0},
        ClipInputs(reference=_cube(500, seed=5) + 100.0),
    )
    out = tmp_path / "out.las"
    counts = clip_file(src, out, region, chunk_points=7_000)
    got = read_cloud(out)
    expected = region.contains(read_cloud(src).xyz)
    assert counts.kept == int(expected.sum()) == len(got)
    assert counts.removed == 30_000 - counts.kept
    np.testing.assert_array_equal(
        got.attributes["intensity"], np.flatnonzero(expected).astype(np.uint16)
    )


def test_clip_with_no_point_inside_writes_nothing(tmp_path: Path) -> None:
    src = tmp_path / "in.las"
    write_cloud(src, Cloud(xyz=_cube(1000) + 50.0))
    region = build_region({"type": "convex_hull", "outlier_k": 0}, ClipInputs(reference=_cube(100)))
    with pytest.raises(InputError, match="in.las.*no point"):
        clip_file(src, tmp_path / "out.las", region)
    assert not list(tmp_path.glob("*out*"))


def clip_scores(scene_dir: Path, method: dict) -> tuple[float, float]:
    """(share of object points kept, share of backdrop points removed) of a method on a scene;
    backdrop = every LiDAR point whose object_id is not the target's."""
    from fusion.synth.truth import load_truth

    truth = load_truth(scene_dir)
    lidar = read_cloud(truth.file("lidar"))
    photo = read_cloud(truth.file("photo_cloud")).transformed(load_transform(truth.path))
    cams = load_cameras(truth.path)
    obj = lidar.attributes["object_id"] == truth.data["target_object"]["id"]
    region = build_region(method, ClipInputs(reference=photo.xyz, cameras=cams.views))
    inside = region.contains(lidar.xyz)
    return float(inside[obj].mean()), float((~inside[~obj]).mean())


def test_convex_hull_on_the_tiny_scene(tiny_scene_dir: Path) -> None:
    kept, removed = clip_scores(tiny_scene_dir, {"type": "convex_hull"})
    assert kept >= 0.98
    assert removed >= 0.8
    plane_kept, plane_removed = clip_scores(tiny_scene_dir, {"type": "camera_plane"})
    assert plane_kept >= 0.98
    assert plane_removed < removed  # the baseline keeps much more of the room


@pytest.mark.parametrize("margin", [0.0, 0.01, 0.1])
def test_convex_hull_is_exact_and_grows_monotonically(margin: float) -> None:
    # A noisy sphere-ish reference with UTM-like coordinates: every probe must be classified
    # exactly as the distance to the hull's facets says, and a grown hull contains the hull.
    rng = np.random.default_rng(7)
    d = rng.normal(size=(400, 3))
    centre = np.array([500_000.0, 5_400_000.0, 100.0])
    ref = centre + d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.9, 1.0, (400, 1))
    probe = centre + rng.uniform(-1.2, 1.2, (30_000, 3))
    cfg = {"type": "convex_hull", "outlier_k": 0}
    region = build_region({**cfg, "margin_m": margin}, ClipInputs(reference=ref))
    base = build_region({**cfg, "margin_m": 0.0}, ClipInputs(reference=ref))
    from scipy.spatial import ConvexHull

    eq = ConvexHull(ref - centre).equations
    dist = np.max((probe - centre) @ eq[:, :3].T + eq[:, 3], axis=1)
    got = region.contains(probe)
    clear = np.abs(dist - margin) > 1e-7  # not on the boundary itself
    np.testing.assert_array_equal(got[clear], (dist <= margin)[clear])
    assert np.all(got[base.contains(probe)])


@pytest.mark.slow
def test_convex_hull_meets_the_clip_targets_on_the_example_scene(tmp_path: Path) -> None:
    """Issue 7's targets (≥ 98 % of the object kept, ≥ 90 % of the backdrop removed) with the
    default margin, on the scene of configs/examples/clip_fuse.yaml (about 10 s)."""
    import yaml

    from fusion.synth import SceneSpec, generate_scene

    cfg = yaml.safe_load(
        (Path(__file__).resolve().parents[2] / "configs/examples/clip_fuse.yaml").read_text()
    )
    spec = {"seed": cfg["seed"], **cfg["stages"]["scene"]["scene"]}
    generate_scene(SceneSpec.model_validate(spec), tmp_path, progress=False)
    kept, removed = clip_scores(tmp_path, {"type": "convex_hull"})
    assert kept >= 0.98
    assert removed >= 0.90
    # A grown hull keeps at least as much: point location in a Delaunay triangulation of the
    # grown hull's vertices once lost points here (91.1 % removed at 0 m, 91.4 % at 0.01 m).
    kept_grown, removed_grown = clip_scores(tmp_path, {"type": "convex_hull", "margin_m": 0.01})
    assert kept_grown >= kept
    assert removed_grown <= removed
    plane_kept, plane_removed = clip_scores(tmp_path, {"type": "camera_plane"})
    assert plane_kept >= 0.98
    assert plane_removed < 0.5 < removed
