"""Bringing cameras and clouds into the frame of the cloud being clipped or fused.

Two kinds of file describe how the photo side relates to the LiDAR side:

* ``registration.json`` (written by the ``register`` stage): its ``T_target_source`` maps the
  photo (SfM) frame into the LiDAR frame the registration was run against.
* ``truth.json`` of a synthetic scene: its ``T_lidar_photo`` maps the photo frame into the
  *lidar_local* frame; fusion adds ``lidar_offset`` so that the transform maps into the LiDAR
  **file's** frame (absolute coordinates, as the synthetic LAS stores them). Use it only with
  the raw synthetic scan (not with an axis-aligned copy).

Cameras come from ``cameras.json`` (written by the ``sfm`` stage; poses in the SfM frame, mapped
with the registration) or from ``truth.json`` (poses in lidar_local, mapped by the offset only).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fusion.atomic import read_json_object
from fusion.errors import InputError
from fusion.types import CameraView, Sim3

TRUTH_FORMAT = "fusion.synth.truth/1"


def _is_truth(data: dict[str, Any]) -> bool:
    return data.get("format") == TRUTH_FORMAT


def _offset_transform(data: dict[str, Any]) -> Sim3:
    offset = np.asarray(data.get("lidar_offset", [0.0, 0.0, 0.0]), dtype=np.float64)
    return Sim3(1.0, np.eye(3), offset)


def load_transform(path: str | Path) -> Sim3:
    """``T_lidar_photo``: photo (SfM) frame → LiDAR (file) frame, from a registration.json
    (``T_target_source``) or a synthetic truth.json (``T_lidar_photo`` + ``lidar_offset``).

    Raises:
        InputError: missing or unreadable file, or neither format.
    """
    p = Path(path)
    data = read_json_object(p)
    try:
        if _is_truth(data):
            return _offset_transform(data) @ Sim3.from_dict(data["T_lidar_photo"])
        if "T_target_source" in data:
            return Sim3.from_dict(data["T_target_source"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(p, f"invalid transform: {exc}", field="T_target_source") from exc
    raise InputError(
        p,
        "holds no transform",
        field="T_target_source",
        expected="a registration.json (T_target_source) or a synthetic truth.json",
    )


def map_camera(view: CameraView, T_new_old: Sim3) -> CameraView:
    """The same camera with its world frame changed by the similarity ``T_new_old``.

    Depths of the mapped camera are in the new frame's units (``x_cam_new = s * x_cam_old``).
    """
    R_cam_new = view.R_cam_world @ T_new_old.R.T
    t_cam_new = T_new_old.scale * view.t_cam_world - R_cam_new @ T_new_old.t
    return CameraView(view.name, view.K, view.width, view.height, R_cam_new, t_cam_new)


@dataclass(frozen=True)
class CameraSet:
    """Calibrated views in the LiDAR frame and where their images are.

    Attributes:
        views: the cameras, world frame = the LiDAR (file) frame, metric depths.
        images: image path of each view (may not exist when only poses are needed).
        source: the file they were read from.
    """

    views: list[CameraView]
    images: list[Path]
    source: Path

    @property
    def centres(self) -> np.ndarray:
        """(C, 3) float64 camera centres in the LiDAR frame."""
        return np.array([v.centre_world for v in self.views]).reshape(-1, 3)


def load_cameras(
    path: str | Path, registration: str | Path | None = None, images_dir: str | Path | None = None
) -> CameraSet:
    """Cameras of a cameras.json (SfM frame, ``registration`` required; or the register
    stage's, already in the LiDAR frame) or a truth.json (lidar_local; mapped by
    ``lidar_offset``), in the LiDAR frame.

    Args:
        path: cameras.json or truth.json.
        registration: registration.json / truth.json mapping the SfM frame into the LiDAR frame.
        images_dir: folder of the photos (default: the file's ``images_dir`` or truth files).

    Raises:
        InputError: unreadable files, no cameras, or a cameras.json without a registration.
    """
    p = Path(path)
    data = read_json_object(p)
    try:
        if _is_truth(data):
            T = _offset_transform(data)
            raw = data["cameras"]
            base = Path(images_dir) if images_dir else p.parent / data["files"]["photos_dir"]
        elif data.get("frame") == "lidar":
            # Written by the register stage: the poses are already in the LiDAR frame.
            T = Sim3.identity()
            raw = data["cameras"]
            base = Path(images_dir) if images_dir else Path(str(data.get("images_dir", p.parent)))
        else:
            if registration is None:
                raise InputError(
                    p,
                    "cameras in the SfM frame need a registration to reach the LiDAR frame",
                    expected="a registration input (registration.json or truth.json)",
                )
            T = load_transform(registration)
            raw = data["cameras"]
            base = Path(images_dir) if images_dir else Path(str(data.get("images_dir", p.parent)))
        views = [map_camera(CameraView.from_dict(c), T) for c in raw]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(p, f"invalid camera record: {exc}", field="cameras") from exc
    if not views:
        raise InputError(p, "holds no cameras", field="cameras", expected="at least one camera")
    images = [base / v.name for v in views]
    return CameraSet(views=views, images=images, source=p)
