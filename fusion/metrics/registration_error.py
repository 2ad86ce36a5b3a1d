"""Errors of an estimated similarity against the true one."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from fusion.types import Sim3

if TYPE_CHECKING:
    from fusion.synth.truth import SceneTruth


@dataclass(frozen=True)
class TransformError:
    """How far ``T_est`` is from ``T_true`` (both mapping the same source into the same target).

    Attributes:
        rotation_deg: angle of ``R_trueᵀ R_est``.
        translation: distance between the images of the reference point under the two
            transforms, in target units (the reference point defaults to the source origin;
            pass the source cloud's centroid for a meaningful figure).
        scale_rel: |s_est / s_true − 1|.
    """

    rotation_deg: float
    translation: float
    scale_rel: float

    def to_dict(self) -> dict[str, float]:
        """JSON-ready form."""
        return dict(self.__dict__)


def transform_error(
    T_est: Sim3, T_true: Sim3, reference_point: ArrayLike = (0.0, 0.0, 0.0)
) -> TransformError:
    """Rotation, translation and relative scale errors of ``T_est`` against ``T_true``."""
    dR = T_true.R.T @ T_est.R
    angle = float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1.0, 1.0))))
    p = np.asarray(reference_point, dtype=np.float64).reshape(3)
    translation = float(np.linalg.norm(T_est.apply(p) - T_true.apply(p)))
    return TransformError(angle, translation, abs(T_est.scale / T_true.scale - 1.0))


def photo_truth(
    cameras_json: str | Path, truth: SceneTruth, frames_dir: str | Path | None = None
) -> Sim3:
    """``T_lidar_local_photo`` of a photo frame made by fusion's own SfM: the similarity taking
    the SfM camera centres onto the true ones (Umeyama), the way the MVS benchmarks move an
    SfM result into the ground-truth frame.

    SfM cameras are paired with the true ones by image name, or, for frames picked from the
    scene's video, through the frames' metadata beside their folder (frame ``i`` of the video
    shows photo ``i // video_frames_per_photo``); ``frames_dir``: that folder, when not the
    cameras file's ``images_dir``.

    Raises:
        InputError: unreadable cameras, or fewer than 3 cameras paired with the truth.
    """
    from fusion.atomic import read_json_object
    from fusion.errors import InputError
    from fusion.geometry import estimate_similarity
    from fusion.sfm.frames import frames_sidecar
    from fusion.types import CameraView

    p = Path(cameras_json)
    data = read_json_object(p)
    views = [CameraView.from_dict(c) for c in data.get("cameras", [])]
    true_views = truth.cameras
    index = {Path(str(c.name)).name: k for k, c in enumerate(true_views)}
    folder = frames_dir if frames_dir is not None else str(data.get("images_dir", p.parent))
    sidecar = frames_sidecar(Path(folder))
    if sidecar.is_file():
        per_photo = int(truth.data["spec"]["photos"].get("video_frames_per_photo", 1))
        frames = read_json_object(sidecar).get("frames", [])
        index.update({f["name"]: int(f["index"]) // per_photo for f in frames})
    pairs = [
        (v.centre_world, true_views[index[v.name]].centre_world)
        for v in views
        if v.name in index and index[v.name] < len(true_views)
    ]
    if len(pairs) < 3:
        raise InputError(
            p,
            f"{len(pairs)} cameras paired with the truth's",
            field="cameras",
            expected="at least 3 (by image name, or by video frame through the frames metadata)",
        )
    src, dst = (np.stack(x) for x in zip(*pairs, strict=True))
    return estimate_similarity(src, dst)
