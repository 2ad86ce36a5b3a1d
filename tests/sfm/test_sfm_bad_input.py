"""Bad input gives one clear error naming the folder or file, and no half-written output."""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fusion.cli import main
from fusion.errors import InputError, StageFailed
from fusion.sfm import SfmOptions, list_images, reconstruct


def _no_leftovers(parent: Path) -> list[str]:
    return [p.name for p in parent.iterdir() if p.name.startswith(".")]


def test_empty_folder(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="holds no images") as info:
        reconstruct(empty, tmp_path / "out", progress=False)
    assert str(empty) in str(info.value)
    assert not (tmp_path / "out").exists() and _no_leftovers(tmp_path) == []


def test_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        reconstruct(tmp_path / "nope", tmp_path / "out", progress=False)


def test_non_images_are_skipped_and_named(
    photos_with_junk: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING):
        infos = list_images(photos_with_junk)
    assert len(infos) == 16
    assert "notes.txt" in caplog.text and "broken.jpg" in caplog.text


def test_single_image(scene_dir: Path, tmp_path: Path) -> None:
    one = tmp_path / "one"
    one.mkdir()
    shutil.copy(scene_dir / "photos" / "IMG_0000.jpg", one)
    with pytest.raises(InputError, match=r"only one image \(IMG_0000.jpg\)"):
        reconstruct(one, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()


def test_absurd_image_size_is_refused_before_decoding(scene_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="480x360 pixels") as info:
        reconstruct(
            scene_dir / "photos",
            tmp_path / "out",
            SfmOptions(max_image_pixels=1000),
            progress=False,
        )
    assert "IMG_0000.jpg" in str(info.value)


def test_images_that_do_not_overlap(scene_dir: Path, tmp_path: Path) -> None:
    folder = tmp_path / "mixed"
    folder.mkdir()
    for i in range(6):  # six neighbours on the lower ring: they reconstruct
        shutil.copy(scene_dir / "photos" / f"IMG_{i:04d}.jpg", folder)
    rng = np.random.default_rng(0)
    for i in range(4):  # four unrelated noise images
        noise = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
        Image.fromarray(noise).save(folder / f"noise_{i}.jpg")
    with pytest.raises(StageFailed) as info:
        reconstruct(
            folder,
            tmp_path / "out",
            SfmOptions(camera_model="PINHOLE", min_registered_fraction=0.9),
            progress=False,
        )
    msg = str(info.value)
    assert "of 10 images" in msg and "noise_0.jpg" in msg and str(folder) in msg
    assert not (tmp_path / "out").exists() and _no_leftovers(tmp_path) == []


def test_nothing_overlaps(tmp_path: Path) -> None:
    folder = tmp_path / "noise"
    folder.mkdir()
    rng = np.random.default_rng(1)
    for i in range(3):
        Image.fromarray(rng.integers(0, 255, (200, 200, 3), dtype=np.uint8)).save(
            folder / f"n{i}.png"
        )
    with pytest.raises(StageFailed, match="registered 0 of 3 images"):
        reconstruct(folder, tmp_path / "out", progress=False)


def test_cli_exit_codes_and_messages(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["-q", "sfm", str(empty), "--out", str(tmp_path / "o")]) == 3
    assert f"fusion: error: {empty}: holds no images" in capsys.readouterr().err
    bad = tmp_path / "clip.mp4"
    bad.write_text("this is not a video")
    assert main(["-q", "frames", str(bad), "--out", str(tmp_path / "f")]) == 3
    err = capsys.readouterr().err
    assert str(bad) in err and "video" in err
    assert main(["-q", "frames", str(tmp_path / "missing.mp4"), "--out", str(tmp_path / "f")]) == 3
    assert main(["-q", "sfm", str(empty), "--out", "x", "--set", "matchng=exhaustive"]) == 2
    assert "did you mean 'matching'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and not (tmp_path / "f").exists()


def test_dense_is_its_own_stage_not_an_sfm_flag(capsys: pytest.CaptureFixture[str]) -> None:
    """The sfm stage no longer has a `dense` switch that fell back to the sparse cloud: dense
    clouds come from the `dense` stage, and the old key is refused, not ignored."""
    assert main(["-q", "sfm", "photos", "--out", "x", "--set", "dense=true"]) == 2
    assert "dense" in capsys.readouterr().err


def test_an_unrelated_output_folder_is_never_replaced(scene_dir: Path, tmp_path: Path) -> None:
    from fusion.errors import ConfigError

    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "thesis.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="refusing to replace"):
        reconstruct(scene_dir / "photos", precious, progress=False)
    assert (precious / "thesis.txt").read_text() == "keep me"
