"""SfM on rendered photos with known cameras and surfaces: registration and accuracy."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fusion.io import read_cloud
from fusion.io.colmap import read_colmap_cameras
from fusion.sfm import SfmResult, load_cameras
from fusion.sfm.evaluate import centre_errors, distance_to_mesh
from fusion.synth import load_truth


def test_every_photo_registers_and_junk_is_skipped(sfm_result: SfmResult) -> None:
    s = sfm_result.summary
    assert s["images_given"] == 16  # notes.txt and broken.jpg were skipped
    assert s["images_registered"] >= 0.95 * s["images_given"]
    assert s["points"] > 500
    assert 0 < s["mean_reprojection_error_px"] < 1.0
    assert s["mean_track_length"] > 2.5
    assert s["matching"] == "exhaustive" and s["shared_camera"] is True
    assert set(s["timings_s"]) >= {"extraction", "matching", "mapping", "refinement", "export"}
    on_disk = json.loads(sfm_result.summary_path.read_text())
    assert on_disk["images_registered"] == s["images_registered"]


def test_camera_centres_match_the_truth(sfm_result: SfmResult, scene_dir: Path) -> None:
    truth = load_truth(scene_dir).cameras
    ce = centre_errors(load_cameras(sfm_result.cameras), truth)
    assert len(ce.names) == 16
    assert ce.median_relative <= 0.001, ce.median_relative  # ≤ 0.1 % of the camera extent


def test_cloud_lies_on_the_true_surfaces(sfm_result: SfmResult, scene_dir: Path) -> None:
    truth = load_truth(scene_dir)
    ce = centre_errors(load_cameras(sfm_result.cameras), truth.cameras)
    cloud = read_cloud(sfm_result.photo_cloud)
    assert cloud.rgb is not None
    assert set(cloud.attributes) >= {"track_length", "reprojection_error"}
    assert (cloud.attributes["track_length"] >= 2).all()
    d = distance_to_mesh(ce.T_true_sfm.apply(cloud.xyz), scene_dir / "mesh_scene.ply")
    target = truth.data["target_object"]["name"]
    obj = next(o for o in truth.data["objects"] if o["name"] == target)
    size = max(obj["size"].values())
    assert np.median(d) <= 0.01 * size, (np.median(d), size)


def test_cameras_json_matches_the_colmap_model(sfm_result: SfmResult) -> None:
    views = load_cameras(sfm_result.cameras)
    colmap = {v.name: v for v in read_colmap_cameras(sfm_result.model_dir)}
    assert {v.name for v in views} == set(colmap)
    for v in views:
        c = colmap[v.name]
        np.testing.assert_allclose(v.K[:2, 2], c.K[:2, 2] - 0.5)  # pixel-centre convention
        np.testing.assert_allclose(v.centre_world, c.centre_world)
    data = json.loads(sfm_result.cameras.read_text())
    assert {"name", "K", "R_cam_world", "t_cam_world", "centre_world", "model"} <= set(
        data["cameras"][0]
    )


def test_no_temporary_folders_are_left(sfm_result: SfmResult) -> None:
    siblings = [p.name for p in sfm_result.out_dir.parent.iterdir()]
    assert siblings == ["sfm"]
    assert not (sfm_result.out_dir / ".work").exists()
