"""The SfM result a dense reconstruction starts from, checked: model, cameras, images.

An SfM folder is what the ``sfm`` stage writes (``sparse/``, ``cameras.json``,
``sfm_summary.json``); its images are found through ``cameras.json``'s ``images_dir`` unless
given. Checks (each an :class:`~fusion.errors.InputError` naming the file): the folder and its
model exist, camera models are pinhole or a supported distortion, at least two images are
registered, every image is where the SfM found it, with the size the SfM recorded, and with the
content it saw (the sparse points' colours agree with the image at their observations).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from fusion.errors import InputError
from fusion.io.colmap import ColmapCameraView, is_colmap_model, read_colmap_cameras
from fusion.optional import optional_import
from fusion.sfm.export import colmap_to_view
from fusion.types import F64, CameraView

log = logging.getLogger(__name__)

MIN_CONTENT_CORRELATION = 0.3
"""Images whose pixels at the SfM's observations correlate less than this with the sparse
points' colours are taken for other images than the SfM saw."""
_MIN_CHECK_OBSERVATIONS = 30


@dataclass
class SfmScene:
    """A registered SfM model with its images.

    Attributes:
        folder: the SfM folder.
        model_dir: its COLMAP model folder.
        images_dir: the folder holding the images.
        views: one camera per registered image (fusion's pixel convention, SfM frame).
        distortion: per view, OpenCV distortion coefficients (k1, k2, p1, p2).
        points: (P, 3) sparse points in the SfM frame.
        observations: per view, the indices into ``points`` of the points it observes.
    """

    folder: Path
    model_dir: Path
    images_dir: Path
    views: list[CameraView]
    distortion: list[F64]
    points: F64
    observations: list[np.ndarray]

    def image_path(self, i: int) -> Path:
        """The file of view ``i``."""
        return self.images_dir / self.views[i].name


def find_model(sfm_dir: Path) -> tuple[Path, Path]:
    """(SfM folder, model folder) of a path to an sfm stage's output, its ``sfm/`` folder or
    its ``sparse/`` model."""
    for folder in (sfm_dir, sfm_dir / "sfm", sfm_dir.parent):
        if is_colmap_model(folder / "sparse") and (folder / "cameras.json").is_file():
            return folder, folder / "sparse"
    if not sfm_dir.exists():
        raise InputError(sfm_dir, "does not exist", expected="an SfM folder")
    raise InputError(
        sfm_dir,
        "no sparse/ COLMAP model with cameras.json beside it",
        field="sparse",
        expected="the folder the sfm stage writes (sparse/, cameras.json)",
    )


def _opencv_distortion(view: CameraView) -> F64:
    """OpenCV's (k1, k2, p1, p2) of a COLMAP view's distortion parameters."""
    d = list(view.distortion) if isinstance(view, ColmapCameraView) else []
    model = view.model if isinstance(view, ColmapCameraView) else "PINHOLE"
    if model in ("SIMPLE_RADIAL",):
        return np.array([d[0], 0.0, 0.0, 0.0])
    if model == "RADIAL":
        return np.array([d[0], d[1], 0.0, 0.0])
    if model == "OPENCV":
        return np.array(d[:4], dtype=np.float64)
    return np.zeros(4)


def _read_images_dir(folder: Path, images_dir: Path | None) -> Path:
    if images_dir is not None:
        return images_dir
    path = folder / "cameras.json"
    try:
        data: dict[str, Any] = json.loads(path.read_text())
        return Path(data["images_dir"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(path, f"cannot read images_dir: {exc}", field="images_dir") from exc


def _tracks(model_dir: Path, views: list[CameraView]) -> tuple[F64, list[np.ndarray], Any]:
    """Sparse points, per-view observed point indices, and the pycolmap reconstruction."""
    pycolmap = optional_import("pycolmap", "sfm", "dense reconstruction")
    rec = pycolmap.Reconstruction(str(model_dir))
    ids = list(rec.points3D.keys())
    index = {pid: i for i, pid in enumerate(ids)}
    points = np.array([rec.points3D[p].xyz for p in ids], dtype=np.float64).reshape(-1, 3)
    by_image: dict[int, list[int]] = {}
    for pid in ids:
        for el in rec.points3D[pid].track.elements:
            by_image.setdefault(int(el.image_id), []).append(index[pid])
    obs = []
    for v in views:
        image_id = v.image_id if isinstance(v, ColmapCameraView) else -1
        obs.append(np.unique(np.array(by_image.get(image_id, []), dtype=np.int64)))
    return points, obs, rec


def load_sfm(sfm_dir: str | Path, images_dir: str | Path | None = None) -> SfmScene:
    """Read and check an SfM folder (see the module docstring).

    Raises:
        InputError: a missing model, cameras.json or image, an unsupported camera model, fewer
            than two registered images, or an image changed since the SfM.
    """
    folder, model_dir = find_model(Path(sfm_dir))
    colmap_views = read_colmap_cameras(model_dir)
    if len(colmap_views) < 2:
        raise InputError(
            model_dir,
            f"only {len(colmap_views)} registered image(s)",
            field="images",
            expected="at least 2 registered images",
        )
    views: list[CameraView] = []
    for v in colmap_views:
        cv = CameraView.from_dict(colmap_to_view(v))
        views.append(
            ColmapCameraView(
                name=cv.name,
                K=cv.K,
                width=cv.width,
                height=cv.height,
                R_cam_world=cv.R_cam_world,
                t_cam_world=cv.t_cam_world,
                model=v.model if isinstance(v, ColmapCameraView) else "PINHOLE",
                distortion=v.distortion if isinstance(v, ColmapCameraView) else (),
                camera_id=v.camera_id if isinstance(v, ColmapCameraView) else 0,
                image_id=v.image_id if isinstance(v, ColmapCameraView) else 0,
            )
        )
    imgs = _read_images_dir(folder, Path(images_dir) if images_dir is not None else None)
    points, obs, rec = _tracks(model_dir, views)
    scene = SfmScene(
        folder, model_dir, imgs, views, [_opencv_distortion(v) for v in views], points, obs
    )
    check_images(scene, rec)
    return scene


def read_image(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB image, or InputError naming the file."""
    if not path.is_file():
        raise InputError(
            path, "image missing (moved since the SfM?)", expected="the image the SfM used"
        )
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(path, "not a readable image")
    return np.ascontiguousarray(bgr[:, :, ::-1])


def check_images(scene: SfmScene, rec: Any) -> None:
    """Every view's image exists, has the SfM camera's size and agrees with the sparse points'
    colours at the SfM's observations (a different photo under the same name does not)."""
    by_name = {rec.images[i].name: rec.images[i] for i in rec.reg_image_ids()}
    for i, view in enumerate(scene.views):
        path = scene.image_path(i)
        rgb = read_image(path)
        h, w = rgb.shape[:2]
        if (w, h) != (view.width, view.height):
            raise InputError(
                path,
                f"image is {w}×{h} px but the SfM camera is {view.width}×{view.height} px "
                "(the image changed since the SfM)",
                expected=f"{view.width}×{view.height} px",
            )
        image = by_name.get(view.name)
        if image is None:
            continue
        r = _content_correlation(rgb, image, rec)
        if r is not None and r < MIN_CONTENT_CORRELATION:
            raise InputError(
                path,
                f"pixels at the SfM's observations correlate {r:.2f} with the sparse points' "
                "colours (the image changed since the SfM)",
                expected=f"a correlation of at least {MIN_CONTENT_CORRELATION}",
            )


def _content_correlation(rgb: np.ndarray, image: Any, rec: Any) -> float | None:
    """Pearson correlation of grey values: image at observed keypoints vs their 3D points."""
    xy, grey3d = [], []
    for p in image.points2D:
        if p.has_point3D():
            xy.append(p.xy)
            grey3d.append(float(np.mean(rec.points3D[p.point3D_id].color)))
    if len(xy) < _MIN_CHECK_OBSERVATIONS:
        return None
    uv = np.round(np.asarray(xy) - 0.5).astype(np.int64)
    h, w = rgb.shape[:2]
    uv[:, 0] = np.clip(uv[:, 0], 0, w - 1)
    uv[:, 1] = np.clip(uv[:, 1], 0, h - 1)
    g_img = rgb[uv[:, 1], uv[:, 0]].astype(np.float64).mean(axis=1)
    g_pts = np.asarray(grey3d)
    if g_img.std() < 1e-6 or g_pts.std() < 1e-6:
        return None
    return float(np.corrcoef(g_img, g_pts)[0, 1])
