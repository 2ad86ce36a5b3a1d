"""generate_scene: the files, the truth, the LAS file's georeferencing, determinism."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from synth_helpers import small_spec

from fusion.io.las import las_info, read_las
from fusion.synth import SceneOutputs, SceneSpec, SyntheticWorld, generate_scene, load_truth
from fusion.types import CameraView, Cloud, Sim3


def test_files_are_written(scene: SceneOutputs) -> None:
    for p in (scene.lidar, scene.photo_cloud, scene.mesh, scene.target_mesh, scene.truth_path):
        assert p.is_file() and p.stat().st_size > 0, p
    assert scene.lidar.suffix == ".las"
    assert len(scene.images) == 12
    assert sorted(p.name for p in scene.photos_dir.iterdir()) == [p.name for p in scene.images]
    assert not list(scene.out_dir.glob(".*tmp*"))  # no temporary files left behind


def test_truth_content(scene: SceneOutputs, world: SyntheticWorld) -> None:
    truth = load_truth(scene.out_dir)
    d = truth.data
    assert d["frame"] == "lidar_local"
    assert d["lidar_offset"] == [500000.0, 5400000.0, 100.0]
    assert d["building_yaw_deg"] == 31.0 and d["building_yaw_deg_mod90"] == 31.0
    assert d["target_object"] == {"name": "statue", "id": 2}
    assert truth.target["size"] == pytest.approx({"length": 0.6, "width": 0.5, "height": 1.4})
    assert [o["id"] for o in d["objects"]] == [1, 2]
    assert len(truth.cameras) == 12 and all(isinstance(c, CameraView) for c in truth.cameras)
    assert [p.name for p in truth.images] == [p.name for p in scene.images]
    assert truth.file("lidar") == scene.lidar
    assert isinstance(truth.T_lidar_photo, Sim3)
    assert d["lidar"]["points"] == las_info(scene.lidar).point_count
    assert sum(s["points"] for s in d["lidar"]["stations"]) == d["lidar"]["points"]
    assert SceneSpec.model_validate(d["spec"]) == world.spec
    assert json.loads(scene.truth_path.read_text()) == scene.truth


def test_las_file_is_georeferenced(scene: SceneOutputs, noisy_scan: Cloud) -> None:
    info = las_info(scene.lidar)
    assert np.allclose(info.offset, [500000.0, 5400000.0, 100.0])
    assert np.allclose(info.scale, 0.001)
    assert info.crs_wkt is not None and "UTM zone 32N" in info.crs_wkt
    assert {"object_id", "scanner_id"} <= set(info.extra_dims)
    cloud = read_las(scene.lidar)
    assert len(cloud) == len(noisy_scan)
    assert np.abs(cloud.xyz - noisy_scan.xyz).max() <= 0.0005 + 1e-9  # 1 mm quantum
    for name in ("object_id", "scanner_id", "classification", "intensity"):
        assert np.array_equal(cloud.attributes[name], noisy_scan.attributes[name]), name


def _same_files(a: SceneOutputs, b: SceneOutputs) -> bool:
    names = ["lidar.las", "photo_cloud.ply", *(f"photos/{p.name}" for p in a.images)]
    return all((a.out_dir / n).read_bytes() == (b.out_dir / n).read_bytes() for n in names)


def test_same_seed_same_scene_other_seed_other_scene(scene: SceneOutputs, tmp_path: Path) -> None:
    again = generate_scene(small_spec(), tmp_path / "again", progress=False)
    assert again.truth == scene.truth
    assert _same_files(again, scene)
    other = generate_scene(small_spec(seed=8), tmp_path / "other", progress=False)
    assert other.truth["T_lidar_photo"] != scene.truth["T_lidar_photo"]
    assert other.truth["cameras"] != scene.truth["cameras"]
    assert not np.array_equal(read_las(other.lidar).xyz[:1000], read_las(scene.lidar).xyz[:1000])
    assert (other.out_dir / "photos/IMG_0000.jpg").read_bytes() != (
        scene.out_dir / "photos/IMG_0000.jpg"
    ).read_bytes()


def test_optional_outputs_and_stale_files(tmp_path: Path) -> None:
    spec = small_spec(
        photos={"count": 2, "width": 64, "height": 48, "depth_maps": True, "object_masks": True},
        photo_cloud={"points": 500},
        lidar={"angular_resolution_deg": 3.0, "format": "laz"},
    )
    (tmp_path / "photos").mkdir()
    (tmp_path / "photos" / "IMG_0007.jpg").write_bytes(b"old")
    out = generate_scene(spec, tmp_path, progress=False)
    assert out.lidar.name == "lidar.laz" and las_info(out.lidar).compressed
    assert not (tmp_path / "photos" / "IMG_0007.jpg").exists()
    depth = cv2.imread(str(tmp_path / "depth" / "IMG_0000.png"), cv2.IMREAD_UNCHANGED)
    mask = cv2.imread(str(tmp_path / "masks" / "IMG_0000.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth.shape == (48, 64) and 300 < np.median(depth) < 6000
    assert mask.dtype == np.uint16 and out.truth["target_object"]["id"] in set(mask.ravel())
    assert out.truth["files"]["depth"] == ["depth/IMG_0000.png", "depth/IMG_0001.png"]
