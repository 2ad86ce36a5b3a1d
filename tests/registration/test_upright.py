"""The upright search: a photographed room found in a multi-room scan with no hint, from the
photo frame's gravity alone; a tilted result and a place that is not in the scan refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fusion.cli import main
from fusion.clip.frames import map_camera
from fusion.errors import ConfigError, RegistrationFailed
from fusion.io import write_cloud
from fusion.registration.classical.upright import fit_upright, upright_models
from fusion.registration.config import RegistrationConfig
from fusion.registration.run import register_clouds
from fusion.synth.interiors import room
from fusion.types import CameraView, Cloud, Sim3


def rotation_about(axis: list[float], deg: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    a = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(np.radians(deg) * a / np.linalg.norm(a)).as_matrix()


DENSITY = 80.0  # points per m²
UPRIGHT = {"coarse": {"type": "upright_fpfh"}}


def _building(seed: int, rooms: int = 3) -> tuple[np.ndarray, list[np.ndarray]]:
    """A row of ``rooms`` different rooms 7 m apart (z-up scan frame) and each room's points."""
    rng = np.random.default_rng(seed)
    parts = [room(rng).sample(rng, DENSITY) + [7.0 * k, 0.0, 0.0] for k in range(rooms)]
    return np.concatenate(parts), parts


def _photo_frame(seed: int) -> Sim3:
    """T_photo_scan: an arbitrary similarity of an SfM frame (tilted, turned, scaled)."""
    rng = np.random.default_rng(seed)
    R = rotation_about([1.0, 0.3, 0.0], 25.0) @ rotation_about([0.0, 0.0, 1.0], rng.uniform(0, 360))
    return Sim3(float(rng.uniform(0.2, 0.5)), R, rng.uniform(-5, 5, 3))


def _up(T_photo_scan: Sim3) -> list[float]:
    return (T_photo_scan.R @ np.array([0.0, 0.0, 1.0])).tolist()


def test_two_point_models_recover_an_upright_similarity() -> None:
    rng = np.random.default_rng(1)
    p = rng.normal(size=(50, 3))
    T = Sim3(1.7, rotation_about([0, 0, 1], 63.0), np.array([3.0, -2.0, 0.5]))
    q = T.apply(p)
    yaw, scale, t = upright_models(p, q, np.array([0]), np.array([1]))
    assert np.degrees(yaw[0]) % 360 == pytest.approx(63.0, abs=1e-6)
    assert scale[0] == pytest.approx(1.7, rel=1e-9)
    assert np.allclose(t[0], T.t, atol=1e-9)
    assert np.allclose(fit_upright(p, q), T.matrix, atol=1e-9)


def test_each_hypothesis_keeps_its_best_distinct_models() -> None:
    """A model 1 degree and 1 cm from a better one is the same alignment; a model half a turn
    away is another, kept though it scored lower; the worst distinct one is dropped."""
    from fusion.registration.classical.upright import _Models

    kept = _Models(size=2, same_m=0.05)
    yaw = np.radians([10.0, 11.0, 190.0, 100.0])
    t = np.array([[1.0, 0.0, 0.0], [1.01, 0.0, 0.0], [1.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    kept.add(np.array([0.9, 0.95]), yaw[:2], np.ones(2), t[:2])
    kept.add(np.array([0.5, 0.4]), yaw[2:], np.ones(2), t[2:])
    assert [round(float(np.degrees(m[1]))) for m in kept.models] == [11, 190]
    assert [m[0] for m in kept.models] == [0.95, 0.5]


def test_a_wrong_up_direction_is_refused_not_tilted_into_place() -> None:
    scan, rooms = _building(3, rooms=1)
    T_photo_scan = _photo_frame(6)
    wrong_up = (rotation_about([0.0, 1.0, 0.0], 40.0) @ np.asarray(_up(T_photo_scan))).tolist()
    # One attempt: the tilt check refuses each alike (the attempts are test_attempts').
    hints = {"source_up": wrong_up}
    cfg = RegistrationConfig.model_validate({**UPRIGHT, "hints": hints, "attempts": 1})
    with pytest.raises(RegistrationFailed, match="tilts the levelled source|not found"):
        register_clouds(T_photo_scan.apply(rooms[0]), scan, cfg, seed=0)


def test_the_upright_search_needs_an_up_direction() -> None:
    scan, rooms = _building(3, rooms=1)
    cfg = RegistrationConfig.model_validate(UPRIGHT)
    with pytest.raises(ConfigError, match="source_up"):
        register_clouds(rooms[0], scan, cfg, seed=0)


def _orbit_cameras(path: Path, centre: np.ndarray, T_photo_scan: Sim3) -> list[CameraView]:
    """Eight upright cameras 2 m around ``centre`` at 1.5 m, looking at it, written as a
    cameras.json in the photo frame; returns them in the scan frame."""
    views = []
    for k in range(8):
        a = 2 * np.pi * k / 8
        c = np.array([centre[0] + 2 * np.cos(a), centre[1] + 2 * np.sin(a), 1.5])
        f = (centre - c) / np.linalg.norm(centre - c)
        x = np.cross(f, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(f, x), f])  # rows: right, down, forward
        K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
        views.append(CameraView(f"IMG_{k}.jpg", K, 640, 480, R, -R @ c))
    photo = [map_camera(v, T_photo_scan) for v in views]
    path.write_text(
        json.dumps({"images_dir": str(path.parent), "cameras": [v.to_dict() for v in photo]})
    )
    return views


def test_fusion_register_with_cameras_finds_the_room_and_writes_them_in_the_scan_frame(
    tmp_path: Path,
) -> None:
    scan, rooms = _building(3)
    T_photo_scan = _photo_frame(4)
    write_cloud(tmp_path / "scan.ply", Cloud(xyz=scan))
    write_cloud(tmp_path / "photo.ply", Cloud(xyz=T_photo_scan.apply(rooms[1])))
    views = _orbit_cameras(tmp_path / "cameras.json", rooms[1].mean(axis=0), T_photo_scan)
    args = ["-q", "register", str(tmp_path / "photo.ply"), str(tmp_path / "scan.ply")]
    args += ["--cameras", str(tmp_path / "cameras.json"), "--coarse", "upright_fpfh"]
    assert main([*args, "--out", str(tmp_path / "out")]) == 0
    report = json.loads((tmp_path / "out" / "registration.json").read_text())
    assert report["diagnostics"]["tilt_deg"] < 1.0  # levelled by the cameras' gravity
    T, T_true = Sim3.from_dict(report["T_target_source"]), T_photo_scan.inverse()
    assert (T_true.inverse() @ T).rotation_angle_deg() < 0.5
    assert T.scale / T_true.scale == pytest.approx(1.0, abs=0.005)
    centre = rooms[1].mean(axis=0)
    assert np.linalg.norm(T.apply(T_photo_scan.apply(centre[None]))[0] - centre) < 0.03
    cams = json.loads((tmp_path / "out" / "cameras.json").read_text())
    assert cams["frame"] == "lidar"
    placed = [CameraView.from_dict(c).centre_world for c in cams["cameras"]]
    assert np.allclose(placed, [v.centre_world for v in views], atol=0.03)


def test_fusion_register_refuses_photos_of_another_place_with_exit_4(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scan, _ = _building(3)
    _, elsewhere = _building(12, rooms=1)
    T_photo_scan = _photo_frame(6)
    write_cloud(tmp_path / "scan.ply", Cloud(xyz=scan))
    write_cloud(tmp_path / "photo.ply", Cloud(xyz=T_photo_scan.apply(elsewhere[0])))
    _orbit_cameras(tmp_path / "cameras.json", elsewhere[0].mean(axis=0), T_photo_scan)
    args = ["-q", "register", str(tmp_path / "photo.ply"), str(tmp_path / "scan.ply")]
    args += ["--cameras", str(tmp_path / "cameras.json"), "--coarse", "upright_fpfh"]
    assert main([*args, "--out", str(tmp_path / "out")]) == 4
    assert "not found in the target" in capsys.readouterr().err
    assert not (tmp_path / "out" / "registration.json").exists()
