"""The photogrammetry-style cloud: on the surfaces within its noise, in the stated frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
from synth_helpers import small_spec

from fusion.io import read_cloud
from fusion.synth import SceneOutputs, SyntheticWorld, load_truth, random_similarity
from fusion.synth._raycast import SceneCaster
from fusion.synth.meshes import Part
from fusion.types import Cloud, Sim3


@pytest.fixture(scope="module")
def cloud(scene: SceneOutputs) -> Cloud:
    return read_cloud(scene.photo_cloud)


def test_truth_describes_the_cloud(
    scene: SceneOutputs, cloud: Cloud, world: SyntheticWorld
) -> None:
    pc = scene.truth["photo_cloud"]
    spec = world.spec.photo_cloud
    assert len(cloud) == pc["points"] + pc["outliers"]
    assert pc["points"] == spec.points
    assert pc["outliers"] == round(spec.outlier_fraction * spec.points) > 0
    assert int(cloud.attributes["outlier"].sum()) == pc["outliers"]
    assert math.isclose(pc["noise_sigma_m"], spec.noise * float(np.linalg.norm(world.target.size)))
    T = Sim3.from_dict(scene.truth["T_lidar_photo"])
    assert math.isclose(pc["noise_sigma_photo"], pc["noise_sigma_m"] / T.scale)
    lo, hi = spec.scale_range
    assert lo <= T.scale <= hi
    assert cloud.rgb is not None and cloud.rgb.std() > 20


def test_cloud_mapped_into_lidar_lies_on_the_surfaces(
    scene: SceneOutputs, cloud: Cloud, world: SyntheticWorld
) -> None:
    truth = load_truth(scene.truth_path)
    sigma = truth.data["photo_cloud"]["noise_sigma_m"]
    ok = cloud.attributes["outlier"] == 0
    xyz_local = truth.T_lidar_photo.apply(cloud.xyz[ok])
    d = world.caster.distance(xyz_local)
    assert np.mean(d < 3 * sigma) > 0.99
    assert float(np.median(d)) > 0.2 * sigma  # the noise is really there
    # the outliers are not on the surfaces
    d_out = world.caster.distance(truth.T_lidar_photo.apply(cloud.xyz[~ok]))
    assert np.mean(d_out > 3 * sigma) > 0.8


def test_scene_mapped_into_photo_frame_meets_the_cloud(
    scene: SceneOutputs, cloud: Cloud, world: SyntheticWorld
) -> None:
    truth = load_truth(scene.truth_path)
    T_photo_lidar = truth.T_lidar_photo.inverse()
    moved = [
        Part(
            p.name,
            p.material,
            p.object_id,
            p.classification,
            T_photo_lidar.apply(p.vertices),
            p.triangles,
        )
        for p in world.geometry.parts
    ]
    d = SceneCaster(moved).distance(cloud.xyz[cloud.attributes["outlier"] == 0])
    sigma_photo = truth.data["photo_cloud"]["noise_sigma_photo"]
    assert np.mean(d < 3 * sigma_photo) > 0.99


def test_cloud_covers_the_target_and_some_backdrop(
    scene: SceneOutputs, cloud: Cloud, world: SyntheticWorld
) -> None:
    ids = cloud.attributes["object_id"][cloud.attributes["outlier"] == 0]
    share = np.mean(ids == world.target.object_id)
    assert 0.15 < share < 0.9
    assert np.mean(ids == 0) > 0.1  # floor and walls around it
    T = Sim3.from_dict(scene.truth["T_lidar_photo"])
    xyz_local = T.apply(cloud.xyz)
    radius = scene.truth["photo_cloud"]["crop_radius_m"]
    centre = np.asarray(scene.truth["photo_cloud"]["crop_centre"])
    assert np.all(np.abs(xyz_local - centre) <= radius * 1.0001 + 5 * 0.01)


def test_the_photo_frame_is_a_random_similarity() -> None:
    transforms = [random_similarity(small_spec(seed=s)) for s in range(20)]
    scales = np.array([t.scale for t in transforms])
    assert np.all((scales >= 0.2) & (scales <= 5.0))
    assert scales.min() < 0.6 and scales.max() > 1.6  # log-uniform spread
    assert all(t.rotation_angle_deg() > 1.0 for t in transforms)
    assert random_similarity(small_spec(seed=3)).to_dict() == transforms[3].to_dict()
