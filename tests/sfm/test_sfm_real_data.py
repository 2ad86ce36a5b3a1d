"""SfM on the real public photo sets in ../shared/data (skipped when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from fusion.sfm import SfmOptions, load_cameras, reconstruct
from fusion.sfm.evaluate import centre_errors, read_strecha_cameras

pytestmark = pytest.mark.slow


def _folder(shared_data: Path, name: str) -> Path:
    folder = shared_data / name
    if not folder.is_dir():
        pytest.skip(f"{folder} is not present")
    return folder


def test_fountain_p11_all_registered_and_accurate(shared_data: Path, tmp_path: Path) -> None:
    folder = _folder(shared_data, "sfm_strecha_fountain_P11")
    out = reconstruct(folder / "images", tmp_path / "sfm", SfmOptions(), progress=False)
    assert out.summary["images_given"] == 11  # K.txt is skipped
    assert out.summary["images_registered"] == 11
    assert out.summary["feature_image_size_px"] == 768  # 4× reduction of 3072 px
    ce = centre_errors(load_cameras(out.cameras), read_strecha_cameras(folder / "gt_dense_cameras"))
    # plain pycolmap at 768 px gives about 6 mm (0.04 % of the 14.8 m camera extent)
    assert ce.median < 0.0065, ce.median
    assert ce.median_relative < 0.0005


def test_sceaux_castle_all_registered(shared_data: Path, tmp_path: Path) -> None:
    folder = _folder(shared_data, "sfm_sceaux_castle")
    out = reconstruct(folder / "images", tmp_path / "sfm", SfmOptions(), progress=False)
    assert out.summary["images_given"] == 11
    assert out.summary["images_registered"] == 11
