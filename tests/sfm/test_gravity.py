"""Gravity from the cameras' image axes: tilted, rolled and degenerate camera sets."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.errors import InputError
from fusion.geometry import random_rotation
from fusion.sfm.gravity import estimate_gravity, rotation_onto
from fusion.types import CameraView


def _rot(axis: str, deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _upright_views(
    rng: np.random.Generator,
    n: int,
    *,
    yaw_span_deg: float,
    pitch_deg: tuple[float, float],
    roll_sigma_deg: float,
    R_photo_world: np.ndarray,
) -> list[CameraView]:
    """Cameras in a z-up world, looking horizontally then pitched and rolled, expressed in a
    photo frame rotated by ``R_photo_world`` (so the truth "down" is R @ (0, 0, -1))."""
    # Camera looking along world +y with x right, y down: rows are the camera axes in world.
    base = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    views = []
    for _ in range(n):
        yaw = rng.uniform(-yaw_span_deg / 2, yaw_span_deg / 2)
        pitch = rng.uniform(*pitch_deg)
        roll = rng.normal(0.0, roll_sigma_deg)
        # world -> camera: first yaw about world z, then pitch about camera x, roll about z.
        R_cam_world = _rot("z", roll) @ _rot("x", pitch) @ base @ _rot("z", yaw)
        R_cam_photo = R_cam_world @ R_photo_world.T
        views.append(
            CameraView(
                name=f"{len(views)}.jpg",
                K=np.eye(3),
                width=10,
                height=10,
                R_cam_world=R_cam_photo,
                t_cam_world=rng.normal(size=3),
            )
        )
    return views


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(
        np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
    )


@pytest.mark.parametrize(
    ("seed", "n", "roll_sigma_deg"),
    [(s, 24, 1.0) for s in range(6)] + [(s, 96, 3.0) for s in range(3)],
)
def test_tilted_and_rolled_orbit_within_one_degree(
    seed: int, n: int, roll_sigma_deg: float
) -> None:
    """An orbit of pitched cameras (-45 to +10 degrees) with hand-held roll jitter, in a photo
    frame turned arbitrarily. The error falls like the roll jitter over sqrt(n)."""
    rng = np.random.default_rng(seed)
    R_photo_world = random_rotation(rng)
    views = _upright_views(
        rng,
        n,
        yaw_span_deg=300,
        pitch_deg=(-45, 10),
        roll_sigma_deg=roll_sigma_deg,
        R_photo_world=R_photo_world,
    )
    est = estimate_gravity(views)
    truth = R_photo_world @ np.array([0.0, 0.0, -1.0])
    assert est.method == "x_axes"
    assert _angle_deg(est.down, truth) <= 1.0
    assert 0.3 * roll_sigma_deg < est.spread_deg < 2.0 * roll_sigma_deg
    up = est.R_up_photo @ (-truth)
    assert _angle_deg(up, np.array([0.0, 0.0, 1.0])) <= 1.0


def test_forward_walk_uses_the_mean_y_axis() -> None:
    """Every camera looks the same way: the x axes leave gravity free in a plane; the mean y
    axis (small pitch, some roll) still gives it to about the pitch."""
    rng = np.random.default_rng(3)
    R_photo_world = random_rotation(rng)
    views = _upright_views(
        rng,
        30,
        yaw_span_deg=2,
        pitch_deg=(-1, 1),
        roll_sigma_deg=2.0,
        R_photo_world=R_photo_world,
    )
    est = estimate_gravity(views)
    assert est.method == "y_mean"
    assert _angle_deg(est.down, R_photo_world @ np.array([0.0, 0.0, -1.0])) <= 1.0


def test_a_rolled_set_is_not_mistaken() -> None:
    """Cameras rolled by 10 degrees on average: the estimate is off by about that, and the
    spread says the upright assumption is weak."""
    rng = np.random.default_rng(5)
    views = _upright_views(
        rng,
        24,
        yaw_span_deg=300,
        pitch_deg=(-30, 0),
        roll_sigma_deg=15.0,
        R_photo_world=np.eye(3),
    )
    est = estimate_gravity(views)
    assert est.spread_deg > 8.0


def test_rotation_onto() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        R = rotation_onto(a, b)
        assert np.allclose(R @ a, b, atol=1e-9)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
        assert np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(rotation_onto(a, -a) @ a, -a, atol=1e-9)


def test_too_few_cameras() -> None:
    with pytest.raises(InputError, match="at least 2"):
        estimate_gravity([], source="cameras.json")
