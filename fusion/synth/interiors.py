"""Synthetic building interiors for registration benchmarks and tests: rooms, corridors, bare
corners, a wall and its floor, rows of identical bays, sampled directly on their surfaces.

Every surface is an axis-aligned rectangle of the building frame (x, y horizontal, z up), with
optional rectangular holes (door openings); points are drawn uniformly on the surfaces at a
given density (points per m²), without occlusion, then the whole scene is turned by a yaw and
moved. A :class:`InteriorPair` is a target crop (a sphere) and a source sub-crop of it moved by
a random similarity, with the truth and whether the pair is degenerate by construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from fusion.geometry import random_rotation
from fusion.types import F64, Sim3

Kind = Literal["room", "corridor", "corner", "wall_floor", "bays"]
KINDS: tuple[Kind, ...] = ("room", "corridor", "corner", "wall_floor", "bays")
DEGENERATE: frozenset[str] = frozenset({"corridor", "corner", "wall_floor", "bays"})
"""Kinds that are degenerate (a direction not constrained) or repetitive by construction."""


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle: ``axis`` is its normal's axis (0, 1, 2) at ``offset``; it
    spans ``lo``..``hi`` in the other two axes (in increasing axis order); ``holes`` are
    (lo, hi) pairs of the same two axes where there is no surface."""

    axis: int
    offset: float
    lo: tuple[float, float]
    hi: tuple[float, float]
    holes: tuple[tuple[tuple[float, float], tuple[float, float]], ...] = ()

    @property
    def area(self) -> float:
        """Area in m² (holes included)."""
        return (self.hi[0] - self.lo[0]) * (self.hi[1] - self.lo[1])

    def sample(self, rng: np.random.Generator, density: float) -> F64:
        """(K, 3) points uniformly on the rectangle outside its holes, ``density`` per m²."""
        n = int(rng.poisson(self.area * density))
        uv = rng.uniform(self.lo, self.hi, (n, 2))
        keep = np.ones(n, bool)
        for (a0, b0), (a1, b1) in self.holes:
            inside = (uv[:, 0] >= a0) & (uv[:, 0] <= a1) & (uv[:, 1] >= b0) & (uv[:, 1] <= b1)
            keep &= ~inside
        uv = uv[keep]
        out = np.empty((len(uv), 3))
        others = [a for a in range(3) if a != self.axis]
        out[:, self.axis] = self.offset
        out[:, others[0]] = uv[:, 0]
        out[:, others[1]] = uv[:, 1]
        return out


def box_rects(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> list[Rect]:
    """The four sides and the top of a box standing on the floor (no bottom face)."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    return [
        Rect(0, x0, (y0, z0), (y1, z1)),
        Rect(0, x1, (y0, z0), (y1, z1)),
        Rect(1, y0, (x0, z0), (x1, z1)),
        Rect(1, y1, (x0, z0), (x1, z1)),
        Rect(2, z1, (x0, y0), (x1, y1)),
    ]


@dataclass
class Interior:
    """A scene: its rectangles (building frame), the yaw and shift into the scene frame, and
    where crops should centre (scene frame)."""

    kind: Kind
    rects: list[Rect]
    centre: F64
    source_centres: list[F64] = field(default_factory=list)

    def sample(self, rng: np.random.Generator, density: float) -> F64:
        """(N, 3) points on every rectangle at ``density`` per m²."""
        return np.concatenate([r.sample(rng, density) for r in self.rects])


def room(rng: np.random.Generator) -> Interior:
    """A room (4–6 × 3.5–5 × 2.6–3 m) with walls, floor, ceiling, one or two door openings,
    2–4 boxes and 0–2 columns; crops centre on the boxes and columns."""
    w, d, h = rng.uniform(4, 6), rng.uniform(3.5, 5), rng.uniform(2.6, 3.0)
    doors = []
    for _ in range(int(rng.integers(1, 3))):
        a = rng.uniform(0.3, w - 1.3)
        doors.append(((a, 0.0), (a + 0.9, 2.1)))
    rects = [
        Rect(2, 0.0, (0, 0), (w, d)),
        Rect(2, h, (0, 0), (w, d)),
        Rect(1, 0.0, (0, 0), (w, h), holes=tuple(doors)),
        Rect(1, d, (0, 0), (w, h)),
        Rect(0, 0.0, (0, 0), (d, h)),
        Rect(0, w, (0, 0), (d, h)),
    ]
    centres = []
    for _ in range(int(rng.integers(2, 5))):
        sx, sy, sz = rng.uniform(0.3, 1.2), rng.uniform(0.3, 1.0), rng.uniform(0.3, 1.5)
        x, y = rng.uniform(0.2, w - sx - 0.2), rng.uniform(0.2, d - sy - 0.2)
        rects += box_rects((x, y, 0.0), (x + sx, y + sy, sz))
        centres.append(np.array([x + sx / 2, y + sy / 2, 1.0]))
    for _ in range(int(rng.integers(0, 3))):
        x, y, r = rng.uniform(0.5, w - 0.5), rng.uniform(0.5, d - 0.5), rng.uniform(0.1, 0.2)
        rects += box_rects((x - r, y - r, 0.0), (x + r, y + r, h))[:4]
        centres.append(np.array([x, y, 1.2]))
    return Interior("room", rects, np.array([w / 2, d / 2, h / 2]), centres)


def corridor(rng: np.random.Generator) -> Interior:
    """A bare corridor (two parallel walls, floor and ceiling) 20 m long along x."""
    length, w, h = 20.0, rng.uniform(1.6, 2.4), rng.uniform(2.4, 2.8)
    rects = [
        Rect(2, 0.0, (0, 0), (length, w)),
        Rect(2, h, (0, 0), (length, w)),
        Rect(1, 0.0, (0, 0), (length, h)),
        Rect(1, w, (0, 0), (length, h)),
    ]
    c = np.array([length / 2, w / 2, h / 2])
    return Interior("corridor", rects, c, [c])


def corner(rng: np.random.Generator) -> Interior:
    """A bare corner: the floor and two walls meeting at the origin (nothing fixes the size)."""
    h = rng.uniform(2.5, 3.0)
    rects = [
        Rect(2, 0.0, (0, 0), (6, 6)),
        Rect(0, 0.0, (0, 0), (6, h)),
        Rect(1, 0.0, (0, 0), (6, h)),
    ]
    c = np.array([1.2, 1.2, 1.0])
    return Interior("corner", rects, c, [c])


def wall_floor(rng: np.random.Generator) -> Interior:
    """One long wall (along x) and its floor: nothing fixes the position along the wall."""
    h = rng.uniform(2.5, 3.0)
    rects = [Rect(2, 0.0, (0, 0), (20, 5)), Rect(1, 0.0, (0, 0), (20, h))]
    c = np.array([10.0, 1.2, 1.0])
    return Interior("wall_floor", rects, c, [c])


def bays(rng: np.random.Generator) -> Interior:
    """A row of identical bays along x (1.6–2.2 m wide): a floor, a back wall, partitions with
    the same opening, and the same box in each bay (a slide by one bay fits as well)."""
    pitch, d, h = rng.uniform(1.6, 2.2), rng.uniform(2.5, 3.5), rng.uniform(2.4, 2.8)
    n = 12
    rects = [Rect(2, 0.0, (0, 0), (n * pitch, d)), Rect(1, d, (0, 0), (n * pitch, h))]
    bx, by, bz = 0.35 * pitch, 0.5, rng.uniform(0.4, 0.9)
    for k in range(n + 1):
        rects.append(Rect(0, k * pitch, (0, 0), (d, h), holes=(((0.0, 0.0), (0.8, 2.0)),)))
        if k < n:
            x = k * pitch + 0.3 * pitch
            rects += box_rects((x, d - by - 0.1, 0.0), (x + bx, d - 0.1, bz))
    c = np.array([n * pitch / 2 + 0.5 * pitch, d / 2, h / 2])
    return Interior("bays", rects, c, [c])


BUILDERS = {
    "room": room,
    "corridor": corridor,
    "corner": corner,
    "wall_floor": wall_floor,
    "bays": bays,
}
"""The scene builder of each kind."""


@dataclass
class InteriorPair:
    """A registration pair from an interior.

    Attributes:
        kind: the scene kind; ``degenerate``: whether it is degenerate by construction.
        source: (N, 3) the source sub-crop in its own (random) frame.
        target: (M, 3) the target crop (metric, scene frame).
        T_target_source: the truth.
        overlap: the source crop's share of the target crop's points.
        size: the target crop's diameter (m).
    """

    kind: Kind
    degenerate: bool
    source: F64
    target: F64
    T_target_source: Sim3
    overlap: float
    size: float


def make_interior_pair(
    kind: Kind,
    rng: np.random.Generator,
    *,
    target_points: int = 100_000,
    source_points: int = 30_000,
    target_radius_m: float = 3.0,
    source_radius_m: float = 1.75,
    scale_range: tuple[float, float] = (0.05, 20.0),
    noise_m: float = 0.002,
    density_per_m2: float = 4000.0,
) -> InteriorPair:
    """A target crop (a sphere of ``target_radius_m`` about the scene's crop centre, shifted
    by up to a third of the spare radius) with about ``target_points`` points, and a source
    sub-crop (``source_radius_m`` about one of the scene's source centres) with about
    ``source_points`` points (both drawn from surfaces sampled at ``density_per_m2``),
    Gaussian noise ``noise_m`` on both, moved by a random similarity
    (log-uniform scale in ``scale_range``, any rotation, translation ±100)."""
    scene = BUILDERS[kind](rng)
    yaw = Sim3.from_yaw(rng.uniform(0, 2 * math.pi))
    c_s = yaw.apply(scene.source_centres[int(rng.integers(len(scene.source_centres)))])
    dense = yaw.apply(scene.sample(rng, density_per_m2))
    c_t = c_s + _random_offset(rng, (target_radius_m - source_radius_m) / 3)
    in_t = np.linalg.norm(dense - c_t, axis=1) <= target_radius_m
    in_s = in_t & (np.linalg.norm(dense - c_s, axis=1) <= source_radius_m)
    overlap = float(in_s.sum() / max(in_t.sum(), 1))
    target = _thin(dense[in_t], target_points, rng)
    target = target + rng.normal(0, noise_m, target.shape)
    src = _thin(dense[in_s], source_points, rng)
    src = src + rng.normal(0, noise_m, src.shape)
    s = math.exp(rng.uniform(math.log(scale_range[0]), math.log(scale_range[1])))
    T_source_target = Sim3(1.0 / s, random_rotation(rng), rng.uniform(-100, 100, 3))
    return InteriorPair(
        kind,
        kind in DEGENERATE,
        T_source_target.apply(src),
        target,
        T_source_target.inverse(),
        overlap,
        2 * target_radius_m,
    )


def _random_offset(rng: np.random.Generator, radius: float) -> F64:
    """A random horizontal offset of length up to ``radius``."""
    a, r = rng.uniform(0, 2 * math.pi), rng.uniform(0, radius)
    return np.array([r * math.cos(a), r * math.sin(a), 0.0])


def _thin(xyz: F64, n: int, rng: np.random.Generator) -> F64:
    """At most ``n`` of the points, at random."""
    return xyz if len(xyz) <= n else xyz[rng.choice(len(xyz), n, replace=False)]
