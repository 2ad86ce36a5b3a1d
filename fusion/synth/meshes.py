"""Scene geometry: the building and the objects as Open3D triangle meshes, with their truth.

Everything returned here is in the **lidar_local** frame (see :mod:`fusion.synth.spec`):
metres, z up, floor top at z = 0, the building's interior centred on the origin and rotated
about z by ``building.yaw_deg``. The georeferenced offset is added only when LiDAR points are
written, in float64.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from fusion.synth.spec import BuildingSpec, ObjectSpec, PartitionSpec, SceneSpec

F64 = NDArray[np.float64]
I32 = NDArray[np.int32]

CLASS_OBJECT = 1
"""LAS classification of object points."""
CLASS_GROUND = 2
"""LAS classification of floor and ground points."""
CLASS_BUILDING = 6
"""LAS classification of wall and ceiling points."""

_SPHERE_RESOLUTION = 24
_CYLINDER_RESOLUTION = 32

Mesh = tuple[F64, I32]
"""(V, 3) float64 vertices and (T, 3) int32 triangle indices."""
Span = tuple[float, float, float, float]
"""A solid piece of a wall: (along0, along1, z0, z1), m."""
Hole = tuple[float, float, float, float]
"""An opening through a wall: (centre, width, sill, height), m."""


@dataclass(frozen=True)
class Part:
    """One piece of the scene that is ray-cast as its own geometry.

    Attributes:
        name: e.g. ``"wall_south"``, ``"statue/figure"``.
        material: texture palette key (see :mod:`fusion.synth.texture`).
        object_id: 0 for the building and ground, ``1 + index`` for ``spec.objects[index]``.
        classification: LAS class (1 object, 2 ground/floor, 6 building).
        vertices: (V, 3) float64 vertex positions, lidar_local frame, m.
        triangles: (T, 3) int32 vertex indices (outward winding).
    """

    name: str
    material: str
    object_id: int
    classification: int
    vertices: F64
    triangles: I32


@dataclass(frozen=True)
class ObjectTruth:
    """An object's identity and its true oriented bounding box (lidar_local frame).

    Attributes:
        name: the spec's name.
        type: ``bench`` / ``statue`` / ``box``.
        object_id: the ``object_id`` of its LiDAR and photo-cloud points.
        size: (3,) length, width, height of the box, m (measured from the mesh).
        centre: (3,) box centre, m.
        axes: (3, 3) unit box axes as columns (length, width, up).
        yaw_deg: heading of the length axis, degrees counter-clockwise from local x.
    """

    name: str
    type: str
    object_id: int
    size: F64
    centre: F64
    axes: F64
    yaw_deg: float

    def contains(self, xyz: F64, margin: float = 0.0) -> NDArray[np.bool_]:
        """(N,) mask of the (N, 3) lidar_local points inside the box grown by ``margin`` m."""
        local = (np.asarray(xyz, dtype=np.float64) - self.centre) @ self.axes
        return np.all(np.abs(local) <= self.size / 2 + margin, axis=1)

    @property
    def half_diagonal(self) -> float:
        """Half the box diagonal, m."""
        return float(np.linalg.norm(self.size) / 2)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (as in truth.json)."""
        return {
            "name": self.name,
            "type": self.type,
            "id": self.object_id,
            "size": {
                "length": float(self.size[0]),
                "width": float(self.size[1]),
                "height": float(self.size[2]),
            },
            "box": {
                "centre": self.centre.tolist(),
                "axes": self.axes.tolist(),
                "half_extents": (self.size / 2).tolist(),
            },
            "yaw_deg": self.yaw_deg,
        }


@dataclass(frozen=True)
class WallTruth:
    """The interior face of one wall: ``normal · x = offset`` (lidar_local frame).

    Attributes:
        name: ``south`` / ``east`` / ``north`` / ``west``.
        normal: (3,) horizontal unit normal pointing out of the room.
        offset: plane offset, m.
        azimuth_deg: direction of ``normal``, degrees counter-clockwise from local x, [0, 360).
    """

    name: str
    normal: F64
    offset: float
    azimuth_deg: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: every field under its own name, the ``normal`` array as a list (the
        dataclass's field list is the one place that names them)."""
        return {**asdict(self), "normal": self.normal.tolist()}


@dataclass(frozen=True)
class PartitionTruth:
    """One interior partition: its two faces ``normal · x = offset`` (lidar_local frame) and
    where it stands in the building frame.

    Attributes:
        index: its index in ``building.partitions``.
        axis: ``x`` or ``y``, the building-frame axis it runs along.
        span: (start, end) along that axis, building frame, m.
        thickness: m.
        normal: (3,) horizontal unit normal of its faces, along the building's +y (an ``x``
            partition) or +x (a ``y`` one), lidar_local frame.
        offsets: (low, high) plane offsets of its two faces along ``normal``, m.
        azimuth_deg: direction of ``normal``, degrees counter-clockwise from local x, [0, 360).
        openings: its doors and windows as (centre, width, sill, height), m.
    """

    index: int
    axis: str
    span: tuple[float, float]
    thickness: float
    normal: F64
    offsets: tuple[float, float]
    azimuth_deg: float
    openings: tuple[Hole, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (as in truth.json's ``building.partitions``)."""
        return {
            **asdict(self),
            "span": list(self.span),
            "normal": self.normal.tolist(),
            "offsets": list(self.offsets),
            "openings": [
                {"centre": c, "width": w, "sill": s, "height": h} for c, w, s, h in self.openings
            ],
        }


@dataclass(frozen=True)
class SceneGeometry:
    """All parts of the scene plus the truth about walls and objects (lidar_local frame).

    Attributes:
        parts: every ray-cast piece; its index is the part id used by the ray caster.
        objects: one entry per ``spec.objects`` item, in order.
        walls: the four outer walls' interior faces.
        R_local_building: (3, 3) rotation building frame → lidar_local.
        partitions: the interior partitions, in spec order (empty: one room).
    """

    parts: tuple[Part, ...]
    objects: tuple[ObjectTruth, ...]
    walls: tuple[WallTruth, ...]
    R_local_building: F64
    partitions: tuple[PartitionTruth, ...] = ()

    def to_open3d(self, object_ids: Sequence[int] | None = None) -> o3d.geometry.TriangleMesh:
        """The parts (all, or those whose object_id is listed) merged into one legacy mesh."""
        keep = [p for p in self.parts if object_ids is None or p.object_id in object_ids]
        vertices, triangles = _merge([(p.vertices, p.triangles) for p in keep])
        mesh = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(triangles)
        )
        mesh.compute_vertex_normals()
        return mesh


# --------------------------------------------------------------------------- primitives


def _from_o3d(mesh: o3d.geometry.TriangleMesh) -> Mesh:
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.triangles, dtype=np.int32)


def box_mesh(lo: Sequence[float], hi: Sequence[float]) -> Mesh:
    """An axis-aligned box between corners ``lo`` and ``hi`` (3,), m."""
    a, b = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    v, t = _from_o3d(o3d.geometry.TriangleMesh.create_box(*(b - a)))
    return v + a, t


def ellipsoid_mesh(centre: Sequence[float], semi_axes: Sequence[float]) -> Mesh:
    """An axis-aligned ellipsoid with the given centre (3,) and semi-axes (3,), m."""
    v, t = _from_o3d(o3d.geometry.TriangleMesh.create_sphere(1.0, _SPHERE_RESOLUTION))
    return v * np.asarray(semi_axes) + np.asarray(centre), t


def cylinder_mesh(bottom: Sequence[float], radius: float, height: float) -> Mesh:
    """A vertical closed cylinder standing on ``bottom`` (3,), m."""
    mesh = o3d.geometry.TriangleMesh.create_cylinder(radius, height, _CYLINDER_RESOLUTION, 1)
    v, t = _from_o3d(mesh)
    return v + np.asarray(bottom) + [0.0, 0.0, height / 2], t


def _merge(meshes: Sequence[Mesh]) -> Mesh:
    if not meshes:
        return np.empty((0, 3)), np.empty((0, 3), dtype=np.int32)
    starts = np.cumsum([0] + [len(v) for v, _ in meshes[:-1]])
    vertices = np.concatenate([v for v, _ in meshes])
    triangles = np.concatenate([t + s for (_, t), s in zip(meshes, starts)]).astype(np.int32)
    return vertices, triangles


def rot_z(deg: float) -> F64:
    """(3, 3) rotation about z by ``deg`` degrees (counter-clockwise seen from above)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------- building

_WALL_AZIMUTH = {"east": 0.0, "north": 90.0, "west": 180.0, "south": 270.0}


def _solid_spans(a0: float, a1: float, height: float, holes: Sequence[Hole]) -> list[Span]:
    """The solid pieces of a wall from ``a0`` to ``a1`` along it and 0..``height`` up, with the
    rectangular ``holes`` (centre, width, sill, height) cut out; holes must not overlap."""
    spans: list[Span] = []
    cursor = a0
    for centre, width, sill, h in sorted(holes):
        s0, s1 = centre - width / 2, centre + width / 2
        spans.append((cursor, s0, 0.0, height))
        if sill > 0:
            spans.append((s0, s1, 0.0, sill))
        if sill + h < height:
            spans.append((s0, s1, sill + h, height))
        cursor = s1
    spans.append((cursor, a1, 0.0, height))
    return [s for s in spans if s[1] - s[0] > 1e-9 and s[3] - s[2] > 1e-9]


def _span_boxes(spans: list[Span], along_x: bool, n0: float, n1: float) -> list[Mesh]:
    """Boxes of the ``spans`` of a wall whose faces lie at ``n0`` and ``n1`` across it."""
    if along_x:
        return [box_mesh((s0, n0, z0), (s1, n1, z1)) for s0, s1, z0, z1 in spans]
    return [box_mesh((n0, s0, z0), (n1, s1, z1)) for s0, s1, z0, z1 in spans]


def _wall_boxes(b: BuildingSpec, wall: str) -> list[Mesh]:
    """Boxes of one outer wall with its openings cut out (building frame)."""
    L, W, H, t = b.length, b.width, b.height, b.wall_thickness
    along_x = wall in ("south", "north")
    a0, a1 = (-L / 2 - t, L / 2 + t) if along_x else (-W / 2, W / 2)
    n0, n1 = {
        "south": (-W / 2 - t, -W / 2),
        "north": (W / 2, W / 2 + t),
        "east": (L / 2, L / 2 + t),
        "west": (-L / 2 - t, -L / 2),
    }[wall]
    holes = [(o.centre, o.width, o.sill, o.height) for o in b.openings if o.wall == wall]
    return _span_boxes(_solid_spans(a0, a1, H, holes), along_x, n0, n1)


def _partition_boxes(b: BuildingSpec, p: PartitionSpec) -> list[Mesh]:
    """Boxes of one interior partition with its openings cut out (building frame)."""
    a0, a1 = p.span(b)
    n0, n1 = p.across()
    holes = [(o.centre, o.width, o.sill, o.height) for o in p.openings]
    return _span_boxes(_solid_spans(a0, a1, b.height, holes), p.axis == "x", n0, n1)


def _ground_boxes(b: BuildingSpec) -> list[Mesh]:
    """The ground ring around the building's footprint (building frame)."""
    m = b.ground_margin
    if m <= 0:
        return []
    X, Y, z0 = b.length / 2 + b.wall_thickness, b.width / 2 + b.wall_thickness, -b.floor_thickness
    return [
        box_mesh((-X - m, -Y - m, z0), (X + m, -Y, 0.0)),
        box_mesh((-X - m, Y, z0), (X + m, Y + m, 0.0)),
        box_mesh((-X - m, -Y, z0), (-X, Y, 0.0)),
        box_mesh((X, -Y, z0), (X + m, Y, 0.0)),
    ]


def _building_parts(b: BuildingSpec, R: F64) -> list[Part]:
    X, Y = b.length / 2 + b.wall_thickness, b.width / 2 + b.wall_thickness

    def part(name: str, material: str, cls: int, meshes: list[Mesh]) -> Part:
        v, t = _merge(meshes)
        return Part(name, material, 0, cls, v @ R.T, t)

    parts = [
        part("floor", "floor", CLASS_GROUND, [box_mesh((-X, -Y, -b.floor_thickness), (X, Y, 0.0))])
    ]
    ground = _ground_boxes(b)
    if ground:
        parts.append(part("ground", "ground", CLASS_GROUND, ground))
    for wall in ("south", "east", "north", "west"):
        parts.append(part(f"wall_{wall}", "wall", CLASS_BUILDING, _wall_boxes(b, wall)))
    # Partitions come after the outer walls, so a building without them has the same parts
    # (and part indices, textures) as before partitions existed.
    for i, p in enumerate(b.partitions):
        parts.append(part(f"partition_{i}", "wall", CLASS_BUILDING, _partition_boxes(b, p)))
    if b.ceiling:
        ceiling = box_mesh((-X, -Y, b.height), (X, Y, b.height + b.ceiling_thickness))
        parts.append(part("ceiling", "ceiling", CLASS_BUILDING, [ceiling]))
    return parts


def _walls_truth(b: BuildingSpec) -> list[WallTruth]:
    walls = []
    for name in ("south", "east", "north", "west"):
        az = (_WALL_AZIMUTH[name] + b.yaw_deg) % 360.0
        n = np.array([math.cos(math.radians(az)), math.sin(math.radians(az)), 0.0])
        offset = b.length / 2 if name in ("east", "west") else b.width / 2
        walls.append(WallTruth(name, n, offset, az))
    return walls


def _partitions_truth(b: BuildingSpec) -> list[PartitionTruth]:
    out = []
    for i, p in enumerate(b.partitions):
        # an x partition's faces look along the building's +y (north), a y partition's +x
        az = ((90.0 if p.axis == "x" else 0.0) + b.yaw_deg) % 360.0
        n = np.array([math.cos(math.radians(az)), math.sin(math.radians(az)), 0.0])
        holes = tuple((o.centre, o.width, o.sill, o.height) for o in p.openings)
        out.append(PartitionTruth(i, p.axis, p.span(b), p.thickness, n, p.across(), az, holes))
    return out


# --------------------------------------------------------------------------- objects


def _bench(size: F64) -> list[tuple[str, str, list[Mesh]]]:
    length, w, h = size
    seat_t = min(0.06, 0.2 * h)
    leg_t = min(0.06, 0.05 * length)
    inset = min(0.2, 0.1 * length)
    leg_w = 0.85 * w
    seat = box_mesh((-length / 2, -w / 2, h - seat_t), (length / 2, w / 2, h))
    legs = [
        box_mesh((x - leg_t / 2, -leg_w / 2, 0.0), (x + leg_t / 2, leg_w / 2, h - seat_t))
        for x in (-length / 2 + inset, length / 2 - inset)
    ]
    bar_h = 0.12 * h
    bar = box_mesh(
        (-length / 2 + inset, -0.05 * w, 0.3 * h), (length / 2 - inset, 0.05 * w, 0.3 * h + bar_h)
    )
    return [("seat", "wood", [seat]), ("legs", "metal", [*legs, bar])]


def _statue(size: F64) -> list[tuple[str, str, list[Mesh]]]:
    length, w, h = size
    plinth_h = 0.18 * h
    plinth = box_mesh((-length / 2, -w / 2, 0.0), (length / 2, w / 2, plinth_h))
    head_r = min(0.12 * h, 0.3 * min(length, w))
    torso = ellipsoid_mesh((0.0, 0.0, plinth_h + 0.27 * h), (0.3 * length, 0.36 * w, 0.27 * h))
    neck_bottom = plinth_h + 0.5 * h
    neck = cylinder_mesh((0.0, 0.0, neck_bottom), 0.35 * head_r, h - head_r - neck_bottom)
    head = ellipsoid_mesh((0.04 * length, 0.0, h - head_r), (head_r, head_r * 0.9, head_r))
    arm = ellipsoid_mesh((0.24 * length, -0.26 * w, 0.5 * h), (0.22 * length, 0.09 * w, 0.08 * h))
    raised = ellipsoid_mesh((-0.16 * length, 0.3 * w, 0.66 * h), (0.09 * length, 0.1 * w, 0.17 * h))
    book = box_mesh((0.3 * length, -0.42 * w, 0.52 * h), (0.45 * length, -0.12 * w, 0.6 * h))
    return [
        ("plinth", "stone", [plinth]),
        ("figure", "bronze", [torso, neck, head, arm, raised, book]),
    ]


def _box(size: F64) -> list[tuple[str, str, list[Mesh]]]:
    length, w, h = size
    return [("box", "crate", [box_mesh((-length / 2, -w / 2, 0.0), (length / 2, w / 2, h))])]


_SHAPES = {"bench": _bench, "statue": _statue, "box": _box}


def _object_parts(o: ObjectSpec, object_id: int, R_lb: F64) -> tuple[list[Part], ObjectTruth]:
    size = np.asarray(o.size, dtype=np.float64)
    R_bo = rot_z(o.yaw_deg)
    t_bo = np.array([o.position[0], o.position[1], 0.0])
    R = R_lb @ R_bo
    t = R_lb @ t_bo
    parts = []
    all_v = []
    for suffix, material, meshes in _SHAPES[o.type](size):
        v, tri = _merge(meshes)
        all_v.append(v)
        parts.append(
            Part(f"{o.name}/{suffix}", material, object_id, CLASS_OBJECT, v @ R.T + t, tri)
        )
    v_obj = np.concatenate(all_v)
    lo, hi = v_obj.min(axis=0), v_obj.max(axis=0)
    yaw = math.degrees(math.atan2(R[1, 0], R[0, 0])) % 360.0
    truth = ObjectTruth(
        name=o.name,
        type=o.type,
        object_id=object_id,
        size=hi - lo,
        centre=R @ ((lo + hi) / 2) + t,
        axes=R,
        yaw_deg=yaw,
    )
    return parts, truth


def build_geometry(spec: SceneSpec) -> SceneGeometry:
    """Build every mesh of the scene and the truth about its walls and objects.

    Returns:
        The geometry in the lidar_local frame (metres, z up, floor top at z = 0).
    """
    R_lb = rot_z(spec.building.yaw_deg)
    parts = _building_parts(spec.building, R_lb)
    objects = []
    for i, o in enumerate(spec.objects):
        object_parts, truth = _object_parts(o, i + 1, R_lb)
        parts.extend(object_parts)
        objects.append(truth)
    return SceneGeometry(
        tuple(parts),
        tuple(objects),
        tuple(_walls_truth(spec.building)),
        R_lb,
        tuple(_partitions_truth(spec.building)),
    )
