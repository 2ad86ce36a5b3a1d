"""Object sizes measured side by side on synthetic scans: a bench (thin seat on legs, sparse end
faces, one long side unseen), a statue-like shape (box plinth, rounded head on top) and a crate
on a 1 cm voxel grid, each with range noise and stray points, standing on a floor."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.metrics.sizes import (
    FaceFit,
    OrientedBox,
    floor_height,
    local_planes,
    outer_side,
    standing_object,
)

NOISE_M = 0.002


def _faces(
    rng: np.random.Generator,
    lo: tuple[float, float, float],
    hi: tuple[float, float, float],
    spacing_m: dict[str, float],
) -> np.ndarray:
    """Points on the faces of the axis-aligned box [lo, hi] named in ``spacing_m`` (``x+``,
    ``x-``, ``y+``, ``y-``, ``z+``; the bottom stands on the floor, unseen), each face with its
    own mean point spacing (a face seen from far or at a grazing angle is sparse)."""
    lo_a, hi_a = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    out = []
    for name, spacing in spacing_m.items():
        axis, sign = "xyz".index(name[0]), name[1]
        others = [i for i in range(3) if i != axis]
        area = np.prod(hi_a[others] - lo_a[others])
        p = rng.uniform(lo_a, hi_a, (max(int(area / spacing**2), 1), 3))
        p[:, axis] = hi_a[axis] if sign == "+" else lo_a[axis]
        p[:, axis] += rng.normal(0.0, NOISE_M, len(p))  # range noise across the face
        out.append(p)
    return np.vstack(out)


def _floor(
    rng: np.random.Generator, half_m: tuple[float, float], footprint: np.ndarray
) -> np.ndarray:
    """A noisy floor at z = 0 around the object, none under its footprint ((2,) half sizes)."""
    n = int(4 * half_m[0] * half_m[1] / 0.01**2)
    p = np.column_stack(
        [rng.uniform(-half_m[0], half_m[0], n), rng.uniform(-half_m[1], half_m[1], n)]
    )
    p = p[np.any(np.abs(p) > footprint, axis=1)]
    return np.column_stack([p, rng.normal(0.0, NOISE_M, len(p))])


def _strays(rng: np.random.Generator, size: np.ndarray, n: int) -> np.ndarray:
    """Isolated points floating 1–5 cm off the object's box (stray photo points), and a small
    blob of 8 points 2.5 cm off its +y side at mid-height."""
    half = size / 2
    side = rng.integers(0, 2, n)
    p = rng.uniform(-half, half, (n, 3))
    p[np.arange(n), side] = np.sign(rng.normal(size=n)) * (half[side] + rng.uniform(0.01, 0.05, n))
    p[:, 2] += half[2]
    blob = rng.normal(0.0, 0.004, (8, 3)) + [0.0, half[1] + 0.025, half[2]]
    return np.vstack([p, blob])


def _place(p: np.ndarray, yaw_deg: float, t: tuple[float, float, float]) -> np.ndarray:
    a = np.radians(yaw_deg)
    R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(p @ R.T + np.asarray(t), dtype=np.float64)


def _bench(rng: np.random.Generator, length: float, w: float, h: float) -> np.ndarray:
    """A bench as the scene generator builds it: a 6 cm seat on two panel legs set in 0.1 of the
    length; its end faces sparse, the seat's -y side unseen."""
    seat_t, leg_t, inset = 0.06, 0.06, 0.1 * length
    seat = _faces(
        rng,
        (-length / 2, -w / 2, h - seat_t),
        (length / 2, w / 2, h),
        {"z+": 0.01, "y+": 0.01, "x+": 0.02, "x-": 0.02},
    )
    legs = [
        _faces(
            rng,
            (x - leg_t / 2, -0.425 * w, 0.0),
            (x + leg_t / 2, 0.425 * w, h - seat_t),
            {"x+": 0.015, "x-": 0.015, "y+": 0.015},
        )
        for x in (-length / 2 + inset, length / 2 - inset)
    ]
    return np.vstack([seat, *legs])


def _statue(rng: np.random.Generator, length: float, w: float, h: float) -> np.ndarray:
    """A plinth (0.18 of the height) under an ellipsoid torso, a neck and a round head whose top
    is the object's top, the figure's surfaces scanned with about 1 cm spacing but for the
    head's very top."""
    plinth_h = 0.18 * h
    plinth = _faces(
        rng,
        (-length / 2, -w / 2, 0.0),
        (length / 2, w / 2, plinth_h),
        {"z+": 0.01, "x+": 0.012, "x-": 0.012, "y+": 0.012, "y-": 0.012},
    )
    head_r = min(0.12 * h, 0.3 * min(length, w))
    parts = [
        ((0.0, 0.0, plinth_h + 0.27 * h), (0.3 * length, 0.36 * w, 0.27 * h)),
        ((0.0, 0.0, h - head_r), (head_r, head_r, head_r)),
    ]
    figure = []
    for centre, semi in parts:
        d = rng.normal(size=(int(4 * np.pi * np.mean(semi) ** 2 / 0.01**2), 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        r = 1.0 + rng.normal(0.0, NOISE_M / min(semi), (len(d), 1))
        figure.append(np.asarray(centre) + d * r * np.asarray(semi))
    neck_z = rng.uniform(plinth_h + 0.5 * h, h - head_r, 2_000)
    neck_a = rng.uniform(0.0, 2 * np.pi, 2_000)
    neck_r = 0.35 * head_r
    figure.append(np.column_stack([neck_r * np.cos(neck_a), neck_r * np.sin(neck_a), neck_z]))
    pts = np.vstack([plinth, *figure])
    # A scan from below seldom hits the very apex: its top 6 mm hold no points.
    return pts[(pts[:, 2] >= 0.0) & (pts[:, 2] <= h - 0.006)]


def _voxel_centroids(p: np.ndarray, voxel_m: float) -> np.ndarray:
    """The centroid of each occupied voxel (the fused cloud's grid)."""
    keys = np.floor(p / voxel_m).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inv.ravel(), p)
    return np.asarray(sums / counts[:, None], dtype=np.float64)


def _scene(
    rng: np.random.Generator, obj: np.ndarray, size: np.ndarray, yaw_deg: float
) -> np.ndarray:
    floor = _floor(rng, (size[0] / 2 + 0.3, size[1] / 2 + 0.3), size[:2] / 2)
    strays = _strays(rng, size, 40)
    return _place(np.vstack([floor, obj, strays]), yaw_deg, (12.0, -7.0, 100.0))


def _assert_sizes(cloud: np.ndarray, size: np.ndarray, tol_pct: float = 0.5) -> None:
    seg = standing_object(cloud)
    pct = 100.0 * (seg.box.extents - size) / size
    assert np.all(np.abs(pct) < tol_pct), (pct, seg.sides)
    assert seg.floor_z == pytest.approx(100.0, abs=0.001)


@pytest.mark.parametrize(("length", "yaw_deg"), [(1.5, 12.0), (3.0, -7.0)])
def test_a_bench_with_sparse_ends_and_an_unseen_side(length: float, yaw_deg: float) -> None:
    rng = np.random.default_rng(int(length * 10))
    size = np.array([length, 0.4, 0.45])
    cloud = _scene(rng, _bench(rng, *size), size, yaw_deg)
    seg = standing_object(cloud)
    assert seg.sides[:2] == ("face", "face")  # the sparse end faces are found
    assert "edge" in seg.sides[2:4]  # the seat's unseen side: the top's outer points
    _assert_sizes(cloud, size)


def test_a_statue_with_a_rounded_top() -> None:
    rng = np.random.default_rng(5)
    size = np.array([0.8, 0.6, 1.8])
    cloud = _scene(rng, _statue(rng, *size), size, 30.0)
    seg = standing_object(cloud)
    assert seg.sides[4] == "cap"  # a head, not a face
    _assert_sizes(cloud, size)


def test_a_crate_on_a_voxel_grid() -> None:
    rng = np.random.default_rng(6)
    size = np.array([0.6, 0.5, 0.7])
    faces = {"z+": 0.004, "x+": 0.004, "y+": 0.004, "y-": 0.006}  # x- unseen
    crate = _faces(rng, tuple(-size[:2] / 2) + (0.0,), tuple(size[:2] / 2) + (size[2],), faces)
    cloud = _voxel_centroids(_scene(rng, crate, size, 35.0), 0.01)
    _assert_sizes(cloud, size)


def test_a_bench_beside_a_wall_the_crop_cuts() -> None:
    # The wall 20 cm behind the seat holds more points in the crop than the bench; the crop's
    # bounds (its sides and top, 0.3 m around the true box) cut the wall, never the bench.
    rng = np.random.default_rng(11)
    size = np.array([1.5, 0.4, 0.45])
    bench = _bench(rng, *size)
    n = 20_000
    wall = np.column_stack(
        [rng.uniform(-1.05, 1.05, n), np.full(n, -0.4), rng.uniform(0.0, 0.75, n)]
    )
    wall[:, 1] += rng.normal(0.0, NOISE_M, n)
    floor = _floor(rng, (1.05, 0.5), size[:2] / 2)
    local = np.vstack([floor[floor[:, 1] > -0.4], bench, wall])
    at_bounds = np.any(np.abs(local[:, :2]) >= [1.02, 0.47], axis=1) | (local[:, 2] >= 0.72)
    cloud = _place(local, 20.0, (3.0, 4.0, 100.0))
    assert not np.allclose(standing_object(cloud).box.extents, size, rtol=0.05)  # the wall
    seg = standing_object(cloud, background=at_bounds)
    np.testing.assert_allclose(seg.box.extents, size, rtol=0.005)


def test_the_floor_is_the_support_plane_under_a_large_top() -> None:
    # A 6 m plinth's top holds ten times the points of the floor still visible around it.
    rng = np.random.default_rng(8)
    z = np.concatenate([rng.normal(0.0, NOISE_M, 2_000), rng.normal(1.0, NOISE_M, 20_000)])
    assert floor_height(z) == pytest.approx(0.0, abs=0.001)
    with pytest.raises(ValueError, match="no floor"):
        floor_height(np.array([]))


def test_strays_float_off_their_neighbours_plane() -> None:
    rng = np.random.default_rng(9)
    plane = np.column_stack([rng.uniform(0, 1, (4_000, 2)), rng.normal(0, NOISE_M, 4_000)])
    stray = np.array([[0.5, 0.5, 0.03]])
    normals, offset = local_planes(np.vstack([plane, stray]))
    assert offset[-1] > FaceFit().max_offset > np.percentile(offset[:-1], 99)
    assert np.median(np.abs(normals[:-1, 2])) > 0.99


def test_outer_side_of_a_face_and_of_an_edge() -> None:
    rng = np.random.default_rng(10)
    face = rng.normal(1.0, NOISE_M, 500)  # a flat face at x = 1 seen head-on
    inner = rng.uniform(0.0, 1.0, 5_000)  # the top surface running up to it
    x = np.concatenate([face, inner, [1.04, 1.05]])  # two strays beyond
    along = np.concatenate([np.ones(500), np.zeros(5_000), [1.0, 1.0]])
    lateral = rng.uniform(0.0, 1.0, (len(x), 2))
    pos, kind = outer_side(x, along, lateral)
    assert kind == "face" and pos == pytest.approx(1.0, abs=0.0005)
    pos, kind = outer_side(x[500:], along[500:], lateral[500:])  # the face unseen: its edge
    assert kind == "edge" and pos == pytest.approx(1.0, abs=0.002)


def test_a_few_strays_centimetres_outside_a_face_are_not_its_edge() -> None:
    """As on a statue's plinth in the object experiment: nine strays 2–6 cm outside the back
    face, two or three per 5 mm bin, had been taken for the side (+5.5 % in length)."""
    rng = np.random.default_rng(11)
    face = rng.normal(1.0, NOISE_M, 260)  # a plinth's face, sparse
    inner = rng.uniform(0.9, 1.0, 200)  # a little of the surfaces running up to it
    strays = np.array([1.022, 1.024, 1.027, 1.03, 1.031, 1.035, 1.036, 1.04, 1.06])
    x = np.concatenate([face, inner, strays])
    along = np.concatenate([np.ones(260), np.zeros(200), np.ones(9)])
    lateral = rng.uniform(0.0, 1.0, (len(x), 2))
    pos, kind = outer_side(x, along, lateral)
    assert kind == "face" and pos == pytest.approx(1.0, abs=0.001)
    # Without the gap rule the strays are the edge.
    pos, kind = outer_side(x, along, lateral, FaceFit(max_gap_m=1.0))
    assert pos > 1.02


def _plinth_6m(rng: np.random.Generator, yaw_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """A 6 × 1.2 × 1 m plinth on its floor on the fused cloud's 1 cm grid, and its size."""
    size = np.array([6.0, 1.2, 1.0])
    faces = {"z+": 0.01, "x+": 0.02, "x-": 0.02, "y+": 0.01, "y-": 0.015}
    box = _faces(rng, (-3.0, -0.6, 0.0), (3.0, 0.6, 1.0), faces)
    floor = _floor(rng, (3.3, 0.9), size[:2] / 2)
    return _voxel_centroids(
        _place(np.vstack([floor, box]), yaw_deg, (12.0, -7.0, 100.0)), 0.01
    ), size


def test_the_yaw_is_refined_on_the_side_faces(monkeypatch: pytest.MonkeyPatch) -> None:
    import fusion.metrics.sizes as sizes

    rng = np.random.default_rng(21)
    cloud, size = _plinth_6m(rng, 5.13)
    normals, _ = local_planes(cloud)
    assert sizes.face_yaw(cloud, normals, 4.88) == pytest.approx(5.13, abs=0.02)
    # A footprint box leaning 0.2° (a few outermost points set it): across 6 m the long faces
    # look 2 cm thick, are no faces, and the width is taken at their outermost points.
    box = sizes.oriented_box

    def leaning(xyz: np.ndarray, **kw: float) -> OrientedBox:
        b = box(xyz, **kw)
        return OrientedBox(b.centre, b.yaw_deg + 0.2, b.extents)

    monkeypatch.setattr(sizes, "oriented_box", leaning)
    seg = standing_object(cloud)
    assert seg.box.yaw_deg == pytest.approx(5.13, abs=0.02)
    assert seg.sides[2:4] == ("face", "face")
    np.testing.assert_allclose(seg.box.extents, size, rtol=0.002)
    monkeypatch.setattr(sizes, "face_yaw", lambda xyz, normals, yaw_deg: yaw_deg)
    assert standing_object(cloud).box.extents[1] > 1.005 * size[1]


def test_a_face_whose_points_stand_out_toward_its_top_edge_is_a_face() -> None:
    # The seat's seen side as dense photo points give it: the matching windows straddling the
    # seat's top and its side put the side's points out by up to 12 mm toward the top edge.
    rng = np.random.default_rng(31)
    size = np.array([1.5, 0.4, 0.45])
    bench = _bench(rng, *size)
    side = (bench[:, 1] > 0.19) & (bench[:, 2] > 0.39)
    bench[side, 1] += 0.2 * (bench[side, 2] - 0.39)
    cloud = _scene(rng, bench, size, 12.0)
    seg = standing_object(cloud)
    # The face must be square (at the top's flatness: upright sides allow more, see below).
    square = standing_object(cloud, fit=FaceFit(max_lean=0.0, side_flat_m=0.008))
    assert seg.sides[2] == "face" and square.sides[2] == "edge"
    assert abs(seg.box.extents[1] - size[1]) < 0.0075  # the face's median, not its outer points
    assert abs(square.box.extents[1] - size[1]) > 0.012


def test_a_fused_face_of_two_layers_a_few_millimetres_apart_is_a_face() -> None:
    """The seat's seen side in a fused cloud: the scan's points and the photos' 8 mm apart,
    with 1.5 mm more noise, spread about 9 mm deep: an upright face (`side_flat_m`), measured
    between the two layers; at the top's flatness (8 mm) its outer points are taken."""
    rng = np.random.default_rng(32)
    size = np.array([1.5, 0.4, 0.45])
    bench = _bench(rng, *size)
    side = bench[bench[:, 1] > 0.199]
    layers = np.vstack([side, side + np.array([0.0, 0.008, 0.0])])
    layers[:, 1] += rng.normal(0.0, 0.0015, len(layers))
    cloud = _scene(rng, np.vstack([bench[bench[:, 1] <= 0.199], layers]), size, 12.0)
    seg = standing_object(cloud)
    strict = standing_object(cloud, fit=FaceFit(side_flat_m=0.008))
    assert seg.sides[2] == "face" and strict.sides[2] != "face"
    assert abs(seg.box.extents[1] - size[1]) < 0.003
    assert strict.box.extents[1] - size[1] > 0.008
