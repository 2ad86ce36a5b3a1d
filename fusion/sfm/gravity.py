"""Gravity in the photo frame, from the cameras' image axes.

Photos and video frames are mostly held upright: the image's x axis (to the right) is close to
horizontal whatever the camera's pitch, and its y axis (down the image) points roughly along
gravity. So the world "down" direction is the unit vector most nearly orthogonal to every
camera's x axis (the smallest eigenvector of ``sum x_i x_i^T``), with its sign taken from the
mean y axis. When the x axes are all nearly parallel (every camera looks the same way, e.g. a
straight walk), that eigenvector is not determined within the plane orthogonal to them; the
mean y axis, projected onto that plane, is used instead.

With roll and pitch known, a registration onto a z-up scan only has to search yaw, scale and
position.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fusion.errors import InputError
from fusion.types import F64, CameraView


@dataclass(frozen=True)
class GravityEstimate:
    """World "down" in the photo frame, and how well the cameras agree on it.

    Attributes:
        down: (3,) unit vector along gravity in the photo (SfM) frame.
        spread_deg: RMS angle between each camera's x axis and the horizontal plane of
            ``down`` (the cameras' roll scatter); large values mean the upright assumption
            does not hold.
        n_cameras: how many cameras were used.
        method: ``"x_axes"`` (smallest eigenvector of the x axes' scatter) or ``"y_mean"``
            (mean y axis, when the x axes did not determine it).
    """

    down: F64
    spread_deg: float
    n_cameras: int
    method: str

    @property
    def R_up_photo(self) -> F64:
        """(3, 3) rotation taking photo-frame vectors into a frame whose +z is up (-down).

        The rotation is the smallest one doing so, so the photo frame's yaw is kept."""
        return rotation_onto(-self.down, np.array([0.0, 0.0, 1.0]))


def rotation_onto(a: F64, b: F64) -> F64:
    """(3, 3) smallest rotation taking unit vector ``a`` onto unit vector ``b`` (Rodrigues)."""
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # Half turn about any axis orthogonal to a.
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    k = v / s
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * kx + (1.0 - c) * (kx @ kx)


def estimate_gravity(
    views: Sequence[CameraView],
    *,
    source: str | None = None,
    min_eigen_gap: float = 4.0,
) -> GravityEstimate:
    """World "down" in the frame of ``views`` (their R_cam_world), assuming upright images.

    Args:
        views: registered cameras (at least 2).
        source: the file the cameras came from, for error messages.
        min_eigen_gap: the x axes determine gravity when the second-smallest eigenvalue of
            their scatter is at least this many times the smallest (plus a floor); below it
            the mean y axis is used.

    Raises:
        InputError: fewer than two cameras.
    """
    if len(views) < 2:
        raise InputError(
            source,
            f"{len(views)} registered camera(s)",
            field="cameras",
            expected="at least 2 to estimate gravity from their image axes",
        )
    R = np.stack([v.R_cam_world for v in views])  # rows of R_cam_world: camera axes in world
    x_axes, y_axes = R[:, 0, :], R[:, 1, :]
    scatter = x_axes.T @ x_axes / len(views)
    evals, evecs = np.linalg.eigh(scatter)
    y_mean = y_axes.mean(axis=0)
    if evals[1] >= min_eigen_gap * evals[0] + 1e-3:
        down = evecs[:, 0]
        method = "x_axes"
    else:
        x_mean = x_axes.mean(axis=0)
        x_mean /= np.linalg.norm(x_mean)
        down = y_mean - (y_mean @ x_mean) * x_mean
        method = "y_mean"
    down = down / np.linalg.norm(down)
    if down @ y_mean < 0:
        down = -down
    tilt = np.arcsin(np.clip(np.abs(x_axes @ down), 0.0, 1.0))
    spread = float(np.degrees(np.sqrt(np.mean(tilt**2))))
    return GravityEstimate(down=down, spread_deg=spread, n_cameras=len(views), method=method)
