"""The report's options: how many points it draws, and the quality check's thresholds.

Each threshold is a band: a figure at or beyond ``pass_*`` passes, one between the two limits
warns, one beyond ``warn_*`` fails. The defaults are what a surveyor signing off a building
scan of centimetre accuracy would accept; change them in the report stage's ``quality``
section (``--set report.quality.fuse_both_share.pass_min=0.5``).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from fusion.config import StrictModel

Status = Literal["pass", "warn", "fail"]


class AtLeast(StrictModel):
    """A figure that should be large: pass at or above ``pass_min``, warn down to
    ``warn_min``, fail below it."""

    pass_min: float
    """Passes at or above this value."""
    warn_min: float
    """Warns from this value up to ``pass_min``; fails below it."""

    @model_validator(mode="after")
    def _ordered(self) -> AtLeast:
        if self.warn_min > self.pass_min:
            raise ValueError(f"warn_min {self.warn_min} must not exceed pass_min {self.pass_min}")
        return self

    def judge(self, value: float) -> Status:
        """The status of ``value`` (NaN fails)."""
        if value >= self.pass_min:
            return "pass"
        return "warn" if value >= self.warn_min else "fail"


class AtMost(StrictModel):
    """A figure that should be small: pass at or below ``pass_max``, warn up to ``warn_max``,
    fail above it."""

    pass_max: float
    """Passes at or below this value."""
    warn_max: float
    """Warns from ``pass_max`` up to this value; fails above it."""

    @model_validator(mode="after")
    def _ordered(self) -> AtMost:
        if self.warn_max < self.pass_max:
            raise ValueError(f"warn_max {self.warn_max} must not be below pass_max {self.pass_max}")
        return self

    def judge(self, value: float) -> Status:
        """The status of ``value`` (NaN fails)."""
        if value <= self.pass_max:
            return "pass"
        return "warn" if value <= self.warn_max else "fail"


def _at_least(pass_min: float, warn_min: float) -> AtLeast:
    return AtLeast(pass_min=pass_min, warn_min=warn_min)


def _at_most(pass_max: float, warn_max: float) -> AtMost:
    return AtMost(pass_max=pass_max, warn_max=warn_max)


class QualityThresholds(StrictModel):
    """Thresholds of the report's quality check, one band per judged figure."""

    frames_kept: AtLeast = Field(default_factory=lambda: _at_least(12, 3))
    """Sharp, distinct frames the frames stage kept from the video (SfM needs at least 3)."""
    sfm_registered_share: AtLeast = Field(default_factory=lambda: _at_least(0.9, 0.5))
    """Share of the given images that Structure-from-Motion registered (0–1)."""
    sfm_reprojection_px: AtMost = Field(default_factory=lambda: _at_most(1.0, 2.0))
    """Mean reprojection error of the sparse points, in pixels (of the downscaled images)."""
    dense_points: AtLeast = Field(default_factory=lambda: _at_least(100_000, 10_000))
    """Points of the dense photo cloud."""
    dense_covered_share: AtLeast = Field(default_factory=lambda: _at_least(0.8, 0.5))
    """Share of the object's surface the dense cloud covers (0–1), where the dense stage
    measured it."""
    align_confidence: AtLeast = Field(default_factory=lambda: _at_least(0.5, 0.3))
    """Confidence of the building's axes (share of the wall weight at the peak × its
    prominence, 0–1)."""
    align_second_peak: AtMost = Field(default_factory=lambda: _at_most(0.3, 0.6))
    """Height of the strongest other wall direction relative to the main one (0–1): a tall
    second peak means a second building orientation could be the right one."""
    registration_fitness: AtLeast = Field(default_factory=lambda: _at_least(0.9, 0.7))
    """Share of the photo cloud's points with a LiDAR point within the inlier distance."""
    registration_rmse_resolutions: AtMost = Field(default_factory=lambda: _at_most(0.5, 1.0))
    """Inlier RMSE of the registration, in multiples of its fine resolution."""
    registration_sigma_translation_m: AtMost = Field(default_factory=lambda: _at_most(0.01, 0.05))
    """Largest standard deviation of the translation over the three axes, in metres."""
    registration_sigma_rotation_deg: AtMost = Field(default_factory=lambda: _at_most(0.5, 2.0))
    """Largest standard deviation of the rotation over the three axes, in degrees (the bands
    of the rotation error against the truth, which the σ predicts)."""
    registration_sigma_scale_pct: AtMost = Field(default_factory=lambda: _at_most(0.5, 2.0))
    """Standard deviation of the scale, in per cent."""
    registration_ambiguity_margin: AtLeast = Field(default_factory=lambda: _at_least(0.1, 0.05))
    """1 − the best rival pose's share of the winner's fitness: how far the runner-up that ends
    elsewhere (another turn of a symmetric object) stays behind (0–1)."""
    clip_reference_kept_share: AtLeast = Field(default_factory=lambda: _at_least(0.9, 0.7))
    """Share of the clipping reference (the registered photo cloud) inside the clip region."""
    fuse_both_share: AtLeast = Field(default_factory=lambda: _at_least(0.2, 0.05))
    """Share of the fused voxels that both the LiDAR and the photo cloud have points in."""
    truth_rotation_deg: AtMost = Field(default_factory=lambda: _at_most(0.5, 2.0))
    """Rotation error of the registration against the truth, in degrees."""
    truth_translation_share: AtMost = Field(default_factory=lambda: _at_most(0.01, 0.03))
    """Translation error against the truth, as a share of the object's size (0–1)."""
    truth_scale_pct: AtMost = Field(default_factory=lambda: _at_most(1.0, 3.0))
    """Scale error against the truth, in per cent."""
    truth_size_pct: AtMost = Field(default_factory=lambda: _at_most(2.0, 5.0))
    """Largest error of an object's measured length, width or height against the truth, in
    per cent."""
    c2c_fscore: AtLeast = Field(default_factory=lambda: _at_least(0.9, 0.7))
    """F-score of the cloud against its reference at the distance threshold τ (0–1)."""


class ReportOptions(StrictModel):
    """What the report draws and how it judges the run (the report stage's own options)."""

    view_points: int = Field(default=40_000, gt=0)
    """Points of the shown cloud drawn in the views and the interactive 3D view."""
    reference_points: int = Field(default=500_000, gt=0)
    """Points of the reference (subsample) the shown cloud's distances are measured to."""
    quality: QualityThresholds = Field(default_factory=QualityThresholds)
    """Thresholds of the quality check (pass / warn / fail per stage)."""
