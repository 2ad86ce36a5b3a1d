"""The photo side's cameras in a registration: gravity from them, and them in the LiDAR frame.

The register stage's optional ``cameras`` input (a cameras.json of the sfm or dense stage, in the
photo frame) does two jobs: the cameras' image axes give the photo frame's up direction
(``hints.source_up``, see :mod:`fusion.sfm.gravity`), and after the registration the same
cameras mapped by T_lidar_photo are written as ``cameras.json`` in the LiDAR frame (``frame:
"lidar"``), ready for clipping by cameras and colouring by projection.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from fusion.atomic import read_json_object, write_json_atomic
from fusion.clip.frames import map_camera
from fusion.errors import InputError
from fusion.registration.config import FocusConfig
from fusion.sfm.gravity import estimate_gravity
from fusion.types import F64, CameraView, Sim3

log = logging.getLogger(__name__)

LIDAR_FRAME = "lidar"
"""``frame`` of a cameras.json whose poses are already in the LiDAR frame."""


def read_views(path: str | Path) -> list[CameraView]:
    """The cameras of a cameras.json (photo frame).

    Raises:
        InputError: unreadable file or invalid camera records.
    """
    p = Path(path)
    data = read_json_object(p)
    try:
        views = [CameraView.from_dict(c) for c in data["cameras"]]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(p, f"invalid camera record: {exc}", field="cameras") from exc
    if data.get("frame") == LIDAR_FRAME:
        raise InputError(
            p,
            "holds cameras already in the LiDAR frame",
            field="frame",
            expected="the sfm or dense stage's cameras.json (photo frame)",
        )
    return views


def with_camera_gravity(cfg: Any, views: list[CameraView] | None, source: Any) -> Any:
    """``cfg`` (a RegisterConfig) with ``hints.source_up`` from the cameras' gravity, when
    there are cameras, ``camera_gravity`` is on and no up direction was given; unchanged when
    the cameras' roll scatter exceeds ``max_camera_roll_deg`` (with a warning)."""
    if views is None or not cfg.camera_gravity or cfg.hints.source_up is not None:
        return cfg
    g = estimate_gravity(views, source=None if source is None else str(source))
    if g.spread_deg > cfg.max_camera_roll_deg:
        log.warning(
            "%s: the cameras' x axes scatter %.1f° about the horizontal (more than %.0f°): the "
            "photos were not held upright, so their gravity is not used",
            source,
            g.spread_deg,
            cfg.max_camera_roll_deg,
        )
        return cfg
    up = tuple(float(v) for v in -g.down)
    log.info(
        "gravity from %d cameras (%s): up %s in the photo frame, roll scatter %.1f°",
        g.n_cameras,
        g.method,
        ", ".join(f"{v:.3f}" for v in up),
        g.spread_deg,
    )
    hints = cfg.hints.model_copy(update={"source_up": up})
    return cfg.model_copy(update={"hints": hints})


def camera_scale_range(
    cfg: Any, views: list[CameraView] | None, photo_xyz: Any, source: Any
) -> Any:
    """``cfg`` with ``hints.source_scale_range`` from the cameras' height above the photo
    cloud's floor, when there are cameras, an up direction, ``camera_height_m`` and no scale
    hint: photos are taken by hand (or from a tripod) at a height in ``camera_height_m`` above
    the floor, so the scale is that height over the cameras' median height above the floor in
    photo units (the floor: the 1st percentile of the levelled cloud's heights, when every
    camera is above it). Unchanged otherwise."""
    import numpy as np

    from fusion.sfm.gravity import rotation_onto

    hints = cfg.hints
    if (
        views is None
        or cfg.camera_height_m is None
        or hints.source_up is None
        or hints.source_scale_range is not None
        or hints.initial_transform is not None
        or hints.source_points is not None
        or hints.known_distance is not None
    ):
        return cfg
    R = rotation_onto(np.asarray(hints.source_up, dtype=np.float64), np.array([0.0, 0.0, 1.0]))
    z = np.asarray(photo_xyz, dtype=np.float64) @ R[2]
    floor = float(np.percentile(z, 1.0))
    heights = np.array([v.centre_world @ R[2] for v in views]) - floor
    if not np.all(heights > 0):
        log.warning("%s: not every camera is above the photo cloud's floor: no scale range", source)
        return cfg
    h = float(np.median(heights))
    lo, hi = cfg.camera_height_m
    log.info(
        "cameras %.3g photo units above the floor: scale between %.4g and %.4g (%.1f–%.1f m)",
        h,
        lo / h,
        hi / h,
        lo,
        hi,
    )
    new = hints.model_copy(update={"source_scale_range": (lo / h, hi / h)})
    return cfg.model_copy(update={"hints": new})


def with_camera_focus(cfg: Any, views: list[CameraView] | None, source: Any) -> Any:
    """``cfg`` (a RegisterConfig) with ``hints.source_focus`` from the cameras
    (:func:`camera_focus` at ``cfg.camera_focus``), when there are cameras and no focus was
    given; unchanged (with a note in the log) when their axes do not converge."""
    if views is None or cfg.camera_focus is None or cfg.hints.source_focus is not None:
        return cfg
    found = camera_focus(views, cfg.camera_focus)
    if found is None:
        log.info("%s: the cameras' optical axes do not converge: no photographed object", source)
        return cfg
    centre, radius = found
    log.info(
        "the cameras look at (%s), within %.3g photo units",
        ", ".join(f"{v:.3f}" for v in centre),
        radius,
    )
    focus = {"centre": tuple(float(v) for v in centre), "radius": radius}
    hints = cfg.hints.model_copy(update={"source_focus": FocusConfig(**focus)})
    return cfg.model_copy(update={"hints": hints})


def camera_focus(views: list[CameraView], share: float = 0.4) -> tuple[F64, float] | None:
    """(centre, radius) of what the photos were taken of, in the photo frame: the point nearest
    to every camera's optical axis (least squares), and ``share`` × the cameras' median
    distance to it. None when the axes do not converge in front of most cameras (parallel
    axes: a walk along a corridor, a flight over a façade) or there are fewer than 3 views."""
    import numpy as np

    if len(views) < 3:
        return None
    centres = np.array([v.centre_world for v in views])
    axes = np.array([v.R_cam_world[2] for v in views])  # the camera z axes, world frame
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for c, d in zip(centres, axes, strict=True):
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c
    lam = np.linalg.eigvalsh(A)
    if lam[0] < 0.05 * lam[-1]:  # near-parallel axes: no point they all look at
        return None
    focus = np.asarray(np.linalg.solve(A, b), dtype=np.float64)
    depth = np.einsum("ij,ij->i", focus - centres, axes)
    if np.mean(depth > 0) < 0.8:
        return None
    return focus, share * float(np.median(np.linalg.norm(focus - centres, axis=1)))


def write_registered_cameras(
    source: str | Path, views: list[CameraView], T_lidar_photo: Sim3, path: Path
) -> Path:
    """Write ``views`` mapped by ``T_lidar_photo`` as a cameras.json in the LiDAR frame (the
    input's other fields kept: its images folder, its conventions)."""
    data = read_json_object(Path(source))
    data.update(
        frame=LIDAR_FRAME,
        registered_from=str(source),
        cameras=[map_camera(v, T_lidar_photo).to_dict() for v in views],
    )
    return write_json_atomic(path, data)
