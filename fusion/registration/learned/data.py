"""Training and benchmark pairs generated on the fly from the synthetic generator's objects
(bench, statue, crate of :mod:`fusion.synth.meshes`, random sizes) and small procedural scenes
(boxes, ellipsoids and cylinders on a floor patch): surface samples of the same meshes drawn
independently for source and target, then partial cropping, density change, noise and a
random similarity. Pairs can also be cut from the user's own point clouds (``clouds``): a
random region of a random cloud, split into two disjoint random halves. Numpy only (no
torch)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from pydantic import Field, field_validator
from scipy.spatial import cKDTree

from fusion.config import StrictModel
from fusion.geometry import random_rotation, rotation_from_quaternion
from fusion.registration.learned.common import normalise, pick_points
from fusion.synth.meshes import _SHAPES, box_mesh, cylinder_mesh, ellipsoid_mesh
from fusion.types import F64, Sim3

Mesh = tuple[np.ndarray, np.ndarray]


class PairSpec(StrictModel):
    """How training / validation / benchmark pairs are made."""

    min_overlap: float = Field(default=0.6, gt=0, le=1)
    """The source keeps a share U(min_overlap, 1) of the object (cut by a random plane)."""
    target_crop: float = Field(default=0.9, gt=0, le=1)
    """The target keeps a share U(target_crop, 1) (cut by another plane)."""
    max_rotation_deg: float = Field(default=180.0, gt=0, le=180)
    """Random rotation angle up to this (uniform axis); 180: any rotation."""
    max_noise: float = Field(default=0.01, ge=0)
    """Gaussian noise sigma up to this share of the object's size, per cloud."""
    density_ratio: float = Field(default=3.0, ge=1)
    """Source / target point counts differ by up to this factor either way."""
    sample_points: tuple[int, int] = (1500, 4000)
    """Range of the target's surface sample count before density change."""
    floor_probability: float = Field(default=0.6, ge=0, le=1)
    """Chance that the object stands on a floor patch (both clouds see it)."""
    scene_probability: float = Field(default=0.35, ge=0, le=1)
    """Chance of a procedural scene (3-5 primitives on a floor) instead of one object."""
    translation: float = Field(default=5.0, ge=0)
    """Translation range of the random similarity, in object sizes."""
    scale_range: tuple[float, float] = (0.2, 5.0)
    """Log-uniform range of the random scale."""
    clouds: list[str] = Field(default_factory=list)
    """Your own point clouds (any format fusion reads: PLY, LAS/LAZ, PCD, E57, ...) to cut
    pairs from, besides or instead of the synthetic shapes. A pair's "object" is the
    `region_points` points nearest a random point of a random cloud; source and target are
    drawn from two disjoint random halves of it, then cropped, resampled, noised and moved
    as above. Validation pairs come from the same clouds (other regions and draws)."""
    cloud_probability: float = Field(default=1.0, ge=0, le=1)
    """Share of the pairs cut from `clouds` (when there are any); the rest are synthetic."""
    region_points: int = Field(default=20_000, gt=100)
    """Points of the region a pair is cut from (set it to an object's worth of your scans)."""
    cloud_max_points: int = Field(default=1_000_000, gt=100)
    """Each cloud is read (evenly thinned, in bounded memory) to at most this many points."""
    symmetry_points: int = Field(default=0, ge=0)
    """Points of the whole-surface sample in which each synthetic object's self-symmetries
    are found (:func:`fusion.metrics.symmetry.self_symmetries`): the equivalent truths a
    pair is scored against, in the loss and the validation figures (a box without its
    bottom looks the same after a half turn). 0 (default, as the committed models were
    trained): one truth per pair. 2000 is enough for training (the benchmark uses 4000);
    the search costs about 50 ms an object, so training then shares each object among
    several pairs (:class:`ObjectPool`). Pairs cut from `clouds` have one truth."""

    @field_validator("clouds")
    @classmethod
    def _clouds_exist(cls, paths: list[str]) -> list[str]:
        missing = [p for p in paths if not Path(p).expanduser().is_file()]
        if missing:
            raise ValueError(f"no such file: {', '.join(missing)} (a point cloud fusion reads)")
        return [str(Path(p).expanduser()) for p in paths]


@dataclass
class Pair:
    """source (N, 3) in its own frame, target (M, 3), truth ``T_target_source``, object size
    (target units: the target's bounding-box diagonal), and the object's self-symmetries in
    the target frame (identity first): ``S @ T_target_source`` for each is an equally true
    answer."""

    source: F64
    target: F64
    T_target_source: Sim3
    object_size: float
    symmetries: tuple[Sim3, ...] = (Sim3.identity(),)

    def truths(self) -> list[Sim3]:
        """The equivalent truths ``S @ T_target_source``, the plain truth first."""
        return [S @ self.T_target_source for S in self.symmetries]


def _merge(meshes: list[Mesh]) -> Mesh:
    vs, ts, off = [], [], 0
    for v, t in meshes:
        vs.append(v)
        ts.append(t + off)
        off += len(v)
    return np.concatenate(vs), np.concatenate(ts)


def _floor(lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator) -> Mesh:
    half = 0.5 * (hi[:2] - lo[:2]) * rng.uniform(1.3, 2.2) + 0.2
    c = 0.5 * (lo[:2] + hi[:2]) + rng.uniform(-0.2, 0.2, 2) * half
    v = np.array(
        [
            [c[0] - half[0], c[1] - half[1], 0.0],
            [c[0] + half[0], c[1] - half[1], 0.0],
            [c[0] + half[0], c[1] + half[1], 0.0],
            [c[0] - half[0], c[1] + half[1], 0.0],
        ]
    )
    return v, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)


def _object(rng: np.random.Generator) -> Mesh:
    kind = rng.choice(["bench", "statue", "box"])
    size = {
        "bench": (rng.uniform(1.0, 2.2), rng.uniform(0.35, 0.6), rng.uniform(0.4, 0.55)),
        "statue": (rng.uniform(0.5, 1.0), rng.uniform(0.4, 0.8), rng.uniform(1.2, 2.2)),
        "box": tuple(rng.uniform(0.3, 1.2, 3)),
    }[str(kind)]
    meshes = [m for _, _, ms in _SHAPES[str(kind)](np.asarray(size)) for m in ms]
    return _merge(meshes)


def _scene(rng: np.random.Generator) -> Mesh:
    meshes: list[Mesh] = []
    for _ in range(int(rng.integers(3, 6))):
        x, y = rng.uniform(-1.2, 1.2, 2)
        kind = rng.integers(3)
        if kind == 0:
            h = rng.uniform(0.1, 0.9, 3)
            meshes.append(box_mesh((x - h[0], y - h[1], 0.0), (x + h[0], y + h[1], 2 * h[2])))
        elif kind == 1:
            a = rng.uniform(0.1, 0.5, 3)
            meshes.append(ellipsoid_mesh((x, y, a[2]), tuple(a)))
        else:
            meshes.append(cylinder_mesh((x, y, 0.0), rng.uniform(0.05, 0.3), rng.uniform(0.3, 1.8)))
    return _merge(meshes)


def random_mesh(rng: np.random.Generator, spec: PairSpec) -> Mesh:
    """An object or a small scene (metres, z up, standing on z = 0), maybe with a floor."""
    v, t = _scene(rng) if rng.random() < spec.scene_probability else _object(rng)
    yaw = rng.uniform(0, 2 * np.pi)
    c, s = np.cos(yaw), np.sin(yaw)
    v = v @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
    keep = v[t][:, :, 2].max(axis=1) > 1e-6  # faces lying on z = 0 are never seen
    t = t[keep]
    if rng.random() < spec.floor_probability:
        v, t = _merge([(v, t), _floor(v.min(0), v.max(0), rng)])
    return v, t


def sample_surface(mesh: Mesh, n: int, rng: np.random.Generator) -> F64:
    """``n`` points uniformly on the triangles of ``mesh`` (area-weighted)."""
    v, t = mesh
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    tri = rng.choice(len(t), n, p=area / area.sum())
    u, w = rng.random((2, n))
    flip = u + w > 1
    u[flip], w[flip] = 1 - u[flip], 1 - w[flip]
    return a[tri] + u[:, None] * (b[tri] - a[tri]) + w[:, None] * (c[tri] - a[tri])


def _crop(xyz: F64, keep: float, rng: np.random.Generator) -> F64:
    if keep >= 1:
        return xyz
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    d = (xyz - xyz.mean(0)) @ u
    return xyz[d <= np.quantile(d, keep)]


def _rotation(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    if max_deg >= 180:
        return random_rotation(rng)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    half = np.radians(rng.uniform(0, max_deg)) / 2
    return rotation_from_quaternion((np.cos(half), *(np.sin(half) * axis)))


@lru_cache(maxsize=8)
def _load_cloud(path: str, max_points: int) -> tuple[F64, cKDTree]:
    """The points of ``path`` (thinned to ``max_points``) and their KD-tree, read once.

    Raises:
        InputError: the file cannot be read (names it).
    """
    from fusion.errors import InputError
    from fusion.registration.reading import read_points

    xyz = read_points(path, max_points=max_points).xyz
    if len(xyz) < 100:
        raise InputError(path, f"{len(xyz)} points", expected="at least 100 points to cut pairs")
    return xyz, cKDTree(xyz)


def _cloud_sampler(
    rng: np.random.Generator, spec: PairSpec
) -> tuple[Callable[[int], F64], Callable[[int], F64]]:
    """Samplers (count → points) of target and source from a random region of a random one
    of ``spec.clouds``: two disjoint random halves of its ``region_points`` points."""
    xyz, tree = _load_cloud(spec.clouds[int(rng.integers(len(spec.clouds)))], spec.cloud_max_points)
    k = min(spec.region_points, len(xyz))
    _, idx = tree.query(xyz[int(rng.integers(len(xyz)))], k=k)
    region = xyz[rng.permutation(np.atleast_1d(idx))]
    halves = region[: k // 2], region[k // 2 :]

    def draw(half: F64) -> Callable[[int], F64]:
        # no repeats (a repeated point is its own nearest neighbour): at most the half
        return lambda n: half[rng.choice(len(half), min(n, len(half)), replace=False)]

    return draw(halves[0]), draw(halves[1])


SynthObject = tuple[Mesh, tuple[Sim3, ...]]
"""A synthetic object's mesh and its self-symmetries (identity first)."""


def random_object(rng: np.random.Generator, spec: PairSpec) -> SynthObject:
    """A random mesh (:func:`random_mesh`) and its self-symmetries."""
    mesh = random_mesh(rng, spec)
    return mesh, _symmetries(mesh, spec.symmetry_points)


class ObjectPool:
    """Synthetic objects shared by the pairs of nearby training steps.

    Finding an object's symmetries costs about 50 ms (2,000 points), 17 times the rest of a
    pair (3 ms), so each object serves about ``8 × steps_per_object / slots`` pairs of a
    batch of 8 (each pair with its own sampling, crops, noise, density and pose). Slot ``k``
    holds one object from step ``e × steps_per_object − offset_k`` to the next such step (the
    offsets stagger the renewals), drawn from ``(seed, k, e)`` alone: which objects a step
    sees depends only on the seed and the step, so a resumed run sees the same pairs.
    """

    def __init__(
        self, spec: PairSpec, seed: int, *, slots: int = 64, steps_per_object: int = 64
    ) -> None:
        self.spec, self.seed = spec, seed
        self.slots, self.steps = slots, steps_per_object
        self._objects: dict[tuple[int, int], SynthObject] = {}

    def draw(self, rng: np.random.Generator, step: int) -> SynthObject:
        """An object for a pair of training step ``step``."""
        k = int(rng.integers(self.slots))
        key = (k, (step + k * self.steps // self.slots) // self.steps)
        if key not in self._objects:
            for old in [o for o in self._objects if o[0] == k]:
                del self._objects[old]
            self._objects[key] = random_object(
                np.random.default_rng([self.seed, 104729, *key]), self.spec
            )
        return self._objects[key]


def make_pair(
    rng: np.random.Generator,
    spec: PairSpec,
    objects: Callable[[np.random.Generator], SynthObject] | None = None,
) -> Pair:
    """One pair: source = cropped, resampled, noisy copy of the mesh (or a region of one of
    ``spec.clouds``) in a random similarity frame; target = an independent sample of the same
    surface, lightly cropped, metric. ``objects``: where the synthetic objects come from
    (default: a new one, :func:`random_object`)."""
    symmetries: tuple[Sim3, ...] = (Sim3.identity(),)
    if spec.clouds and rng.random() < spec.cloud_probability:
        sample_t, sample_s = _cloud_sampler(rng, spec)
    else:
        mesh, symmetries = (objects or (lambda r: random_object(r, spec)))(rng)
        sample_t = sample_s = lambda n: sample_surface(mesh, n, rng)
    n_t = int(rng.integers(*spec.sample_points))
    ratio = np.exp(rng.uniform(-np.log(spec.density_ratio), np.log(spec.density_ratio)))
    n_s = max(200, int(n_t * ratio))
    tgt = _crop(sample_t(n_t), rng.uniform(spec.target_crop, 1.0), rng)
    src = _crop(sample_s(n_s), rng.uniform(spec.min_overlap, 1.0), rng)
    size = float(np.linalg.norm(tgt.max(0) - tgt.min(0)))
    tgt = tgt + rng.normal(0, rng.uniform(0, spec.max_noise) * size, tgt.shape)
    src = src + rng.normal(0, rng.uniform(0, spec.max_noise) * size, src.shape)
    scale = np.exp(rng.uniform(*np.log(spec.scale_range)))
    c = tgt.mean(0)
    R = _rotation(rng, spec.max_rotation_deg)
    t = rng.uniform(-1, 1, 3) * spec.translation * size
    # T_source_target: rotate about the target centroid, then scale and shift.
    T_st = Sim3(1.0 / scale, np.eye(3), t) @ Sim3(1.0, R, c - R @ c)
    return Pair(T_st.apply(src), tgt, T_st.inverse(), size, symmetries)


def _symmetries(mesh: Mesh, points: int) -> tuple[Sim3, ...]:
    """Self-symmetries of ``mesh`` (its frame is the target's) from an even sample of
    ``points`` of its whole surface (its own generator: the pair stream stays as it was);
    ``points`` 0: the identity alone."""
    from fusion.metrics.symmetry import self_symmetries

    if not points:
        return (Sim3.identity(),)
    return tuple(self_symmetries(sample_surface(mesh, points, np.random.default_rng(0))))


def network_batch(
    pairs: list[Pair], points: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Network inputs of ``pairs`` as at inference (random ``points`` per cloud, normalised):
    source (B, P, 3) and target (B, P, 3) float32, and the K equivalent truths of each pair
    in the normalised frames (:meth:`Pair.truths`; K the most of any pair, the others
    repeat their plain truth): scale (B, K), R (B, K, 3, 3), t (B, K, 3)."""
    xs, xt, truths = [], [], []
    for p in pairs:
        a, T_s = normalise(pick_points(p.source, points, rng))
        b, T_t = normalise(pick_points(p.target, points, rng))
        xs.append(a)
        xt.append(b)
        truths.append([T_t @ T @ T_s.inverse() for T in p.truths()])
    k = max(len(ts) for ts in truths)
    truths = [ts + [ts[0]] * (k - len(ts)) for ts in truths]
    f = np.float32
    ss = np.asarray([[T.scale for T in ts] for ts in truths], f)
    Rs = np.asarray([[T.R for T in ts] for ts in truths], f)
    tt = np.asarray([[T.t for T in ts] for ts in truths], f)
    return np.stack(xs), np.stack(xt), ss, Rs, tt


def held_out_pairs(n: int, spec: PairSpec, seed: int) -> list[Pair]:
    """``n`` pairs of a fixed seed (validation and benchmark sets use seeds training never
    draws: training streams use ``seed`` of the training config, these their own)."""
    rng = np.random.default_rng([seed, 7919])
    return [make_pair(rng, spec) for _ in range(n)]
