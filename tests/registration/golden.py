"""A golden cloud pair with a known similarity: an asymmetric group of boxes on a floor patch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fusion.geometry import rotation_from_quaternion
from fusion.types import Sim3


def box_surface(rng: np.random.Generator, centre, half, n: int) -> np.ndarray:
    """``n`` points uniformly on the surface of an axis-aligned box."""
    half = np.asarray(half, float)
    areas = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]] * 2)
    face = rng.choice(6, n, p=areas / areas.sum())
    p = rng.uniform(-1, 1, (n, 3))
    axis = face % 3
    p[np.arange(n), axis] = np.where(face < 3, 1.0, -1.0)
    return np.asarray(centre) + p * half


def scene_points(rng: np.random.Generator, n: int) -> np.ndarray:
    """An asymmetric scene (metres): three boxes of different sizes on a 4 m × 3 m floor."""
    parts = [
        (((0.0, 0.0, 0.5), (0.5, 0.3, 0.5)), 0.35),
        (((1.1, 0.4, 0.25), (0.3, 0.5, 0.25)), 0.2),
        (((-0.6, 0.9, 0.9), (0.2, 0.2, 0.9)), 0.2),
    ]
    pts = [box_surface(rng, c, h, int(n * share)) for (c, h), share in parts]
    m = n - sum(len(p) for p in pts)
    floor = np.column_stack([rng.uniform(-2.0, 2.0, m), rng.uniform(-1.2, 1.8, m), np.zeros(m)])
    pts.append(floor)
    return np.concatenate(pts)


@dataclass
class GoldenPair:
    """source (in its own frame), target (metric), the truth T_target_source."""

    source: np.ndarray
    target: np.ndarray
    T_target_source: Sim3


T_TRUE = Sim3(0.37, rotation_from_quaternion((0.8, 0.3, -0.4, 0.35)), np.array([12.0, -3.0, 5.0]))


def make_pair(
    noise: float, *, seed: int = 0, n_target: int = 12000, n_source: int = 5000
) -> GoldenPair:
    """Target: points of the scene; source: without noise a subset of the same points (exact
    correspondences), with noise independent samples plus Gaussian noise (m), mapped into
    the source frame by the inverse of ``T_TRUE``."""
    rng = np.random.default_rng(seed)
    target = scene_points(rng, n_target)
    if noise == 0:
        src_metric = target[rng.choice(n_target, n_source, replace=False)]
    else:
        src_metric = scene_points(rng, n_source) + rng.normal(0, noise, (n_source, 3))
    return GoldenPair(T_TRUE.inverse().apply(src_metric), target, T_TRUE)


def perturbed(T: Sim3, *, deg: float, scale: float, shift: float) -> Sim3:
    """``T`` followed by a rotation of ``deg`` about a fixed axis through the target centroid
    region, a scale change and a shift (m): a start for the fine registrators."""
    R = rotation_from_quaternion(
        (np.cos(np.radians(deg) / 2), *(np.sin(np.radians(deg) / 2) * np.array([0.6, 0.0, 0.8])))
    )
    c = np.array([0.2, 0.3, 0.3])
    D = (
        Sim3(1.0, np.eye(3), c)
        @ Sim3(scale, R, np.array([shift, -shift, shift / 2]))
        @ Sim3(1.0, np.eye(3), -c)
    )
    return D @ T


def errors(T_est: Sim3, T_true: Sim3) -> tuple[float, float, float]:
    """Rotation error (deg), scale error (share), translation error at the scene centre (m)."""
    dR = (T_est.inverse() @ T_true).rotation_angle_deg()
    ds = abs(T_est.scale / T_true.scale - 1)
    x = T_true.inverse().apply(np.array([0.2, 0.3, 0.3]))
    dt = float(np.linalg.norm(T_est.apply(x) - T_true.apply(x)))
    return dR, ds, dt
