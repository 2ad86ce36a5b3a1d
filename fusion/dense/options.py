"""Options of the dense (multi-view stereo) step; the ``dense`` stage's config extends them."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from fusion.config import StrictModel


class DenseOptions(StrictModel):
    """How depth maps are estimated, filtered and fused into one cloud."""

    path: Literal["cpu", "cuda"] = "cpu"
    """`cpu`: fusion's plane sweep + surface-following refinement (numpy/OpenCV); `cuda`:
    pycolmap's PatchMatch stereo and stereo fusion, which needs pycolmap built with CUDA (an
    error otherwise: the path is never switched silently)."""
    max_image_size: int = Field(default=800, ge=64)
    """Largest image side in pixels at which depth is estimated (larger images are scaled
    down; smaller ones are kept)."""
    downscale: float = Field(default=1.0, ge=1.0)
    """Extra downscale factor applied after `max_image_size` (2 halves each side)."""
    num_source_views: int = Field(default=6, ge=1)
    """Source views per reference image, chosen from the sparse model by shared points,
    triangulation angle and distance."""
    best_k: int = Field(default=3, ge=1)
    """The matching cost of a depth hypothesis is the mean over the best this-many source
    views (the others may be occluded)."""
    min_triangulation_angle_deg: float = Field(default=3.0, ge=0.0)
    """Source views whose median triangulation angle with the reference over their shared
    points is below this are not used (too short a baseline to give depth)."""
    num_depths: int = Field(default=96, ge=8)
    """Depth hypotheses per plane family, uniform in inverse depth."""
    depth_margin: float = Field(default=0.25, ge=0.0)
    """The depth range is the 1st..99th percentile of the sparse points' depths in the
    reference image widened by this fraction of its extent on each side."""
    plane_families: Literal["fronto", "fronto+dominant"] = "fronto+dominant"
    """Plane normals swept: `fronto` (fronto-parallel only) or `fronto+dominant`, which adds
    `num_plane_offsets` planes parallel to the sparse cloud's dominant plane (typically the
    floor, seen at grazing angles, where fronto-parallel windows match badly)."""
    num_plane_offsets: int = Field(default=32, ge=2)
    """Planes of the dominant plane's family (`fronto+dominant`), evenly spaced over the
    offsets of the sparse points it sees (the refinement that follows searches between them)."""
    window_px: int = Field(default=7, ge=3)
    """Side of the square NCC matching window in pixels (odd)."""
    pyramid_levels: int = Field(default=2, ge=0, le=4)
    """The plane sweep runs on images 2**this times smaller; each finer level then refines
    the upsampled depth map (more levels: faster, but thin parts may be lost)."""
    refine_steps: int = Field(default=3, ge=1)
    """Refinement searches ±this many steps in inverse depth around each pixel's depth (a step
    is half the previous pass's); at full size `full_size_steps` when there is a pyramid."""
    refine_passes: int = Field(default=1, ge=1)
    """Refinement passes at each finer level (the windows follow the smoothed depth map of
    the previous pass, so slanted surfaces match)."""
    full_size_passes: int = Field(default=1, ge=1)
    """Refinement passes at full size, when the sweep runs on a smaller level (one costs about
    as much as the sweep and all the passes below it together)."""
    full_size_steps: int = Field(default=3, ge=1)
    """Refinement at full size searches ±this many steps (each pass half the previous one's
    step, as below)."""
    max_cost: float = Field(default=0.6, gt=0.0, le=2.0)
    """Pixels whose matching cost (1 − NCC, 0..2) stays above this get no depth."""
    min_consistent_views: int = Field(default=2, ge=1)
    """A pixel's depth is kept when at least this many other views agree with it (so every
    kept point is seen consistently in this-many + 1 views)."""
    max_reprojection_error_px: float = Field(default=2.0, gt=0.0)
    """Geometric consistency: the largest forward-backward reprojection error in pixels."""
    max_relative_depth_error: float = Field(default=0.01, gt=0.0)
    """Geometric consistency: the largest relative depth difference between views."""
    max_normal_angle_deg: float = Field(default=60.0, gt=0.0, le=180.0)
    """Fusion: a source pixel joins a point only when its normal is within this angle."""
    free_space_margin: float = Field(default=0.05, gt=0.0)
    """Fusion: a view whose depth along the ray through a point is more than this share of the
    point's depth beyond it sees through the point (nothing opaque can be there)."""
    max_seen_through: int = Field(default=1, ge=0)
    """Fusion: a point seen through by more views than this is dropped (a foreground surface
    extended past its silhouette by the matching windows, floating beside the object's edge)."""
