"""Shared SfM fixtures: one small synthetic scene with rendered photos, reconstructed once."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from fusion.sfm import SfmOptions, SfmResult, reconstruct
from fusion.synth import SceneSpec, generate_scene

PHOTOS = {"count": 16, "width": 480, "height": 360}
"""16 photos (two rings of 8) at 480×360 register reliably in about 10 s on 2 cores."""


@pytest.fixture(scope="session")
def scene_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synthetic scene with 16 small photos (coarse LiDAR: it is not used here)."""
    out = tmp_path_factory.mktemp("sfm_scene")
    spec = SceneSpec.model_validate(
        {
            "seed": 1,
            "lidar": {"angular_resolution_deg": 3.0},
            "photo_cloud": {"points": 1000},
            "photos": PHOTOS,
        }
    )
    generate_scene(spec, out, progress=False)
    return out


@pytest.fixture(scope="session")
def photos_with_junk(scene_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The scene's photos plus a text file and a corrupt JPEG (both must be skipped)."""
    folder = tmp_path_factory.mktemp("photos_with_junk") / "photos"
    shutil.copytree(scene_dir / "photos", folder)
    (folder / "notes.txt").write_text("not an image\n")
    (folder / "broken.jpg").write_bytes(b"\xff\xd8\xff garbage")
    return folder


@pytest.fixture(scope="session")
def sfm_result(photos_with_junk: Path, tmp_path_factory: pytest.TempPathFactory) -> SfmResult:
    """SfM of the synthetic photos (ideal pinhole renders: PINHOLE model)."""
    out = tmp_path_factory.mktemp("sfm_out") / "sfm"
    return reconstruct(
        photos_with_junk, out, SfmOptions(camera_model="PINHOLE"), seed=0, progress=False
    )
