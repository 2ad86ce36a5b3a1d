"""Bad SfM folders and images: a clear InputError naming the file, nothing written."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from dense_scenes import plane_views, write_text_model

from fusion.dense import DenseOptions, run_dense
from fusion.errors import InputError

FAST = DenseOptions(num_depths=16, refine_passes=1, pyramid_levels=0)


def _fails(sfm: Path, out: Path, **kw: object) -> InputError:
    with pytest.raises(InputError) as info:
        run_dense(sfm, out, FAST, progress=False, **kw)  # type: ignore[arg-type]
    assert not out.exists()
    assert info.value.exit_code == 3
    return info.value


def test_folder_without_images(tiny_sfm: Path, tmp_path: Path) -> None:
    shutil.rmtree(tmp_path / "images")
    err = _fails(tiny_sfm, tmp_path / "out")
    assert "view_0.png" in str(err) and "missing" in str(err)


def test_not_an_sfm_folder(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    err = _fails(tmp_path / "empty", tmp_path / "out")
    assert "empty" in str(err) and "sparse" in str(err)


def test_image_of_another_size(tiny_sfm: Path, tmp_path: Path) -> None:
    img = cv2.imread(str(tmp_path / "images" / "view_1.png"))
    cv2.imwrite(str(tmp_path / "images" / "view_1.png"), cv2.resize(img, (80, 60)))
    err = _fails(tiny_sfm, tmp_path / "out")
    assert "view_1.png" in str(err) and "80×60" in str(err)


def test_image_replaced_by_another_of_the_same_size(tiny_sfm: Path, tmp_path: Path) -> None:
    path = tmp_path / "images" / "view_2.png"
    img = cv2.imread(str(path))
    cv2.imwrite(str(path), np.ascontiguousarray(img[::-1, ::-1]))  # another picture, same size
    err = _fails(tiny_sfm, tmp_path / "out")
    assert "view_2.png" in str(err) and "changed since the SfM" in str(err)


def _model_folder(tmp_path: Path, n_views: int, model: str) -> Path:
    """An SfM folder whose sparse/ is a text model (cameras.json copied from a valid one)."""
    views, _, normal, offset = plane_views(max(n_views, 2))
    sfm = tmp_path / "bad_sfm"
    points = np.array([normal * offset]) + np.random.default_rng(0).normal(0, 0.3, (50, 3))
    write_text_model(
        sfm / "sparse",
        views[:n_views],
        [f"view_{i}.png" for i in range(n_views)],
        points,
        model=model,
    )
    (sfm / "cameras.json").write_text('{"images_dir": "%s", "cameras": []}' % (tmp_path / "images"))
    return sfm


def test_unsupported_camera_model(tiny_sfm: Path, tmp_path: Path) -> None:
    sfm = _model_folder(tmp_path, 3, "OPENCV_FISHEYE")
    err = _fails(sfm, tmp_path / "out")
    assert "cameras.txt" in str(err) and "OPENCV_FISHEYE" in str(err)


def test_fewer_than_two_registered_images(tiny_sfm: Path, tmp_path: Path) -> None:
    sfm = _model_folder(tmp_path, 1, "PINHOLE")
    err = _fails(sfm, tmp_path / "out")
    assert "sparse" in str(err) and "at least 2 registered images" in str(err)
