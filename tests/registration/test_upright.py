"""The upright search: a photographed room found in a multi-room scan with no hint, from the
photo frame's gravity alone; a tilted result and a place that is not in the scan refused."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.errors import ConfigError, RegistrationFailed
from fusion.registration.classical.upright import fit_upright, upright_models
from fusion.registration.config import RegistrationConfig
from fusion.registration.run import register_clouds
from fusion.synth.interiors import room
from fusion.types import Sim3

def rotation_about(axis: list[float], deg: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    a = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(np.radians(deg) * a / np.linalg.norm(a)).as_matrix()


DENSITY = 120.0  # points per m²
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


def test_a_room_is_found_in_the_whole_scan_with_no_hint() -> None:
    scan, rooms = _building(3)
    T_photo_scan = _photo_frame(4)
    photo = T_photo_scan.apply(rooms[1])  # the middle room, photographed
    cfg = RegistrationConfig.model_validate({**UPRIGHT, "hints": {"source_up": _up(T_photo_scan)}})
    out = register_clouds(photo, scan, cfg, seed=0)
    T_true = T_photo_scan.inverse()
    T = out.result.T_target_source
    assert (T_true.inverse() @ T).rotation_angle_deg() < 0.5
    assert T.scale / T_true.scale == pytest.approx(1.0, abs=0.005)
    centre = rooms[1].mean(axis=0)
    assert np.linalg.norm(T.apply(photo.mean(axis=0)[None])[0] - centre) < 0.03
    assert out.result.diagnostics["tilt_deg"] < 1.0


def test_a_place_that_is_not_in_the_scan_is_refused() -> None:
    scan, _ = _building(3)
    _, elsewhere = _building(11, rooms=1)
    T_photo_scan = _photo_frame(5)
    cfg = RegistrationConfig.model_validate({**UPRIGHT, "hints": {"source_up": _up(T_photo_scan)}})
    with pytest.raises(RegistrationFailed, match="not found in the target"):
        register_clouds(T_photo_scan.apply(elsewhere[0]), scan, cfg, seed=0)


def test_a_wrong_up_direction_is_refused_not_tilted_into_place() -> None:
    scan, rooms = _building(3, rooms=1)
    T_photo_scan = _photo_frame(6)
    wrong_up = (rotation_about([0.0, 1.0, 0.0], 40.0) @ np.asarray(_up(T_photo_scan))).tolist()
    cfg = RegistrationConfig.model_validate({**UPRIGHT, "hints": {"source_up": wrong_up}})
    with pytest.raises(RegistrationFailed, match="tilts the levelled source|not found"):
        register_clouds(T_photo_scan.apply(rooms[0]), scan, cfg, seed=0)


def test_the_upright_search_needs_an_up_direction() -> None:
    scan, rooms = _building(3, rooms=1)
    cfg = RegistrationConfig.model_validate(UPRIGHT)
    with pytest.raises(ConfigError, match="source_up"):
        register_clouds(rooms[0], scan, cfg, seed=0)
