"""Interior partitions: real geometry in the scan, the photos, the mesh file and the truth;
doors let rays through; validation names the field; no partitions leaves a scene as it was."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d
import pytest
from pydantic import ValidationError
from synth_helpers import local, scan

from fusion.config import load_yaml
from fusion.synth import (
    SceneOutputs,
    SceneSpec,
    SyntheticWorld,
    build_world,
    generate_scene,
    render_view,
)
from fusion.synth.meshes import CLASS_BUILDING
from fusion.synth.photos import intrinsics, look_at
from fusion.types import CameraView, Cloud

DOOR = {"centre": 0.5, "width": 1.0, "sill": 0.0, "height": 2.0}
"""The door of the test partition (centre along y, building frame)."""
WEST_STATION = (-2.0, -0.3, 1.4)
"""A station in the west room, facing the partition and its door."""


def _two_rooms(**partition: Any) -> dict[str, Any]:
    """An 8 × 5 m building split at x = 1 by a partition (defaults: 0.12 m thick, ``DOOR``), no
    outer openings (so only a door can let rays into the east room), one statue in the west
    room and one station there; no noise, so points lie on the surfaces."""
    part = {"axis": "y", "offset": 1.0, "thickness": 0.12, "openings": [DOOR], **partition}
    return {
        "seed": 3,
        "building": {
            "length": 8.0,
            "width": 5.0,
            "height": 2.6,
            "yaw_deg": 31.0,
            "ground_margin": 1.0,
            "openings": [],
            "partitions": [part],
        },
        "objects": [
            {"name": "statue", "type": "statue", "size": [0.5, 0.4, 1.2], "position": [-2.5, 1.0]}
        ],
        "lidar": {
            "format": "las",
            "angular_resolution_deg": 0.8,
            "stations": [{"position": list(WEST_STATION)}],
            "range_noise_sigma": 0.0,
            "dropout": 0.0,
            "chunk_rays": 50_000,
        },
        "photos": {
            "count": 2,
            "width": 64,
            "height": 48,
            "ring_heights": [1.2],
            "distance": 1.2,
            "supersample": 1,
        },
        "photo_cloud": {"points": 2_000},
    }


def _building_frame(cloud: Cloud, world: SyntheticWorld) -> np.ndarray:
    """(N, 3) points of ``cloud`` in the building frame."""
    return local(cloud, world) @ world.geometry.R_local_building


@pytest.fixture(scope="module")
def door_world() -> SyntheticWorld:
    return build_world(SceneSpec.model_validate(_two_rooms()))


@pytest.fixture(scope="module")
def door_scan(door_world: SyntheticWorld) -> Cloud:
    return scan(door_world)


def test_partition_appears_in_the_scan(door_world: SyntheticWorld, door_scan: Cloud) -> None:
    truth = door_world.geometry.partitions[0]
    xyz = local(door_scan, door_world)
    west_face = xyz @ truth.normal - truth.offsets[0]  # the face the station sees
    on_face = np.abs(west_face) < 1e-3
    on_face &= door_scan.attributes["classification"] == CLASS_BUILDING
    on_face &= (xyz[:, 2] > 0.05) & (xyz[:, 2] < 2.55)
    assert on_face.sum() > 2000
    pts = xyz[on_face]
    n = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)[2][-1]
    assert abs(abs(float(n @ truth.normal)) - 1.0) < 1e-6
    # the truth's normal is the building's +x turned by the yaw
    assert truth.azimuth_deg == pytest.approx(31.0)
    # no wall where the door is
    b = _building_frame(door_scan, door_world)
    f = b[on_face]
    in_door = (np.abs(f[:, 1] - DOOR["centre"]) < DOOR["width"] / 2 - 0.02) & (f[:, 2] < 1.95)
    assert not np.any(in_door)
    # above the floor, what lies between the two faces is the door's jambs and lintel
    inside = (b[:, 0] > 0.94 + 1e-3) & (b[:, 0] < 1.06 - 1e-3) & (b[:, 2] > 1e-3)
    assert inside.sum() > 20
    jamb = np.minimum(np.abs(b[:, 1] - 0.0), np.abs(b[:, 1] - 1.0)) < 1e-3
    lintel = np.abs(b[:, 2] - 2.0) < 1e-3
    assert np.all((jamb | lintel)[inside])


def test_a_door_lets_rays_into_the_next_room(door_world: SyntheticWorld, door_scan: Cloud) -> None:
    b = _building_frame(door_scan, door_world)
    beyond = b[b[:, 0] > 1.0 + 0.06 + 0.01]  # past the partition's east face
    assert len(beyond) > 500
    assert beyond[:, 0].max() > 3.9  # the east room's far wall (x = 4) is hit
    # every such ray passes through the door: where it crosses the partition's mid-plane
    o = np.asarray(WEST_STATION)
    s = (1.0 - o[0]) / (beyond[:, 0] - o[0])
    cross = o + s[:, None] * (beyond - o)
    assert np.all(np.abs(cross[:, 1] - DOOR["centre"]) <= DOOR["width"] / 2 + 1e-3)
    assert np.all(cross[:, 2] <= DOOR["sill"] + DOOR["height"] + 1e-3)


def test_without_a_door_the_next_room_is_hidden() -> None:
    world = build_world(SceneSpec.model_validate(_two_rooms(openings=[])))
    b = _building_frame(scan(world), world)
    assert not np.any(b[:, 0] > 1.0 + 0.06 + 0.01)


def test_photos_see_the_partition(door_world: SyntheticWorld) -> None:
    names = [p.name for p in door_world.geometry.parts]
    R_lb = door_world.geometry.R_local_building
    centre = R_lb @ np.asarray(WEST_STATION)
    target = R_lb @ np.array([1.0, -1.5, 1.2])  # a solid part of the partition
    K = intrinsics(64, 48, 60.0)
    R = look_at(centre, target)
    cam = CameraView("IMG_0000.jpg", K, 64, 48, R, -R @ centre)
    view = render_view(door_world, cam, supersample=1)
    assert names[int(view.part[24, 32])] == "partition_0"
    # the centre ray meets the west face (x = 0.94) short of the mid-plane it was aimed at
    to_face = float(np.linalg.norm(target - centre)) * (0.94 + 2.0) / (1.0 + 2.0)
    assert float(view.depth[24, 32]) == pytest.approx(to_face, abs=0.05)


def test_truth_and_mesh_file_list_the_partition(tmp_path: Path) -> None:
    out = generate_scene(SceneSpec.model_validate(_two_rooms()), tmp_path, progress=False)
    (entry,) = out.truth["building"]["partitions"]
    assert entry["axis"] == "y"
    assert entry["span"] == [-2.5, 2.5]
    assert entry["offsets"] == pytest.approx([0.94, 1.06])
    assert entry["openings"] == [DOOR]
    assert out.truth["spec"]["building"]["partitions"][0]["offset"] == 1.0
    mesh = o3d.io.read_triangle_mesh(str(out.mesh))
    R_lb = np.asarray(out.truth["building"]["R_local_building"])
    v = np.asarray(mesh.vertices) @ R_lb
    for face in (0.94, 1.06):  # 4 corners on each face of each of the 3 solid pieces
        assert np.sum(np.abs(v[:, 0] - face) < 1e-5) == 12


def test_no_partitions_leaves_the_scene_as_it_was(
    scene: SceneOutputs, world: SyntheticWorld, noisy_scan: Cloud
) -> None:
    assert "partitions" not in scene.truth["building"]
    assert "partitions" not in scene.truth["spec"]["building"]
    assert "partitions" not in SceneSpec().model_dump(mode="json")["building"]
    assert not any(p.name.startswith("partition") for p in world.geometry.parts)
    # the small scene's scan as generated before partitions existed (commit 6db4983)
    ids, counts = np.unique(noisy_scan.attributes["object_id"], return_counts=True)
    assert len(noisy_scan) == 161_879
    assert dict(zip(ids.tolist(), counts.tolist())) == {0: 160_373, 1: 404, 2: 1_102}


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (_two_rooms(offset=4.1), r"partitions\[0\]\.offset 4\.1 m puts the partition outside"),
        (_two_rooms(axis="x", offset=-2.6), r"partitions\[0\]\.offset -2\.6 m puts the partition"),
        (_two_rooms(start=-3.0), r"partitions\[0\] \(axis y\) reaches beyond the building"),
        (_two_rooms(start=1.0, end=0.0), r"partitions\[0\]: end must exceed start"),
        (
            _two_rooms(openings=[DOOR, {**DOOR, "centre": -0.3}]),
            r"partitions\[0\]\.openings\[1\] and partitions\[0\]\.openings\[0\] overlap",
        ),
        (
            _two_rooms(openings=[{**DOOR, "centre": 2.2}]),
            r"openings\[0\] reaches beyond the partit",
        ),
        (_two_rooms(openings=[{**DOOR, "sill": 1.0}]), r"openings\[0\] reaches above the ceiling"),
    ],
)
def test_bad_partitions_are_rejected(data: dict[str, Any], message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        SceneSpec.model_validate(data)


def test_partitions_must_agree_with_the_rest_of_the_scene() -> None:
    data = _two_rooms()
    data["lidar"]["stations"] = [{"position": [1.0, -1.5, 1.4]}]
    with pytest.raises(ValidationError, match=r"inside building\.partitions\[0\]"):
        SceneSpec.model_validate(data)
    data["lidar"]["stations"] = [{"position": [1.0, 0.5, 1.4]}]  # in the doorway: fine
    SceneSpec.model_validate(data)

    data = _two_rooms()
    data["objects"][0]["position"] = [1.2, -1.5]
    with pytest.raises(ValidationError, match=r"objects\[0\] \('statue'\) .* overlaps building"):
        SceneSpec.model_validate(data)

    data = _two_rooms()
    data["building"]["partitions"].append({"axis": "x", "offset": 0.5, "end": 1.0})
    with pytest.raises(ValidationError, match=r"partitions\[0\]\.openings\[0\] is blocked"):
        SceneSpec.model_validate(data)

    data = _two_rooms()
    data["building"]["openings"] = [{"wall": "south", "centre": 1.0, "width": 1.0}]
    with pytest.raises(ValidationError, match=r"partitions\[0\] meets the south wall inside"):
        SceneSpec.model_validate(data)


HARD = Path(__file__).resolve().parents[2] / "configs" / "examples" / "building_hard.yaml"


def test_the_hard_scene_is_a_building_whose_target_is_a_tiny_share() -> None:
    spec = SceneSpec.model_validate(load_yaml(HARD)["stages"]["scene"]["scene"])
    world = build_world(spec)
    assert len(world.geometry.partitions) == 7
    assert len(spec.lidar.stations) == 9
    # a coarse (1°) scan has about the full scan's shares; the target stays under 0.2 %
    cloud = scan(world, resolution_deg=1.0)
    target = int(np.sum(cloud.attributes["object_id"] == world.target.object_id))
    assert 100 < target < 0.002 * len(cloud)
