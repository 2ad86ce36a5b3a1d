"""Options of frame picking and Structure-from-Motion (pydantic, unknown keys refused).

The stages and the CLI build these; the library functions take them as plain values.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from fusion.config import StrictModel


class FramesOptions(StrictModel):
    """How frames are picked from a video."""

    spacing_frames: int = Field(default=10, gt=0)
    """Window length in frames: one frame (the sharpest) is kept per window (10 at 30 fps =
    3 frames a second)."""
    min_motion: float = Field(default=0.01, ge=0)
    """A kept frame must have moved from the previous kept one by at least this median
    feature displacement, as a fraction of the image diagonal (drops near-duplicates)."""
    min_sharpness_ratio: float = Field(default=0.0, ge=0)
    """Drop a window's best frame when its sharpness is below this × the median sharpness of
    the windows so far (0 keeps every window)."""
    max_frames: int = Field(default=300, gt=1)
    """At most this many frames are written (evenly thinned when more were picked)."""
    analysis_size: int = Field(default=640, ge=64)
    """Sharpness and motion are measured on frames scaled to this longer side, pixels."""
    jpeg_quality: int = Field(default=95, ge=1, le=100)
    """JPEG quality of the written frames."""
    focal_length_35mm: float | None = Field(default=None, gt=0)
    """35 mm-equivalent focal length of the video's camera, mm, written to each frame's EXIF
    (unknown by default: SfM then estimates it)."""
    max_frame_pixels: int = Field(default=50_000_000, gt=0)
    """Refuse videos whose frames have more pixels than this (checked before decoding)."""


class SfmOptions(StrictModel):
    """How images become cameras and a sparse coloured cloud (pycolmap)."""

    downscale: float = Field(default=4.0, ge=1.0)
    """Features are extracted on images reduced by this factor (a trade-off: smaller images
    give fewer, less precise features in less time); see `min_image_size`."""
    min_image_size: int = Field(default=640, ge=64)
    """`downscale` never reduces the longer image side below this, pixels."""
    max_image_size: int | None = Field(default=None, gt=0)
    """Hard cap on the longer side used for features, pixels (unset: only `downscale`)."""
    num_threads: int = Field(default=-1, ge=-1)
    """CPU threads for extraction, matching and mapping (-1: all cores)."""
    max_num_features: int = Field(default=8192, gt=0)
    """Most SIFT features per image."""
    affine_shape: bool = False
    """Estimate affine SIFT feature shapes: about 1.5× the extraction time and somewhat more
    features to match and map; a little more robust to strong viewpoint changes (off by
    default: `robust_refinement_px` gives the accuracy at less cost; the README's SfM
    benchmark gives the figures)."""
    matching: Literal["auto", "exhaustive", "sequential", "spatial"] = "auto"
    """Pairs to match: `exhaustive` (every pair; photo sets), `sequential` (neighbours in name
    order plus loop-closure pairs; video frames), `spatial` (nearest GPS positions), `auto`:
    `sequential` for frames written by `fusion frames`, `spatial` when every image has GPS and
    there are more than `exhaustive_max_images`, else `exhaustive`."""
    exhaustive_max_images: int = Field(default=150, gt=1)
    """`auto` matching uses exhaustive matching up to this many images."""
    sequential_overlap: int = Field(default=10, gt=0)
    """`sequential`: each image is matched with this many following images."""
    loop_closure_stride: int = Field(default=5, ge=0)
    """`sequential`: every n-th image is also matched with every other n-th image (closes
    loops without a vocabulary tree; 0 turns it off)."""
    spatial_neighbours: int = Field(default=20, gt=0)
    """`spatial`: each image is matched with this many nearest images by GPS position."""
    robust_refinement_px: float | None = Field(default=1.0, gt=0)
    """After mapping, bundle-adjust once more with a Cauchy loss of this scale on the
    reprojection errors, pixels: observations that are still off get little weight, which
    steadies the poses (unset: the mapper's least-squares result is kept)."""
    mapper: Literal["incremental", "global"] = "incremental"
    """`incremental` (COLMAP) or `global` (GLOMAP) mapping."""
    camera_model: Literal["SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"] = (
        "SIMPLE_RADIAL"
    )
    """COLMAP camera model of the intrinsics to estimate."""
    shared_camera: bool | None = None
    """One camera for all images (video frames, one phone). Unset: shared when every image has
    the same size and EXIF camera and focal length."""
    min_registered_fraction: float = Field(default=0.5, gt=0, le=1)
    """Fail (naming the images left out) when fewer images than this share register."""
    seed: int | None = None
    """Random seed of the mapper (unset: the run's seed)."""
    gps_alignment: bool = True
    """When the images carry EXIF GPS, move and scale the model onto the GPS positions (local
    east-north-up metres about the first image, or `target_crs`)."""
    target_crs: str | None = None
    """CRS for GPS alignment, e.g. `EPSG:32632` or a LAS file whose header has the CRS
    (unset: local east-north-up metres)."""
    max_image_pixels: int = Field(default=100_000_000, gt=0)
    """Refuse images whose header claims more pixels than this (checked before decoding)."""
