"""A tiny SfM folder (4 views of a textured plane), built once per session."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from dense_scenes import make_sfm_folder


@pytest.fixture(scope="session")
def _tiny_sfm_master(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_sfm_folder(tmp_path_factory.mktemp("dense_sfm"))


@pytest.fixture
def tiny_sfm(_tiny_sfm_master: Path, tmp_path: Path) -> Path:
    """A private copy of the tiny SfM folder and its images (tests may damage it):
    ``tmp_path/sfm`` with ``tmp_path/images``; cameras.json points at the copy's images."""
    root = _tiny_sfm_master.parent
    shutil.copytree(root / "images", tmp_path / "images")
    shutil.copytree(root / "sfm", tmp_path / "sfm")
    cams = tmp_path / "sfm" / "cameras.json"
    cams.write_text(cams.read_text().replace(str(root / "images"), str(tmp_path / "images")))
    return tmp_path / "sfm"
