"""Config models of a registration: preprocessing, hints, the coarse and fine chain, checks.

Registrator sections are validated by their own models (selected by ``type``), and their errors
keep their key path (``fine[0].max_iterations``); an unknown ``type`` lists the known ones.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, SerializeAsAny, field_validator, model_validator

from fusion.config import StrictModel
from fusion.registration.base import RegistratorConfig, validate_sections

Point3 = tuple[float, float, float]


class PreprocessConfig(StrictModel):
    """Per-cloud preprocessing (sizes relative to each cloud's own median point spacing)."""

    voxel_factor: float = Field(default=2.0, gt=0)
    """Fine voxel edge in median point spacings (each cloud measured in its own units)."""
    max_source_points: int = Field(default=5_000, gt=10)
    """At most this many source points after voxelisation (random subset beyond)."""
    max_target_points: int = Field(default=40_000, gt=10)
    """At most this many target points after voxelisation (random subset beyond)."""
    sparse_voxel_ratio: float = Field(default=0.2, ge=0, lt=1)
    """Drop voxels holding fewer points than this share of the median voxel count (isolated
    outliers of dense clouds; a sparse scan loses nothing). 0: keep every voxel."""
    outlier_neighbours: int = Field(default=10, gt=0)
    """Neighbours of the statistical outlier removal."""
    outlier_std_ratio: float = Field(default=3.0, ge=0)
    """Statistical outlier removal threshold in standard deviations (0: off)."""
    max_read_points: int = Field(default=2_000_000, gt=0)
    """Large files (LAS/LAZ streamed in chunks) are subsampled evenly to about this many points
    while reading."""


class RoiConfig(StrictModel):
    """A target region of interest: a box, or a centre and radius (target coordinates)."""

    min: Point3 | None = None
    """Box lower corner."""
    max: Point3 | None = None
    """Box upper corner."""
    centre: Point3 | None = None
    """Sphere centre."""
    radius: float | None = Field(default=None, gt=0)
    """Sphere radius."""

    @model_validator(mode="after")
    def _one_shape(self) -> RoiConfig:
        box = self.min is not None or self.max is not None
        ball = self.centre is not None or self.radius is not None
        if box == ball:
            raise ValueError("give either min and max (a box) or centre and radius (a sphere)")
        if box and (self.min is None or self.max is None):
            raise ValueError("a box needs both min and max")
        if ball and (self.centre is None or self.radius is None):
            raise ValueError("a sphere needs both centre and radius")
        return self


class KnownDistanceConfig(StrictModel):
    """Two source points whose true distance is known (fixes the scale)."""

    source_a: Point3
    """First point, source coordinates."""
    source_b: Point3
    """Second point, source coordinates."""
    distance: float = Field(gt=0)
    """Their distance in target units (m)."""


class FocusConfig(StrictModel):
    """A sphere around what the photos were taken of (source units)."""

    centre: Point3
    """Its centre in the source frame."""
    radius: float = Field(gt=0)
    """Its radius in source units."""


class HintsConfig(StrictModel):
    """Optional prior knowledge; each one narrows the search."""

    initial_transform: list[list[float]] | None = None
    """4×4 similarity T_target_source (e.g. from GPS-aligned SfM, or by hand)."""
    roi: RoiConfig | None = None
    """Crop the target to this region first."""
    source_points: list[Point3] | None = None
    """Picked source points (≥ 3), paired with `target_points`: gives the initial transform."""
    target_points: list[Point3] | None = None
    """The matching target points."""
    known_distance: KnownDistanceConfig | None = None
    """A known distance between two source points: gives the initial scale."""
    source_up: Point3 | None = None
    """The source frame's "up" direction (the register stage sets it from the `cameras` input's
    gravity): the source is levelled first, the `upright_fpfh` coarse step then searches only
    yaw, scale and position, and a result that tilts the levelled source by more than
    `checks.max_tilt_deg` is refused. The target must be z-up (a scan after align_axes)."""

    source_focus: FocusConfig | None = None
    """What the photos were taken of (the register stage sets it from the `cameras` input: the
    point the optical axes converge on). Rival alignments are compared by how well the source
    fits inside this sphere: a room's half-turned twin fits its walls and floor as well as
    the right alignment, but not the photographed object."""

    source_scale_range: tuple[float, float] | None = None
    """(lo, hi) target units per source unit the scale lies in, when known (the register stage
    sets it from the cameras' height above the photo cloud's floor); without an initial
    transform the coarse step searches this range instead of one from the clouds' extents."""

    @field_validator("source_scale_range")
    @classmethod
    def _ordered(cls, v: tuple[float, float] | None) -> tuple[float, float] | None:
        if v is not None and not 0 < v[0] <= v[1]:
            raise ValueError("source_scale_range must be (lo, hi) with 0 < lo <= hi")
        return v

    @field_validator("source_up")
    @classmethod
    def _unit_up(cls, v: Point3 | None) -> Point3 | None:
        if v is not None and not float(np.linalg.norm(v)) > 1e-9:
            raise ValueError("source_up must be a non-zero vector")
        return v

    @field_validator("initial_transform")
    @classmethod
    def _four_by_four(cls, v: list[list[float]] | None) -> list[list[float]] | None:
        if v is not None and (len(v) != 4 or any(len(r) != 4 for r in v)):
            raise ValueError("initial_transform must be a 4×4 matrix")
        return v

    @model_validator(mode="after")
    def _pairs(self) -> HintsConfig:
        if (self.source_points is None) != (self.target_points is None):
            raise ValueError("source_points and target_points go together")
        pairs = (self.source_points, self.target_points)
        if (
            pairs[0] is not None
            and pairs[1] is not None
            and (len(pairs[0]) != len(pairs[1]) or len(pairs[0]) < 3)
        ):
            raise ValueError("need at least 3 point pairs, as many source as target points")
        return self


class DegeneracyConfig(StrictModel):
    """The covariance of the result and the directions the fit does not constrain."""

    action: Literal["refuse", "flag", "off"] = "refuse"
    """A weak direction: `refuse` (RegistrationFailed, exit 4, naming the direction), `flag`
    (accept, verdict `accepted_flagged` in registration.json), `off` (no covariance)."""
    max_sigma: float = Field(default=0.5, gt=0)
    """Largest σ of any direction (translation, and rotation and scale as displacements at
    the source's radius of gyration), in fine resolutions."""
    min_information_ratio: float = Field(default=0.003, gt=0, lt=1)
    """A direction whose information (eigenvalue, rotation and scale as lengths at the
    source's radius of gyration) is below this share of the strongest is unobservable,
    whatever its σ (planes that run along it: a corridor)."""
    noise_floor: float = Field(default=0.25, ge=0)
    """The per-point residual σ is never taken below this, in fine resolutions (the sampling
    and normals of two clouds never agree better)."""
    correlation_length: float = Field(default=3.0, gt=0)
    """Residuals of source points within this distance of each other (fine resolutions, the
    normal radius) count as one measurement."""
    normal_radius: float = Field(default=3.0, gt=0)
    """Target normal-estimation radius of the cost, in fine resolutions."""


class ChecksConfig(StrictModel):
    """When a result is refused (RegistrationFailed)."""

    min_fitness: float = Field(default=0.7, ge=0, le=1)
    """Least share of source points with a target point within `inlier_distance`."""
    min_structure_fitness: float = Field(default=0.9, ge=0, le=1)
    """Least structure-weighted fitness: the share of the source's edges, corners and curved
    detail (each point weighted by its surface variation) within `rival_distance` of the
    target. Floors and walls lie on some target surface under many wrong alignments (a room
    turned upside down, a shrunk cloud in a corner); its edges and corners do not."""
    shadow_height_m: float | None = Field(default=1.0, gt=0)
    """With `hints.source_up` (a z-up target in metres), the structure-weighted fitness leaves
    out the source points the scan could not have seen: none of its points near them, but
    some right above them within this height (the floor under a bench's seat or a table).
    None: every point counts."""
    max_shadow_share: float = Field(default=0.15, ge=0, le=1)
    """Points in the scan's shadow are left out only while they hold at most this share of
    the structure weight (a wrong alignment cannot hide much of the source under a ceiling)."""
    inlier_distance: float = Field(default=2.0, gt=0)
    """Inlier distance of the final fitness / RMSE, in fine resolutions."""
    max_rmse: float = Field(default=1.0, gt=0)
    """Largest inlier RMSE, in fine resolutions."""
    scale_range: tuple[float, float] = (1e-3, 1e3)
    """Plausible range of the scale (target units per source unit)."""
    restarts: int = Field(default=30, ge=0)
    """The first fine step is restarted from this many distinct coarse runner-ups (> 10° or
    > 10 % in scale from the winner; with `ransac_fpfh`'s axis candidates there are up to 24
    more than its `alternatives`); the best fitness wins and finishes the chain."""
    restart_points: int = Field(default=1000, gt=10)
    """Source points the restarts use (a random subset)."""
    restart_screen: float = Field(default=0.7, ge=0, le=1)
    """A restart is refined only when its start overlaps the target (within 8 inlier
    distances) at least this share as well as the winner does (0: refine every start)."""
    restart_iterations: int = Field(default=8, gt=0)
    """Iterations of the first fine step in a restart."""
    flip_restarts: bool = True
    """Also restart from turns of the winner about the source's principal axes by each of
    `flip_angles_deg` (the alignments near-symmetric objects and rectangular rooms confuse)."""
    flip_angles_deg: list[float] = Field(default_factory=lambda: [90.0, 180.0, 270.0])
    """Angles of the turns about each principal axis tried by `flip_restarts`."""
    max_rival_fitness: float = Field(default=0.95, gt=0)
    """Refuse when the best restart that ends elsewhere (> 2° or > 2 % in scale), refined by
    the whole chain, reaches this share of the winner's structure-weighted fitness (an
    ambiguous alignment: a symmetric object). Weights are each source point's surface
    variation, so floors and walls that fit any twin alike do not dilute the comparison."""
    rival_refines: int = Field(default=3, ge=1)
    """At most this many of the best quick restarts that end elsewhere are refined by the whole
    chain and compared with the winner (structure-weighted fitness)."""
    rival_refine_share: float = Field(default=0.6, gt=0, le=1)
    """A quick restart is refined when its quick fitness reaches this share of the winner's
    (a quick step from a distant but right start ends well below the finished chain)."""
    rival_distance: float = Field(default=2.0, gt=0)
    """Inlier distance of the winner-versus-rival comparison, in fine resolutions."""
    max_fine_scale_change: float = Field(default=1.5, gt=1)
    """Refuse when the fine chain changes the coarse scale by more than this factor."""
    rival_shift: float = Field(default=4.0, gt=0)
    """A rival that ends this far from the winner (fine resolutions, at the source's centre)
    ends elsewhere even when turned and scaled alike (a slide along repeated structure)."""
    slide_restarts: bool = True
    """Also restart from the winner slid along the weak directions and the principal axes of
    the target by the periods of its repeated structure (rooms or bays in a row)."""
    slide_share: float = Field(default=0.6, gt=0, le=1)
    """A slide is tried when the source, slid by it, lies on the target at least this share
    as well as at the winner (a peak of the overlap profile along the axis)."""
    degeneracy: DegeneracyConfig = Field(default_factory=DegeneracyConfig)
    """The covariance and the weak-direction check."""
    min_coverage: float = Field(default=0.8, ge=0, le=1)
    """Least share of the target's points inside the registered source's extent that have a
    source point within `coverage_distance` resolutions (the fitness read the other way: a
    place of the same shape but not the one photographed leaves much of it unmatched)."""
    coverage_distance: float = Field(default=3.0, gt=0)
    """Distance of the coverage check, in fine resolutions."""
    max_tilt_deg: float = Field(default=5.0, gt=0, le=180)
    """With `hints.source_up` (gravity from the cameras), refuse a result that turns the
    levelled source's up direction away from the target's z by more than this (photos are held
    upright, so a fit that needs a tilt, or lays the room on its side, is wrong)."""


def _coarse_validator(value: Any, handler: Any) -> Any:
    return validate_sections(value, handler, many=False)


def _fine_validator(value: Any, handler: Any) -> Any:
    return validate_sections(value, handler, many=True)


def _default_coarse() -> RegistratorConfig:
    from fusion.registration.base import validate_registrator_config

    return validate_registrator_config({"type": "ransac_fpfh"})


def _default_fine() -> list[RegistratorConfig]:
    from fusion.registration.base import validate_registrator_config

    return [
        validate_registrator_config(
            {"type": "icp_point_to_point", "with_scale": True, "max_iterations": 30}
        ),
        validate_registrator_config({"type": "icp_point_to_plane", "with_scale": True}),
    ]


class RegistrationConfig(StrictModel):
    """A whole registration: preprocessing, hints, coarse, fine chain, checks."""

    preprocess: PreprocessConfig = Field(default_factory=PreprocessConfig)
    """Preprocessing of both clouds."""
    hints: HintsConfig = Field(default_factory=HintsConfig)
    """Optional initial transform, target region, point pairs, known distance."""
    coarse: SerializeAsAny[RegistratorConfig] | None = Field(default_factory=_default_coarse)
    """Coarse global registrator (`{type: ransac_fpfh}`, `{type: fgr_fpfh}`; with the `learned`
    extra `{type: deepgmr}`), or null to start from the hints alone."""
    fine: list[SerializeAsAny[RegistratorConfig]] = Field(default_factory=_default_fine)
    """Fine registrators run in order, e.g. `[{type: icp_point_to_point, with_scale: true},
    {type: gicp}]`; types: icp_point_to_point, icp_point_to_plane, gicp, small_gicp, cpd,
    cpd_probreg; with the `learned` extra rpmnet (and deepgmr)."""
    fine_first_points: int | None = Field(default=1000, gt=10)
    """With several fine steps, the first runs on a random subset of this many preprocessed
    source points (it only brings the coarse alignment into the next step's range; the later
    steps use every point). Null: every point."""
    attempts: int = Field(default=5, ge=1)
    """With a coarse step, a result refused as not found (fitness, structure, coverage,
    scale: not a rival twin or a weak direction alone) is searched again with another seed,
    up to this many times in all (the coarse search is random: on one bench's photo cloud
    one seed in two missed the right model; on one of four fresh dense clouds of the hard
    scene the first three seeds missed it and the fourth found it). Photos of another place
    are refused after every attempt: 5 take about 100 s on the hard scene."""
    object_reach: float | None = Field(default=1.5, gt=0)
    """With `hints.source_focus` (the photographed object), the result is refined on the
    source points within this many focus radii of it at their own resolution, then on the
    whole clouds again (a photo cloud of a whole room is prepared too coarsely to pin the
    object). Null: no such step."""
    object_rounds: int = Field(default=3, ge=1)
    """The object's fit is run again from its own result while it moves the source by more
    than half the object's resolution, up to this many rounds in all."""
    polish_reach: float = Field(default=6.0, gt=0)
    """After the object's fit, the result is refined once more on the source points within
    this many focus radii of the object (the object and the room around it) ..."""
    polish_points: int | None = Field(default=20_000, gt=10)
    """... prepared at up to this many points, finer than the whole clouds'
    (`preprocess.max_source_points`). Null: the whole clouds' fit is the result."""
    object_shift: bool = True
    """With `hints.source_focus`, the result is last moved by the translation that lays the
    source points within `object_reach` focus radii of the object onto the scan near them
    (rotation and scale kept; a shift beyond the object's resolution is not made): the room
    around the object fixes how the photo cloud is turned and scaled, the object where it
    stands."""
    checks: ChecksConfig = Field(default_factory=ChecksConfig)
    """Failure detection."""

    _v_coarse = field_validator("coarse", mode="wrap")(
        classmethod(lambda cls, v, h: _coarse_validator(v, h))
    )
    _v_fine = field_validator("fine", mode="wrap")(
        classmethod(lambda cls, v, h: _fine_validator(v, h))
    )


RegistrationSection = Annotated[RegistrationConfig, Field()]
