"""Simulated LiDAR: geometry of walls/floor, object labels, chunking, determinism, density."""

from __future__ import annotations

import math

import numpy as np
from synth_helpers import local, scan, small_spec

from fusion.synth import (
    SyntheticWorld,
    build_world,
    iter_lidar_chunks,
    resolution_for_point_count,
    scan_resolution,
    with_point_count,
)
from fusion.synth.meshes import CLASS_BUILDING, CLASS_GROUND, CLASS_OBJECT
from fusion.types import Cloud


def _plane_normal(points: np.ndarray) -> np.ndarray:
    centred = points - points.mean(axis=0)
    return np.linalg.svd(centred, full_matrices=False)[2][-1]


def _yaw_error_deg(normal: np.ndarray, yaw_deg: float) -> float:
    """Angle between the normal's azimuth and ``yaw_deg`` modulo 90°, in (-45, 45]."""
    az = math.degrees(math.atan2(normal[1], normal[0]))
    return (az - yaw_deg + 45.0) % 90.0 - 45.0


def _wall_fits(world: SyntheticWorld, cloud: Cloud, band: float) -> list[tuple[float, float]]:
    """(yaw error °, |normal z|) of a plane fitted to each wall's interior points."""
    xyz = local(cloud, world)
    cls = cloud.attributes["classification"]
    height = world.spec.building.height
    fits = []
    for wall in world.geometry.walls:
        d = xyz @ wall.normal - wall.offset
        sel = (cls == CLASS_BUILDING) & (np.abs(d) < band)
        sel &= (xyz[:, 2] > 0.05) & (xyz[:, 2] < height - 0.05)
        assert sel.sum() > 1000, f"{wall.name}: only {sel.sum()} points"
        n = _plane_normal(xyz[sel])
        fits.append((_yaw_error_deg(n, world.spec.building.yaw_deg), abs(float(n[2]))))
    return fits


def test_walls_are_planes_at_the_building_yaw_without_noise(
    clean_world: SyntheticWorld, clean_scan: Cloud
) -> None:
    for err, nz in _wall_fits(clean_world, clean_scan, band=0.003):
        assert abs(err) < 0.02
        assert nz < math.sin(math.radians(0.02))


def test_walls_are_planes_at_the_building_yaw_with_noise(
    world: SyntheticWorld, noisy_scan: Cloud
) -> None:
    sigma = world.spec.lidar.range_noise_sigma
    assert sigma > 0
    for err, nz in _wall_fits(world, noisy_scan, band=5 * sigma):
        assert abs(err) < 0.1
        assert nz < math.sin(math.radians(0.1))


def test_wall_normals_differ_from_axis_aligned(clean_world: SyntheticWorld) -> None:
    # the test scene's yaw is not a multiple of 90°, so the checks above are not trivial
    assert abs(_yaw_error_deg(np.array([1.0, 0.0, 0.0]), clean_world.spec.building.yaw_deg)) > 10


def test_floor_points_lie_at_floor_height(
    clean_world: SyntheticWorld, clean_scan: Cloud, world: SyntheticWorld, noisy_scan: Cloud
) -> None:
    b = clean_world.spec.building
    for w, cloud, tol in ((clean_world, clean_scan, 1e-4), (world, noisy_scan, None)):
        xyz = local(cloud, w)
        in_building = xyz @ w.geometry.R_local_building  # building-frame coordinates
        inside = (np.abs(in_building[:, 0]) < b.length / 2 - 0.01) & (
            np.abs(in_building[:, 1]) < b.width / 2 - 0.01
        )
        floor = inside & (cloud.attributes["classification"] == CLASS_GROUND)
        assert floor.sum() > 2000
        limit = tol if tol is not None else 5 * w.spec.lidar.range_noise_sigma
        assert np.abs(xyz[floor, 2]).max() < limit
        # and nothing else of the room's interior is at floor height but the objects' bottoms
        low = inside & (np.abs(xyz[:, 2]) < 1e-3) & ~floor
        assert np.all(cloud.attributes["classification"][low] == CLASS_OBJECT)


def test_target_mask_matches_its_box(clean_world: SyntheticWorld, clean_scan: Cloud) -> None:
    xyz = local(clean_scan, clean_world)
    ids = clean_scan.attributes["object_id"]
    target = clean_world.target
    mine = ids == target.object_id
    assert mine.sum() > 500
    assert np.all(target.contains(xyz[mine], margin=1e-4)), "labelled points outside the box"
    inside = target.contains(xyz, margin=-0.005)
    assert not np.any(inside & ~mine), "unlabelled points inside the box"
    assert np.all(clean_scan.attributes["classification"][mine] == CLASS_OBJECT)


def test_target_mask_with_noise(world: SyntheticWorld, noisy_scan: Cloud) -> None:
    xyz = local(noisy_scan, world)
    mine = noisy_scan.attributes["object_id"] == world.target.object_id
    margin = 5 * world.spec.lidar.range_noise_sigma + 1e-3
    assert mine.sum() > 500
    assert np.all(world.target.contains(xyz[mine], margin=margin))


def test_attributes_and_georeferencing(world: SyntheticWorld, noisy_scan: Cloud) -> None:
    a = noisy_scan.attributes
    assert a["intensity"].dtype == np.uint16 and a["intensity"].std() > 1000
    assert a["object_id"].dtype == np.uint16
    assert set(np.unique(a["object_id"]).tolist()) == {0, 1, 2}
    assert set(np.unique(a["classification"]).tolist()) == {1, 2, 6}
    assert set(np.unique(a["scanner_id"]).tolist()) == {0, 1}
    assert np.allclose(noisy_scan.offset, (500000.0, 5400000.0, 100.0))
    assert noisy_scan.crs is not None and "32632" in noisy_scan.crs
    # absolute coordinates sit around the offset: the building is metres, not km, across
    assert np.all(np.abs(noisy_scan.xyz - noisy_scan.offset) < 20.0)


def test_chunked_scan_equals_one_chunk(world: SyntheticWorld, noisy_scan: Cloud) -> None:
    chunks = list(iter_lidar_chunks(world, chunk_rays=7919))
    assert len(chunks) > 10
    assert max(len(c) for c in chunks) <= 7919
    whole = Cloud.concat(chunks)
    one = scan(world, chunk_rays=4_000_000)
    assert np.array_equal(whole.xyz, one.xyz)
    assert np.array_equal(whole.xyz, noisy_scan.xyz)
    for name, values in one.attributes.items():
        assert np.array_equal(whole.attributes[name], values), name


def test_same_seed_same_scan_other_seed_other_scan(noisy_scan: Cloud) -> None:
    again = scan(build_world(small_spec()))
    assert np.array_equal(again.xyz, noisy_scan.xyz)
    assert np.array_equal(again.attributes["intensity"], noisy_scan.attributes["intensity"])
    other = scan(build_world(small_spec(seed=8)))
    n = min(len(other), len(noisy_scan))
    assert not np.array_equal(other.xyz[:n], noisy_scan.xyz[:n])
    assert not np.array_equal(
        other.attributes["intensity"][:n], noisy_scan.attributes["intensity"][:n]
    )


def test_noise_and_dropout_are_applied(
    clean_world: SyntheticWorld, clean_scan: Cloud, noisy_scan: Cloud, world: SyntheticWorld
) -> None:
    dropout = world.spec.lidar.dropout
    ratio = len(noisy_scan) / len(clean_scan)
    assert abs(ratio - (1 - dropout)) < 0.005
    # the range noise: distance of noisy points to the surfaces ~ sigma
    d = world.caster.distance(local(noisy_scan, world)[::20])
    sigma = world.spec.lidar.range_noise_sigma
    assert 0.4 * sigma < float(np.median(d)) < 1.2 * sigma


def test_point_count_target() -> None:
    world = build_world(small_spec())
    want = 30_000
    res = resolution_for_point_count(world, want)
    got = len(scan(world, resolution_deg=res))
    assert abs(got - want) < 0.05 * want
    spec = with_point_count(small_spec(), want)
    assert spec.lidar.target_points == want
    assert math.isclose(scan_resolution(build_world(spec)), res)
