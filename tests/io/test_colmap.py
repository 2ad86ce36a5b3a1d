"""COLMAP model reader: hand-written text models, pycolmap-written binary/text, malformed."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from fusion.errors import InputError
from fusion.io import cloud_format, read_cloud
from fusion.io.colmap import (
    ColmapCameraView,
    is_colmap_model,
    read_colmap_cameras,
    read_colmap_cloud,
    rotation_from_quaternion,
)

_CAMERAS_TXT = """# Camera list with one line of data per camera:
#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]
1 PINHOLE 640 480 500 510 320 240
2 SIMPLE_RADIAL 800 600 700 400 300 0.01
"""
_IMAGES_TXT = """# Image list with two lines of data per image:
#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME
#   POINTS2D[] as (X, Y, POINT3D_ID)
2 0.7071067811865476 0 0.7071067811865476 0 1 2 3 2 frames/b.jpg
100 200 1 300 400 -1

1 1 0 0 0 0 0 0 1 a.jpg

"""
_POINTS_TXT = """# 3D point list with one line of data per point:
#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)
1 0.5 1.5 2.5 255 0 10 0.25 1 0 2 0
7 -1 -2 -3 1 2 3 1.5 1 1 2 1 1 5
"""


def _text_model(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cameras.txt").write_text(_CAMERAS_TXT)
    (folder / "images.txt").write_text(_IMAGES_TXT)
    (folder / "points3D.txt").write_text(_POINTS_TXT)
    return folder


def test_hand_written_text_model(tmp_path: Path) -> None:
    model = _text_model(tmp_path / "sparse" / "0")
    assert is_colmap_model(model) and cloud_format(model) == "colmap"
    c = read_colmap_cloud(model)
    np.testing.assert_array_equal(c.xyz, [[0.5, 1.5, 2.5], [-1, -2, -3]])
    np.testing.assert_array_equal(c.rgb, [[255, 0, 10], [1, 2, 3]])
    np.testing.assert_array_equal(c.attributes["track_length"], [2, 3])
    np.testing.assert_array_equal(c.attributes["reprojection_error"], [0.25, 1.5])
    np.testing.assert_array_equal(read_cloud(model).xyz, c.xyz)

    views = read_colmap_cameras(model)
    assert [v.name for v in views] == ["a.jpg", "frames/b.jpg"]  # sorted by image id
    a, b = views
    assert isinstance(a, ColmapCameraView) and isinstance(b, ColmapCameraView)
    np.testing.assert_array_equal(a.K, [[500, 0, 320], [0, 510, 240], [0, 0, 1]])
    assert (a.width, a.height, a.model, a.distortion) == (640, 480, "PINHOLE", ())
    np.testing.assert_array_equal(a.R_cam_world, np.eye(3))
    np.testing.assert_array_equal(b.K, [[700, 0, 400], [0, 700, 300], [0, 0, 1]])
    assert (b.model, b.distortion, b.camera_id, b.image_id) == ("SIMPLE_RADIAL", (0.01,), 2, 2)
    # 90 degrees about +y: the world x axis becomes the camera's -z axis.
    np.testing.assert_allclose(b.R_cam_world @ [1, 0, 0], [0, 0, -1], atol=1e-12)
    np.testing.assert_array_equal(b.t_cam_world, [1, 2, 3])
    # A world point in front of camera a projects through K.
    uv, depth = a.project(np.array([[0.1, -0.2, 2.0]]))
    np.testing.assert_allclose(uv, [[320 + 500 * 0.05, 240 - 510 * 0.1]])
    np.testing.assert_allclose(depth, [2.0])


def test_quaternion_convention() -> None:
    R = rotation_from_quaternion((np.cos(0.25), 0.0, 0.0, np.sin(0.25)))  # 0.5 rad about z
    np.testing.assert_allclose(R @ [1, 0, 0], [np.cos(0.5), np.sin(0.5), 0], atol=1e-12)
    np.testing.assert_allclose(rotation_from_quaternion((2, 0, 0, 0)), np.eye(3))
    with pytest.raises(ValueError):
        rotation_from_quaternion((0, 0, 0, 0))


# --- against pycolmap ---------------------------------------------------------------------


def _pycolmap_model(folder: Path, binary: bool) -> object:
    pycolmap = pytest.importorskip("pycolmap")
    rng = np.random.default_rng(7)
    rec = pycolmap.Reconstruction()
    models = [
        ("OPENCV", [600, 610, 320, 240, 0.1, -0.05, 0.001, 0.002]),
        ("RADIAL", [550, 300, 200, 0.2, 0.1]),
    ]
    for cam_id, (model, params) in enumerate(models, start=1):
        cam = pycolmap.Camera(model=model, width=640, height=480, params=params, camera_id=cam_id)
        rec.add_camera_with_trivial_rig(cam)
    for image_id in range(1, 5):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(q), rng.normal(size=3))  # xyzw
        image = pycolmap.Image(
            name=f"img_{image_id:03d}.jpg",
            keypoints=rng.random((20, 2)) * 400,
            camera_id=1 + image_id % 2,
            image_id=image_id,
        )
        rec.add_image_with_trivial_frame(image, pose)
    for j in range(20):
        track = pycolmap.Track()
        for image_id in range(1, 2 + j % 4):
            track.add_element(image_id, j)
        colour = rng.integers(0, 256, 3).astype(np.uint8)
        pid = rec.add_point3D(rng.normal(size=3) * 10, track, colour)
        rec.points3D[pid].error = float(j) / 10
    folder.mkdir()
    if binary:
        rec.write_binary(str(folder))
    else:
        rec.write_text(str(folder))
    return pycolmap.Reconstruction(str(folder))


@pytest.mark.parametrize("binary", [True, False])
def test_matches_pycolmap(tmp_path: Path, binary: bool) -> None:
    folder = tmp_path / "model"
    ref = _pycolmap_model(folder, binary)
    assert (folder / ("points3D.bin" if binary else "points3D.txt")).is_file()
    c = read_colmap_cloud(folder)
    # COLMAP writes the point records in id order.
    points = [ref.points3D[i] for i in sorted(ref.points3D)]  # type: ignore[attr-defined]
    np.testing.assert_array_equal(c.xyz, np.array([p.xyz for p in points]))
    np.testing.assert_array_equal(c.rgb, np.array([p.color for p in points]))
    np.testing.assert_array_equal(c.attributes["track_length"], [p.track.length() for p in points])
    np.testing.assert_allclose(c.attributes["reprojection_error"], [p.error for p in points])

    views = read_colmap_cameras(folder)
    assert len(views) == 4
    for v in views:
        assert isinstance(v, ColmapCameraView)
        image = ref.images[v.image_id]  # type: ignore[attr-defined]
        cam = ref.cameras[image.camera_id]  # type: ignore[attr-defined]
        assert v.name == image.name and (v.width, v.height) == (cam.width, cam.height)
        np.testing.assert_allclose(v.K, cam.calibration_matrix(), rtol=1e-12)
        M = image.cam_from_world().matrix()
        np.testing.assert_allclose(v.R_cam_world, M[:, :3], atol=1e-12)
        np.testing.assert_allclose(v.t_cam_world, M[:, 3], atol=1e-12)
        assert v.model == cam.model.name
        n_focal = 3 if cam.model.name == "RADIAL" else 4
        np.testing.assert_allclose(v.distortion, list(cam.params)[n_focal:])


def test_points3d_bin_is_read_fast(tmp_path: Path) -> None:
    import time

    n = 300_000
    rng = np.random.default_rng(0)
    rec = np.zeros(
        n,
        dtype=[("id", "<u8"), ("xyz", "<f8", (3,)), ("rgb", "u1", (3,)), ("err", "<f8"),
               ("len", "<u8"), ("track", "<i4", (4,))],
    )  # fmt: skip
    rec["id"] = np.arange(1, n + 1)
    rec["xyz"] = rng.normal(size=(n, 3))
    rec["len"] = 2
    (tmp_path / "points3D.bin").write_bytes(struct.pack("<Q", n) + rec.tobytes())
    start = time.perf_counter()
    c = read_colmap_cloud(tmp_path)
    assert time.perf_counter() - start < 5.0
    np.testing.assert_array_equal(c.xyz, rec["xyz"])
    assert (c.attributes["track_length"] == 2).all()


# --- malformed input ----------------------------------------------------------------------


def _points_bin(records: list[tuple[int, list[int]]]) -> bytes:
    out = struct.pack("<Q", len(records))
    for pid, track in records:
        out += struct.pack("<Q3d3BdQ", pid, 1.0, 2.0, 3.0, 1, 2, 3, 0.5, len(track) // 2)
        out += struct.pack(f"<{len(track)}i", *track)
    return out


def test_binary_points_malformed(tmp_path: Path) -> None:
    good = _points_bin([(1, [1, 0, 2, 0]), (2, [1, 1])])
    (tmp_path / "points3D.bin").write_bytes(good)
    assert len(read_colmap_cloud(tmp_path)) == 2
    for bad, match in [
        (good[:-3], "track"),
        (good[:115], "point record 1"),
        (struct.pack("<Q", 10**12) + good[8:], "more than"),
        (b"\x01", "count"),
    ]:
        (tmp_path / "points3D.bin").write_bytes(bad)
        with pytest.raises(InputError, match=match) as info:
            read_colmap_cloud(tmp_path)
        assert "points3D.bin" in str(info.value)


def test_text_malformed(tmp_path: Path) -> None:
    model = _text_model(tmp_path / "m")
    (model / "points3D.txt").write_text("1 0 0 0 255 0 0 0.1 1\n")
    with pytest.raises(InputError, match="points3D.txt"):
        read_colmap_cloud(model)
    (model / "points3D.txt").write_text("1 0 0 0 256 0 0 0.1\n")
    with pytest.raises(InputError, match="0..255"):
        read_colmap_cloud(model)
    (model / "cameras.txt").write_text("1 PINHOLE 640 480 500 510 320\n")
    with pytest.raises(InputError, match="cameras.txt.*3 parameters"):
        read_colmap_cameras(model)
    (model / "cameras.txt").write_text("1 PINHOLE 640 480 500 510 320 240\n")
    (model / "images.txt").write_text("1 1 0 0 0 0 0 0 9 a.jpg\n\n")
    with pytest.raises(InputError, match="camera 9"):
        read_colmap_cameras(model)


def test_unsupported_camera_model(tmp_path: Path) -> None:
    model = _text_model(tmp_path / "m")
    (model / "cameras.txt").write_text("1 OPENCV_FISHEYE 640 480 500 510 320 240 0 0 0 0\n")
    (model / "images.txt").write_text("1 1 0 0 0 0 0 0 1 a.jpg\n\n")
    with pytest.raises(InputError, match="OPENCV_FISHEYE"):
        read_colmap_cameras(model)


def test_binary_cameras_and_images_malformed(tmp_path: Path) -> None:
    model = _text_model(tmp_path / "m")
    (model / "cameras.txt").unlink()
    cam = struct.pack("<QiiQQ", 1, 1, 99, 640, 480)  # unknown model id 99
    (model / "cameras.bin").write_bytes(cam)
    with pytest.raises(InputError, match="model id 99"):
        read_colmap_cameras(model)
    cam = struct.pack("<QiiQQ4d", 1, 1, 1, 640, 480, 500, 500, 320, 240)
    (model / "cameras.bin").write_bytes(cam)
    (model / "images.txt").unlink()
    image = struct.pack("<QI7dI", 1, 1, 1, 0, 0, 0, 0, 0, 0, 1) + b"a.jpg\0" + struct.pack("<Q", 5)
    (model / "images.bin").write_bytes(image + bytes(24 * 5))
    (view,) = read_colmap_cameras(model)
    assert view.name == "a.jpg"
    (model / "images.bin").write_bytes(image + bytes(24 * 4))
    with pytest.raises(InputError, match="2D points of image 1"):
        read_colmap_cameras(model)
    (model / "images.bin").write_bytes(image[:70])
    with pytest.raises(InputError, match="images.bin"):
        read_colmap_cameras(model)


def test_not_a_model(tmp_path: Path) -> None:
    assert not is_colmap_model(tmp_path)
    with pytest.raises(InputError, match="points3D"):
        read_colmap_cloud(tmp_path)
    with pytest.raises(InputError, match="cameras"):
        read_colmap_cameras(tmp_path)
    with pytest.raises(InputError, match="not a folder"):
        read_colmap_cloud(tmp_path / "nothing")
