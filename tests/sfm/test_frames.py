"""Frames from a video: the sharp frame of each window is picked, duplicates dropped, and the
picked frames register (frames + sfm stages run as a pipeline)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import cv2
import numpy as np
import pytest

from fusion.errors import InputError
from fusion.pipeline import execute, plan_run
from fusion.sfm import FramesOptions, extract_frames
from fusion.sfm.reconstruct import sequential_pairs

REPEAT = 3
"""Each rendered photo becomes 3 video frames: 2 blurred on purpose and 1 sharp."""


def _write_video(path: Path, frames: list[np.ndarray], fps: float = 30.0) -> None:
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()


@pytest.fixture(scope="module")
def blurred_video(
    scene_dir: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, list[int]]:
    """A video of the scene's photos in ring order, each photo as 3 frames of which one
    (at a random place in its window) is sharp; returns the file and the sharp frame numbers."""
    rng = np.random.default_rng(5)
    frames: list[np.ndarray] = []
    sharp: list[int] = []
    for photo in sorted((scene_dir / "photos").glob("*.jpg")):
        img = cv2.imread(str(photo))
        k = int(rng.integers(REPEAT))
        for j in range(REPEAT):
            if j == k:
                sharp.append(len(frames))
                frames.append(img)
            else:
                sigma = float(rng.uniform(2.0, 4.0))
                frames.append(cv2.GaussianBlur(img, (0, 0), sigma))
    path = tmp_path_factory.mktemp("video") / "walk.avi"
    _write_video(path, frames)
    return path, sharp


def test_sharp_frames_are_picked(blurred_video: tuple[Path, list[int]], tmp_path: Path) -> None:
    video, sharp = blurred_video
    out = extract_frames(
        video, tmp_path / "frames", FramesOptions(spacing_frames=REPEAT), progress=False
    )
    assert out.indices == sharp
    meta = json.loads((tmp_path / "frames.frames.json").read_text())
    assert meta["frames_written"] == len(sharp) and meta["source"] == "fusion frames"
    assert out.summary_path == tmp_path / "frames.frames.json"
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == sorted(out.frames)


def test_focal_length_goes_into_exif(blurred_video: tuple[Path, list[int]], tmp_path: Path) -> None:
    from fusion.sfm import list_images

    video, _ = blurred_video
    opts = FramesOptions(spacing_frames=REPEAT, max_frames=4, focal_length_35mm=28)
    out = extract_frames(video, tmp_path / "frames", opts, progress=False)
    assert len(out.frames) == 4  # capped
    infos = list_images(tmp_path / "frames")
    assert infos[0].focal_35mm == 28 and infos[0].camera.startswith("fusion frames")
    assert infos[0].focal_px == pytest.approx(28 / 36 * 480)


def test_still_video_is_all_duplicates(scene_dir: Path, tmp_path: Path) -> None:
    img = cv2.imread(str(scene_dir / "photos" / "IMG_0000.jpg"))
    video = tmp_path / "still.avi"
    _write_video(video, [img] * 30)
    with pytest.raises(InputError, match="only 1 usable frame") as info:
        extract_frames(video, tmp_path / "frames", FramesOptions(spacing_frames=3), progress=False)
    assert str(video) in str(info.value)
    assert not (tmp_path / "frames").exists()


def test_unreadable_video(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00" * 1000)
    with pytest.raises(InputError, match="cannot be opened as a video"):
        extract_frames(bad, tmp_path / "frames", progress=False)


def test_sequential_pairs_close_loops() -> None:
    names = [f"f{i}" for i in range(12)]
    pairs = sequential_pairs(names, overlap=2, loop_stride=5)
    assert ("f0", "f1") in pairs and ("f0", "f2") in pairs and ("f0", "f3") not in pairs
    assert ("f0", "f10") in pairs and ("f5", "f10") in pairs  # loop closure
    assert len(pairs) == len(set(pairs))


def test_frames_and_sfm_stages_register_the_video(
    blurred_video: tuple[Path, list[int]], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    video, sharp = blurred_video
    config = {
        "name": "video",
        "stages": {
            "frames": {"spacing_frames": REPEAT, "inputs": {"video": str(video)}},
            "sfm": {"camera_model": "PINHOLE"},
        },
    }
    with caplog.at_level(logging.WARNING):
        result = execute(plan_run(config), tmp_path / "run", progress=False)
    assert "not readable images" not in caplog.text
    photos = tmp_path / "run" / "frames" / "photos"
    assert {p.suffix for p in photos.iterdir()} == {".jpg"}  # the metadata lies beside them
    assert (tmp_path / "run" / "frames" / "photos.frames.json").is_file()
    sfm = next(r for r in result.records if r.name == "sfm")
    assert sfm.metrics["images_given"] == len(sharp)
    assert sfm.metrics["images_registered"] == len(sharp)
    summary = json.loads((tmp_path / "run" / "sfm" / sfm.artefacts["sfm_summary"]).read_text())
    assert summary["matching"] == "sequential" and summary["shared_camera"] is True
    assert summary["cameras"] == 1
