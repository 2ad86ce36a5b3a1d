"""Pick frames of a video for SfM: the sharpest per window, no near-duplicates, capped count.

The video is decoded once with OpenCV. Frames are grouped into windows of ``spacing_frames``;
in each window the frame with the highest sharpness (variance of the Laplacian of the grey
frame scaled to ``analysis_size``) is the candidate. A candidate is dropped when it has moved
too little from the previous kept frame (median displacement of tracked corners, as a share of
the image diagonal). The kept frames are written as JPEGs with EXIF (make "fusion frames",
source video, frame time, and the focal length when it is known); their metadata goes into
``<folder>.frames.json`` beside the folder, so the folder holds only images.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fusion.atomic import atomic_folder, write_json_atomic
from fusion.errors import InputError
from fusion.progress import track
from fusion.sfm.options import FramesOptions

log = logging.getLogger(__name__)


def frames_sidecar(frames_dir: str | Path) -> Path:
    """The metadata file of a folder of picked frames: ``<folder>.frames.json`` beside it
    (inside, it would be a non-image among the photos that SfM reads)."""
    folder = Path(frames_dir)
    return folder.with_name(f"{folder.name}.frames.json")


@dataclass
class Candidate:
    """The best frame of one window.

    Attributes:
        index: frame number in the video (0-based).
        sharpness: variance of the Laplacian of the scaled grey frame.
        image: the frame, (H, W, 3) uint8 BGR at full resolution (emptied once written).
        grey: the scaled grey frame used for analysis, (h, w) uint8.
    """

    index: int
    sharpness: float
    image: np.ndarray
    grey: np.ndarray


@dataclass
class FramesResult:
    """What :func:`extract_frames` wrote.

    Attributes:
        out_dir: the folder of frames.
        summary_path: the metadata file beside it (:func:`frames_sidecar`).
        frames: file names written, in video order.
        indices: their frame numbers in the video.
        sharpness: their sharpness values.
        summary: the content of the metadata file.
    """

    out_dir: Path
    summary_path: Path
    frames: list[str]
    indices: list[int]
    sharpness: list[float]
    summary: dict[str, Any] = field(default_factory=dict)


def sharpness(grey: np.ndarray) -> float:
    """Variance of the Laplacian of a grey image (higher = sharper)."""
    import cv2

    return float(cv2.Laplacian(grey, cv2.CV_64F).var())


def motion(a: np.ndarray, b: np.ndarray) -> float:
    """Median displacement of corners tracked from grey frame ``a`` to ``b`` (same size), as a
    share of the image diagonal; 1.0 when nothing can be tracked (counts as moved)."""
    import cv2

    pts = cv2.goodFeaturesToTrack(a, maxCorners=300, qualityLevel=0.01, minDistance=7)
    if pts is None or len(pts) < 8:
        return 1.0
    nxt, status, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None)
    ok = status.reshape(-1) == 1
    if ok.sum() < 8:
        return 1.0
    d = np.linalg.norm((nxt - pts).reshape(-1, 2)[ok], axis=1)
    return float(np.median(d) / np.hypot(*a.shape[:2]))


def _open(video: Path, opts: FramesOptions) -> tuple[Any, int, float, int, int]:
    import cv2

    if not video.is_file():
        raise InputError(video, "video file does not exist" if not video.exists() else "not a file")
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise InputError(video, "cannot be opened as a video", expected="a video OpenCV can decode")
    width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
    height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0
    count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    if width <= 0 or height <= 0:
        cap.release()
        raise InputError(video, "has no video stream with a frame size", expected="a video")
    if width * height > opts.max_frame_pixels:
        cap.release()
        raise InputError(
            video,
            f"frames are {width}x{height} pixels",
            field="frame size",
            expected=f"at most {opts.max_frame_pixels:,} pixels (max_frame_pixels)",
        )
    return cap, count, fps, width, height


def _decode(cap: Any, count: int, progress: bool) -> Iterator[tuple[int, np.ndarray]]:
    def frames() -> Iterator[tuple[int, np.ndarray]]:
        i = 0
        while True:
            ok, frame = cap.read()
            if not ok or frame is None:
                return
            yield i, frame
            i += 1

    if not progress:
        return frames()
    return track(frames(), desc="frames", total=count if count > 0 else None, unit="frame")


def best_per_window(
    frames: Iterator[tuple[int, np.ndarray]], opts: FramesOptions
) -> Iterator[Candidate]:
    """The sharpest frame of each window of ``spacing_frames`` consecutive frames, in order
    (only one window's best frame is held in memory)."""
    import cv2

    current: Candidate | None = None
    window = -1
    for i, frame in frames:
        h, w = frame.shape[:2]
        s = opts.analysis_size / max(h, w)
        grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        if s < 1:
            grey = cv2.resize(grey, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA)
        sharp = sharpness(grey)
        if i // opts.spacing_frames != window:
            if current is not None:
                yield current
            window, current = i // opts.spacing_frames, None
        if current is None or sharp > current.sharpness:
            current = Candidate(i, sharp, frame, grey)
    if current is not None:
        yield current


def keep_frames(candidates: Iterator[Candidate], opts: FramesOptions) -> Iterator[Candidate]:
    """Drop near-duplicates (too little motion from the previous kept frame) and, with
    ``min_sharpness_ratio``, windows much blurrier than the median window so far."""
    seen: list[float] = []
    last: Candidate | None = None
    for c in candidates:
        seen.append(c.sharpness)
        if opts.min_sharpness_ratio > 0 and c.sharpness < opts.min_sharpness_ratio * float(
            np.median(seen)
        ):
            log.debug("frame %d: too blurred (%.1f), dropped", c.index, c.sharpness)
            continue
        if last is not None and motion(last.grey, c.grey) < opts.min_motion:
            log.debug("frame %d: too little motion, dropped", c.index)
            continue
        last = c
        yield c


def thin(n: int, cap: int) -> list[int]:
    """Indices of at most ``cap`` of ``n`` items, evenly spread, first and last kept."""
    if n <= cap:
        return list(range(n))
    return sorted({int(i) for i in np.round(np.linspace(0, n - 1, cap))})


def _exif(video: Path, index: int, fps: float, opts: FramesOptions) -> bytes:
    from PIL import Image

    exif = Image.Exif()
    exif[0x010F] = "fusion frames"  # Make
    exif[0x0110] = video.name[:60]  # Model: the source video
    exif[0x010E] = f"{video.name} frame {index} t={index / fps:.3f}s"  # ImageDescription
    if opts.focal_length_35mm is not None:
        sub = exif.get_ifd(0x8769)
        sub[0xA405] = round(opts.focal_length_35mm)  # FocalLengthIn35mmFilm
    return exif.tobytes()


def extract_frames(
    video: str | Path,
    out_dir: str | Path,
    options: FramesOptions | None = None,
    *,
    progress: bool = True,
) -> FramesResult:
    """Decode ``video`` and write the picked frames as ``frame_NNNNNN.jpg`` into ``out_dir``.

    The metadata (source, fps, size, the picked frame numbers and their sharpness) goes into
    :func:`frames_sidecar` beside ``out_dir``, written after the folder is complete; an
    existing ``out_dir`` is replaced only when it is empty or has that file beside it.

    Raises:
        InputError: the video is missing, cannot be decoded, has absurdly large frames, or
            yields fewer than 2 frames.
    """
    from PIL import Image

    opts = options or FramesOptions()
    video = Path(video)
    cap, count, fps, width, height = _open(video, opts)
    final = Path(out_dir)
    written: list[tuple[str, Candidate]] = []
    windows = 0
    try:
        with atomic_folder(final, frames_sidecar(final)) as tmp:

            def counted() -> Iterator[Candidate]:
                nonlocal windows
                for c in best_per_window(_decode(cap, count, progress), opts):
                    windows += 1
                    yield c

            for c in keep_frames(counted(), opts):
                name = f"frame_{c.index:06d}.jpg"
                Image.fromarray(np.ascontiguousarray(c.image[:, :, ::-1])).save(
                    tmp / name, quality=opts.jpeg_quality, exif=_exif(video, c.index, fps, opts)
                )
                c.image = c.image[:0]  # the pixels are on disk; keep only the analysis frame
                written.append((name, c))
            if windows == 0:
                raise InputError(
                    video, "no frame could be decoded", expected="a readable video stream"
                )
            keep = set(thin(len(written), opts.max_frames))
            for j, (name, _) in enumerate(written):
                if j not in keep:
                    (tmp / name).unlink()
            written = [w for j, w in enumerate(written) if j in keep]
            if len(written) < 2:
                raise InputError(
                    video,
                    f"only {len(written)} usable frame(s) after dropping near-duplicates",
                    expected="a video that moves around the subject",
                )
            summary = {
                "source": "fusion frames",
                "video": str(video),
                "fps": fps,
                "width": width,
                "height": height,
                "frames_in_header": count,
                "windows": windows,
                "frames_written": len(written),
                "frames": [
                    {"name": n, "index": c.index, "time_s": c.index / fps, "sharpness": c.sharpness}
                    for n, c in written
                ],
                "options": opts.model_dump(mode="json"),
            }
    finally:
        cap.release()
    write_json_atomic(frames_sidecar(final), summary)
    log.info("%s: wrote %d frames (%d windows) to %s", video, len(written), windows, final)
    return FramesResult(
        out_dir=final,
        summary_path=frames_sidecar(final),
        frames=[n for n, _ in written],
        indices=[c.index for _, c in written],
        sharpness=[c.sharpness for _, c in written],
        summary=summary,
    )
