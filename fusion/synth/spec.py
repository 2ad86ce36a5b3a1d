"""The scene spec: pydantic models of everything :func:`fusion.synth.generate_scene` builds.

Every model forbids unknown keys and every field has a default and a docstring (the CLI shows
them as help), so ``SceneSpec()`` is the demo scene and ``SceneSpec.model_validate(d)`` accepts a
plain dict parsed from YAML.

Frames used by the spec:

* **building frame**: origin at the centre of the building's floor (top of the floor slab), x
  along the building's length, y along its width, z up, metres. Object positions, scanner
  stations, openings and partitions are given in it, so they stay inside the building whatever
  ``building.yaw_deg`` is.
* **lidar_local** (the frame of every truth quantity): the building frame rotated about z by
  ``building.yaw_deg``; it equals the LiDAR file's absolute coordinates minus
  ``georef.offset``.
"""

from __future__ import annotations

import itertools
import math
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    model_serializer,
    model_validator,
)

Float3 = tuple[float, float, float]
PositiveFloat = Annotated[float, Field(gt=0)]


class _Spec(BaseModel):
    """Base of every spec model: unknown keys are errors, attribute docstrings become help."""

    model_config = ConfigDict(
        extra="forbid", use_attribute_docstrings=True, validate_default=True, allow_inf_nan=False
    )


class OpeningSpec(_Spec):
    """A window or door: a rectangular hole through one wall."""

    wall: Literal["south", "east", "north", "west"] = "south"
    """Which wall (building frame): south is at y = -width/2, east at x = +length/2, north at
    y = +width/2, west at x = -length/2."""
    centre: float = 0.0
    """Centre of the opening along the wall, m from the wall's middle (towards +x on the
    south/north walls, towards +y on the east/west walls)."""
    width: float = Field(default=1.2, gt=0)
    """Opening width along the wall, m."""
    sill: float = Field(default=0.9, ge=0)
    """Height of the opening's bottom edge above the floor, m (0 for a door)."""
    height: float = Field(default=1.2, gt=0)
    """Opening height, m."""


def _default_openings() -> list[OpeningSpec]:
    return [
        OpeningSpec(wall="south", centre=-3.5, width=1.0, sill=0.0, height=2.1),
        OpeningSpec(wall="north", centre=2.0, width=1.6, sill=0.9, height=1.3),
        OpeningSpec(wall="east", centre=0.5, width=1.2, sill=1.0, height=1.1),
        OpeningSpec(wall="west", centre=-1.0, width=1.0, sill=1.0, height=1.1),
    ]


_EDGE_M = 0.05
"""Least solid wall kept between an opening and a wall's end, the ceiling or another opening, m."""


class PartitionOpeningSpec(_Spec):
    """A door or window through a partition wall: a rectangular hole.

    The same shape as :class:`OpeningSpec` without the ``wall`` (a partition's openings are
    listed under it); the fields are declared again rather than shared through a base class so
    that OpeningSpec keeps its field order, and with it the truth.json of existing scenes."""

    centre: float = 0.0
    """Centre of the opening along the partition, m, in the building frame's coordinate along
    it (x for an `axis: x` partition, y for an `axis: y` one)."""
    width: float = Field(default=0.9, gt=0)
    """Opening width along the partition, m."""
    sill: float = Field(default=0.0, ge=0)
    """Height of the opening's bottom edge above the floor, m (0, the default, for a door)."""
    height: float = Field(default=2.1, gt=0)
    """Opening height, m."""


class PartitionSpec(_Spec):
    """An interior wall from the floor to the ceiling height, parallel to an outer wall."""

    axis: Literal["x", "y"] = "x"
    """Direction the partition runs in (building frame): `x` is parallel to the south and north
    walls and stands at y = `offset`; `y` is parallel to the east and west walls, at x =
    `offset`."""
    offset: float = 0.0
    """Position of the partition's mid-plane across it, m from the building's centre (y for an
    `axis: x` partition, x for an `axis: y` one)."""
    start: float | None = None
    """Where the partition begins along its axis, m from the building's centre; unset: at the
    interior face of the outer wall (x = -length/2 or y = -width/2)."""
    end: float | None = None
    """Where the partition ends along its axis, m; unset: at the opposite outer wall's interior
    face (x = +length/2 or y = +width/2)."""
    thickness: float = Field(default=0.12, gt=0)
    """Thickness of the partition, m (centred on `offset`)."""
    openings: list[PartitionOpeningSpec] = Field(default_factory=list)
    """Doors and windows through the partition."""

    def span(self, b: BuildingSpec) -> tuple[float, float]:
        """(start, end) along the partition's axis in ``b``, m (unset ends at the outer walls)."""
        half = b.length / 2 if self.axis == "x" else b.width / 2
        return (-half if self.start is None else self.start, half if self.end is None else self.end)

    def across(self) -> tuple[float, float]:
        """(low, high) faces of the partition across its axis, m."""
        return self.offset - self.thickness / 2, self.offset + self.thickness / 2

    def footprint(self, b: BuildingSpec) -> tuple[tuple[float, float], tuple[float, float]]:
        """((x0, x1), (y0, y1)): the partition's footprint in the building frame, m."""
        along, across = self.span(b), self.across()
        return (along, across) if self.axis == "x" else (across, along)


class BuildingSpec(_Spec):
    """A rectangular building with thick outer walls, a floor slab, an optional ceiling,
    openings in the outer walls and optional interior partitions that divide it into rooms."""

    length: float = Field(default=12.0, gt=0)
    """Interior size along the building's x axis (outer wall to outer wall), m."""
    width: float = Field(default=8.0, gt=0)
    """Interior size along the building's y axis, m."""
    height: float = Field(default=3.0, gt=0)
    """Interior height from the floor to the ceiling, m."""
    wall_thickness: float = Field(default=0.25, gt=0)
    """Thickness of every wall, m."""
    floor_thickness: float = Field(default=0.3, gt=0)
    """Thickness of the floor/ground slab below z = 0, m."""
    ceiling: bool = True
    """Close the room with a ceiling slab; false leaves the top open (the outside can then be
    scanned over the walls)."""
    ceiling_thickness: float = Field(default=0.25, gt=0)
    """Thickness of the ceiling slab, m."""
    yaw_deg: float = 23.0
    """Rotation of the building about the vertical, degrees counter-clockwise from the local
    x (east) axis: the walls' horizontal normals point at yaw, yaw + 90°, yaw + 180°, yaw + 270°."""
    ground_margin: float = Field(default=6.0, ge=0)
    """How far the ground slab reaches beyond the outer face of the walls, m."""
    openings: list[OpeningSpec] = Field(default_factory=_default_openings)
    """Windows and doors in the outer walls."""
    partitions: list[PartitionSpec] = Field(default_factory=list)
    """Interior walls dividing the building into rooms (default none: one room)."""

    def wall_length(self, wall: str) -> float:
        """Interior length of ``wall`` (m): the room's length for south/north, width otherwise."""
        return self.length if wall in ("south", "north") else self.width

    @model_validator(mode="after")
    def _openings_fit(self) -> BuildingSpec:
        for i, o in enumerate(self.openings):
            half = self.wall_length(o.wall) / 2
            if abs(o.centre) + o.width / 2 > half - 0.05:
                raise ValueError(
                    f"openings[{i}] ({o.wall} wall) reaches beyond the wall: |centre| + width/2 "
                    f"must be at most {half - 0.05:.2f} m"
                )
            if o.sill + o.height > self.height - 0.05:
                raise ValueError(
                    f"openings[{i}] reaches above the ceiling: sill + height must be at most "
                    f"{self.height - 0.05:.2f} m"
                )
        for wall in ("south", "east", "north", "west"):
            spans = sorted(
                (o.centre - o.width / 2, o.centre + o.width / 2)
                for o in self.openings
                if o.wall == wall
            )
            for (_, end), (start, _) in itertools.pairwise(spans):
                if start < end + 0.05:
                    raise ValueError(f"two openings on the {wall} wall overlap")
        return self

    @model_validator(mode="after")
    def _partitions_fit(self) -> BuildingSpec:
        for i, p in enumerate(self.partitions):
            _check_partition(self, i, p)
        _check_crossings(self)
        return self

    @model_serializer(mode="wrap")
    def _omit_no_partitions(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        # A building without partitions dumps as it did before partitions existed, so that the
        # truth.json (its "spec") and the stage-cache keys of existing scenes stay unchanged.
        data: dict[str, Any] = handler(self)
        if not self.partitions:
            data.pop("partitions", None)
        return data


def _check_partition(b: BuildingSpec, i: int, p: PartitionSpec) -> None:
    """Raise ValueError naming ``partitions[i]`` if it leaves the interior or its openings do
    not fit in it or overlap each other or an outer wall's opening where it meets that wall."""
    name = f"partitions[{i}]"
    half_along = b.length / 2 if p.axis == "x" else b.width / 2
    half_across = b.width / 2 if p.axis == "x" else b.length / 2
    lo, hi = p.span(b)
    if lo < -half_along or hi > half_along:
        raise ValueError(
            f"{name} (axis {p.axis}) reaches beyond the building: start and end must lie in "
            f"[{-half_along:.2f}, {half_along:.2f}] m, got [{lo:.2f}, {hi:.2f}]"
        )
    if hi - lo < 2 * _EDGE_M:
        raise ValueError(f"{name}: end must exceed start by at least {2 * _EDGE_M:.2f} m")
    if abs(p.offset) + p.thickness / 2 > half_across - _EDGE_M:
        raise ValueError(
            f"{name}.offset {p.offset} m puts the partition outside the building or into an outer "
            f"wall: |offset| + thickness/2 must be at most {half_across - _EDGE_M:.2f} m"
        )
    spans = sorted(
        (o.centre - o.width / 2, o.centre + o.width / 2, j) for j, o in enumerate(p.openings)
    )
    for s0, s1, j in spans:
        o = p.openings[j]
        if s0 < lo + _EDGE_M or s1 > hi - _EDGE_M:
            raise ValueError(
                f"{name}.openings[{j}] reaches beyond the partition: centre ± width/2 must lie in "
                f"[{lo + _EDGE_M:.2f}, {hi - _EDGE_M:.2f}] m"
            )
        if o.sill + o.height > b.height - _EDGE_M:
            raise ValueError(
                f"{name}.openings[{j}] reaches above the ceiling: sill + height must be at most "
                f"{b.height - _EDGE_M:.2f} m"
            )
    for (_, end, j), (start, _, k) in itertools.pairwise(spans):
        if start < end + _EDGE_M:
            raise ValueError(f"{name}.openings[{j}] and {name}.openings[{k}] overlap")
    _check_meets_outer_openings(b, i, p)


def _check_meets_outer_openings(b: BuildingSpec, i: int, p: PartitionSpec) -> None:
    """A partition that runs up to an outer wall must not end inside one of its openings."""
    lo, hi = p.span(b)
    a0, a1 = p.across()
    half_along = b.length / 2 if p.axis == "x" else b.width / 2
    ends = {"west": lo, "east": hi} if p.axis == "x" else {"south": lo, "north": hi}
    for wall, at in ends.items():
        if abs(at) < half_along - 1e-9:
            continue  # this end stops short of the outer wall
        for j, o in enumerate(b.openings):
            if o.wall == wall and o.centre - o.width / 2 < a1 and a0 < o.centre + o.width / 2:
                raise ValueError(
                    f"partitions[{i}] meets the {wall} wall inside openings[{j}]: move the "
                    "partition or the opening"
                )


def _check_crossings(b: BuildingSpec) -> None:
    """Where two partitions cross or meet, neither may have an opening at the junction."""
    for i, p in enumerate(b.partitions):
        for k, q in enumerate(b.partitions):
            if k == i or q.axis == p.axis:
                continue
            q0, q1 = q.across()  # q's faces, measured along p's axis
            lo, hi = q.span(b)  # q's extent, measured across p
            p0, p1 = p.across()
            if hi < p0 - _EDGE_M or lo > p1 + _EDGE_M:
                continue  # q stops short of p
            for j, o in enumerate(p.openings):
                if o.centre - o.width / 2 < q1 and q0 < o.centre + o.width / 2:
                    raise ValueError(
                        f"partitions[{i}].openings[{j}] is blocked by partitions[{k}], which "
                        "crosses or meets it there"
                    )


class ObjectSpec(_Spec):
    """A free-standing object on the floor."""

    name: str = Field(default="object", min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    """Unique name of the object (used by ``target_object`` and in truth.json)."""
    type: Literal["bench", "statue", "box"] = "box"
    """Shape: `bench` (seat slab on two panel legs and a stretcher), `statue` (plinth, torso,
    head and arms from boxes, ellipsoids and a cylinder) or `box`."""
    size: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = (0.6, 0.6, 0.6)
    """Length × width × height of the object's bounding box, m (a bench's length is its seat's
    length, its height the seat's top)."""
    position: tuple[float, float] = (0.0, 0.0)
    """Centre of the object's footprint in the building frame, m from the room's centre."""
    yaw_deg: float = 0.0
    """Rotation of the object about the vertical relative to the building, degrees."""


def _default_objects() -> list[ObjectSpec]:
    return [
        ObjectSpec(
            name="bench", type="bench", size=(2.0, 0.45, 0.45), position=(-3.0, 2.3), yaw_deg=8.0
        ),
        ObjectSpec(
            name="statue", type="statue", size=(0.8, 0.6, 1.8), position=(1.5, -0.5), yaw_deg=-40.0
        ),
        ObjectSpec(
            name="crate", type="box", size=(0.6, 0.5, 0.7), position=(4.6, 2.6), yaw_deg=35.0
        ),
    ]


class TextureSpec(_Spec):
    """Procedural solid (3D) texture: multi-octave value noise plus sharp-edged spots."""

    frequency: float = Field(default=4.0, gt=0)
    """Base spatial frequency of the noise, cycles per metre (objects use 1.6× this)."""
    octaves: int = Field(default=3, ge=1, le=6)
    """Number of noise octaves (each costs one lookup per sample)."""
    lacunarity: float = Field(default=2.2, gt=1)
    """Frequency ratio between successive octaves."""
    contrast: float = Field(default=0.7, gt=0, le=1)
    """Strength of the noise modulation of each part's base colour (0..1)."""
    spots: float = Field(default=0.3, ge=0, lt=1)
    """Fraction of each surface covered by sharp-edged dark and light spots (SIFT features)."""


class StationSpec(_Spec):
    """One terrestrial-scanner set-up."""

    position: Float3 = (0.0, 0.0, 1.6)
    """Scanner centre in the building frame (x, y from the room's centre, z above the floor), m."""


def _default_stations() -> list[StationSpec]:
    return [
        StationSpec(position=(-4.0, -2.4, 1.5)),
        StationSpec(position=(-0.5, 2.0, 1.7)),
        StationSpec(position=(4.0, -2.5, 1.4)),
    ]


class LidarSpec(_Spec):
    """Simulated terrestrial laser scan (spherical pattern per station), written as LAS/LAZ."""

    format: Literal["laz", "las"] = "laz"
    """Output file type: `laz` (compressed) or `las`."""
    stations: list[StationSpec] = Field(default_factory=_default_stations, min_length=1)
    """Scanner stations; points carry their index as `scanner_id` (0-based)."""
    angular_resolution_deg: float = Field(default=0.25, gt=0, le=10)
    """Angular step between neighbouring rays in azimuth and elevation, degrees."""
    target_points: int | None = Field(default=None, gt=0)
    """If set, choose the angular resolution so the whole scan has about this many points
    (overrides `angular_resolution_deg`)."""
    elevation_min_deg: float = Field(default=-60.0, ge=-90, le=90)
    """Lowest elevation of the scan pattern, degrees above the horizon."""
    elevation_max_deg: float = Field(default=90.0, ge=-90, le=90)
    """Highest elevation of the scan pattern, degrees above the horizon."""
    min_range: float = Field(default=0.3, ge=0)
    """Returns closer than this are discarded, m."""
    max_range: float = Field(default=60.0, gt=0)
    """Returns farther than this are discarded, m."""
    range_noise_sigma: float = Field(default=0.002, ge=0)
    """Standard deviation of the Gaussian range noise along each ray, m."""
    dropout: float = Field(default=0.02, ge=0, lt=1)
    """Probability that a return is randomly lost."""
    rgb: bool = False
    """Colour the points from the texture (LAS point format 7 instead of 6)."""
    chunk_rays: int = Field(default=1_000_000, gt=0, le=4_000_000)
    """Rays cast and written per chunk (bounds memory; the result does not depend on it)."""

    @model_validator(mode="after")
    def _ranges(self) -> LidarSpec:
        if self.elevation_max_deg <= self.elevation_min_deg:
            raise ValueError("elevation_max_deg must be greater than elevation_min_deg")
        if self.max_range <= self.min_range:
            raise ValueError("max_range must be greater than min_range")
        return self


class PhotoSpec(_Spec):
    """Photos rendered by ray casting from rings of cameras around the target object."""

    count: int = Field(default=24, ge=1, le=1000)
    """Number of photos, split evenly over the rings."""
    ring_heights: list[float] = Field(default_factory=lambda: [1.0, 1.9], min_length=1)
    """Camera heights above the floor, m: one ring of cameras per height."""
    width: int = Field(default=800, ge=16, le=8192)
    """Image width, pixels."""
    height: int = Field(default=600, ge=16, le=8192)
    """Image height, pixels."""
    hfov_deg: float = Field(default=60.0, gt=5, lt=150)
    """Horizontal field of view, degrees (square pixels, principal point at the centre)."""
    distance: float | None = Field(default=None, gt=0)
    """Horizontal distance of the cameras from the target's centre, m; unset: so the object
    fills about `fill` of the frame. Cameras are pulled in where a wall is closer."""
    fill: float = Field(default=0.7, gt=0, le=1)
    """Share of the frame the object should fill when `distance` is unset."""
    jitter_m: float = Field(default=0.08, ge=0)
    """Standard deviation of the random camera position jitter, m."""
    jitter_deg: float = Field(default=2.0, ge=0)
    """Standard deviation of the random viewing-direction and roll jitter, degrees."""
    supersample: int = Field(default=2, ge=1, le=4)
    """Rays per pixel along each axis (2 → 2×2 anti-aliasing)."""
    jpeg_quality: int = Field(default=95, ge=1, le=100)
    """JPEG quality of the written images."""
    light_direction: Float3 = (0.35, 0.25, 0.9)
    """Direction towards the key light in the lidar_local frame (normalised internally)."""
    ambient: float = Field(default=0.4, ge=0, le=1)
    """Ambient share of the Lambert shading (the rest is the key light plus a weak fill)."""
    depth_maps: bool = False
    """Also write depth maps (`depth/IMG_xxxx.png`, 16-bit, millimetres, 0 = no hit)."""
    object_masks: bool = False
    """Also write object-id masks (`masks/IMG_xxxx.png`, 16-bit, 65535 = sky)."""
    video_frames_per_photo: int = Field(default=3, ge=1, le=30)
    """`photos.avi` (MJPG, 10 fps) shows the photos in camera order, each as this many frames:
    the first sharp, the others blurred more and more (a handheld video's motion blur), so
    that a frame picker must find the sharp ones."""


class PhotoCloudSpec(_Spec):
    """The photogrammetry-style cloud ("NeRF/3DGS export" stand-in) in an arbitrary frame."""

    points: int = Field(default=300_000, ge=10)
    """Number of surface points (before outliers are added)."""
    crop_radius: float = Field(default=3.5, gt=0)
    """Keep surface points within this multiple of the target's half-diagonal of its centre
    (how much backdrop floor and wall the reconstruction covers)."""
    noise: float = Field(default=0.002, ge=0)
    """Standard deviation of the Gaussian position noise per axis, as a fraction of the target's
    bounding-box diagonal."""
    outlier_fraction: float = Field(default=0.01, ge=0, lt=1)
    """Extra points scattered uniformly in the crop cube, as a fraction of `points`."""
    scale_range: tuple[float, float] = (0.2, 5.0)
    """Range of the scale of `T_lidar_photo` (drawn log-uniformly)."""
    translation_range: float = Field(default=50.0, ge=0)
    """Each translation component of `T_lidar_photo` is drawn uniformly in ±this, m."""

    @model_validator(mode="after")
    def _scale_range(self) -> PhotoCloudSpec:
        lo, hi = self.scale_range
        if not (0 < lo <= hi and math.isfinite(hi)):
            raise ValueError(f"scale_range must satisfy 0 < low <= high, got {self.scale_range}")
        return self


class GeorefSpec(_Spec):
    """Where the scene sits on Earth (the LiDAR file's coordinates)."""

    offset: tuple[float, float, float] = (500000.0, 5400000.0, 100.0)
    """Easting, northing and height of the building frame's origin, m (the LAS header offset)."""
    epsg: int | None = Field(default=32632, gt=0)
    """EPSG code of the CRS written into the LAS file (needs pyproj); unset writes no CRS."""


class SceneSpec(_Spec):
    """A whole synthetic scene. ``SceneSpec()`` is the demo scene (about 2.5 M LiDAR points
    from 3 stations and 24 photos of 800×600)."""

    seed: int = Field(default=0, ge=0)
    """Seed of every random choice (textures, noise, camera jitter, `T_lidar_photo`)."""
    building: BuildingSpec = Field(default_factory=BuildingSpec)
    """The room: size, walls, openings, ceiling and yaw."""
    objects: list[ObjectSpec] = Field(default_factory=_default_objects)
    """Objects on the floor; their `object_id` is 1 + their index here."""
    target_object: str = "statue"
    """Name of the object the photos are taken of."""
    texture: TextureSpec = Field(default_factory=TextureSpec)
    """Procedural surface texture."""
    lidar: LidarSpec = Field(default_factory=LidarSpec)
    """The simulated laser scan."""
    photos: PhotoSpec = Field(default_factory=PhotoSpec)
    """The rendered photos."""
    photo_cloud: PhotoCloudSpec = Field(default_factory=PhotoCloudSpec)
    """The photogrammetry-style cloud."""
    georef: GeorefSpec = Field(default_factory=GeorefSpec)
    """Georeferencing of the LiDAR output."""

    @model_validator(mode="after")
    def _objects_valid(self) -> SceneSpec:
        names = [o.name for o in self.objects]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"object names must be unique, repeated: {', '.join(dupes)}")
        if self.target_object not in names:
            known = ", ".join(names) or "(no objects)"
            raise ValueError(f"target_object {self.target_object!r} is not an object: {known}")
        b = self.building
        for i, o in enumerate(self.objects):
            _check_inside(o, b.length / 2, b.width / 2, b.height)
            for k, part in enumerate(b.partitions):
                if _overlaps(o, part.footprint(b)):
                    raise ValueError(
                        f"objects[{i}] ({o.name!r}) at {o.position} overlaps building.partitions"
                        f"[{k}]: move the object off the partition"
                    )
        for i, st in enumerate(self.lidar.stations):
            where = _solid_at(self, st.position)
            if where:
                raise ValueError(f"lidar.stations[{i}] at {st.position} is inside {where}")
        for h in self.photos.ring_heights:
            if not 0 < h < b.height:
                raise ValueError(
                    f"photos.ring_heights: {h} m is not between the floor and the ceiling "
                    f"(0..{b.height} m)"
                )
        return self

    @property
    def target_index(self) -> int:
        """Index of the target object in ``objects`` (its object_id is this + 1)."""
        return [o.name for o in self.objects].index(self.target_object)


def _check_inside(o: ObjectSpec, half_x: float, half_y: float, height: float) -> None:
    yaw = math.radians(o.yaw_deg)
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = o.size[0] / 2, o.size[1] / 2
    ex = abs(c) * hx + abs(s) * hy
    ey = abs(s) * hx + abs(c) * hy
    px, py = o.position
    if abs(px) + ex > half_x or abs(py) + ey > half_y:
        raise ValueError(f"object {o.name!r} does not fit inside the room at {o.position}")
    if o.size[2] >= height:
        raise ValueError(f"object {o.name!r} is taller than the room")


def _overlaps(o: ObjectSpec, rect: tuple[tuple[float, float], tuple[float, float]]) -> bool:
    """Whether the object's (turned) footprint overlaps the axis-aligned ``rect``
    ((x0, x1), (y0, y1)), building frame: a separating-axis test on the four edge directions."""
    (x0, x1), (y0, y1) = rect
    rx, ry = (x1 - x0) / 2, (y1 - y0) / 2
    dx, dy = o.position[0] - (x0 + x1) / 2, o.position[1] - (y0 + y1) / 2
    yaw = math.radians(o.yaw_deg)
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = o.size[0] / 2, o.size[1] / 2
    return not (
        abs(dx) > abs(c) * hx + abs(s) * hy + rx
        or abs(dy) > abs(s) * hx + abs(c) * hy + ry
        or abs(c * dx + s * dy) > hx + abs(c) * rx + abs(s) * ry
        or abs(-s * dx + c * dy) > hy + abs(s) * rx + abs(c) * ry
    )


def _solid_at(spec: SceneSpec, position: Float3) -> str | None:
    """What solid (a wall, a slab, an object) the building-frame point is inside, if any."""
    b = spec.building
    x, y, z = position
    X, Y = b.length / 2 + b.wall_thickness, b.width / 2 + b.wall_thickness
    in_footprint = abs(x) < X and abs(y) < Y
    in_room = abs(x) < b.length / 2 and abs(y) < b.width / 2
    on_ground = abs(x) < X + b.ground_margin and abs(y) < Y + b.ground_margin
    if z <= 0 and on_ground:
        return "the ground"
    if in_footprint and not in_room and z < b.height:
        return "a wall"
    if in_footprint and b.ceiling and b.height <= z <= b.height + b.ceiling_thickness:
        return "the ceiling"
    for k, part in enumerate(b.partitions):
        (x0, x1), (y0, y1) = part.footprint(b)
        along = x if part.axis == "x" else y
        in_opening = any(
            abs(along - o.centre) < o.width / 2 and o.sill < z < o.sill + o.height
            for o in part.openings
        )
        if x0 <= x <= x1 and y0 <= y <= y1 and 0 < z < b.height and not in_opening:
            return f"building.partitions[{k}]"
    for o in spec.objects:
        yaw = math.radians(o.yaw_deg)
        dx, dy = x - o.position[0], y - o.position[1]
        u = math.cos(yaw) * dx + math.sin(yaw) * dy
        v = -math.sin(yaw) * dx + math.cos(yaw) * dy
        if abs(u) <= o.size[0] / 2 and abs(v) <= o.size[1] / 2 and 0 <= z <= o.size[2]:
            return f"object {o.name!r}"
    return None
