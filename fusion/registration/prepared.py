"""Prepared clouds and the fine chain: what every step of the registration shares.

A :class:`PreparedCloud` is one cloud downsampled and filtered for registration;
:class:`Prepared` holds both (in frames centred on their medians) and the step records;
:func:`fine_chain` runs the configured fine registrators in order.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from fusion.registration.base import build_registrator
from fusion.registration.classical.icp import IcpPointToPlane
from fusion.registration.config import PreprocessConfig, RegistrationConfig
from fusion.registration.preprocess import (
    estimate_normals,
    median_spacing,
    nn_distances,
    remove_outliers,
    subsample,
    voxel_downsample,
)
from fusion.registration.template import BaseRegistrator, Job
from fusion.types import F64, RegistrationResult, Sim3


@dataclass
class PreparedCloud:
    """A cloud ready for registration (points in its own frame, downsampled).

    Attributes:
        xyz: (K, 3) downsampled, outlier-filtered points, original coordinates.
        spacing: median point spacing of the input, its units.
        voxel: fine voxel edge used, its units.
        points_in: points before preprocessing.
    """

    xyz: F64
    spacing: float
    voxel: float
    points_in: int

    _normals: tuple[float, F64] | None = field(default=None, repr=False)

    @functools.cached_property
    def tree(self) -> cKDTree:
        """A KD-tree of ``xyz`` (built once)."""
        return cKDTree(self.xyz)

    def normals(self, radius: float) -> F64:
        """(K, 3) unit normals of ``xyz`` from neighbours within ``radius`` (its units).

        Computed once and reused while the asked radius stays within 10 % of the one they were
        computed at (the fine steps, restarts and rival of one registration ask for radii
        that differ by the small scale changes between them)."""
        if self._normals is None or abs(np.log(radius / self._normals[0])) > np.log(1.1):
            self._normals = (radius, estimate_normals(self.xyz, radius))
        return self._normals[1]


_COUNT_SAMPLE = 100_000
"""Points a large cloud's voxel count is estimated on (see :func:`prepare_cloud`)."""


def prepare_cloud(xyz: F64, cfg: PreprocessConfig, max_points: int, seed: int) -> PreparedCloud:
    """Voxel-downsample (N, 3) points at ``voxel_factor`` × their median spacing (dropping
    sparse voxels), cap the count, remove statistical outliers."""
    spacing = median_spacing(xyz, seed=seed)
    voxel = cfg.voxel_factor * spacing
    sparse = cfg.sparse_voxel_ratio
    if len(xyz) > 2 * _COUNT_SAMPLE:
        # The voxel that leaves about max_points, found on a random share of the points (the
        # filled voxels of a surface go as 1 / voxel²; two rounds, from the share's own
        # spacing), so that the whole cloud is voxelised once.
        share = subsample(xyz, _COUNT_SAMPLE, seed)
        trial = voxel * float(np.sqrt(len(xyz) / _COUNT_SAMPLE))
        for _ in range(2):
            filled = len(voxel_downsample(share, trial, sparse_ratio=sparse))
            trial *= float(np.sqrt(filled / max_points))
        voxel = max(voxel, trial)
    down = voxel_downsample(xyz, voxel, sparse_ratio=sparse)
    if len(down) > 1.5 * max_points:  # coarser voxels keep the sampling even
        voxel *= float(np.sqrt(len(down) / max_points))
        down = voxel_downsample(xyz, voxel, sparse_ratio=sparse)
    down = subsample(down, max_points, seed)
    down = remove_outliers(down, neighbours=cfg.outlier_neighbours, std_ratio=cfg.outlier_std_ratio)
    return PreparedCloud(xyz=down, spacing=spacing, voxel=voxel, points_in=len(xyz))


def step_record(name: str, res: RegistrationResult) -> dict[str, Any]:
    """The ``steps`` entry of one registrator's result."""
    return {
        "step": name,
        "time_s": res.runtime_s,
        "iterations": res.iterations,
        "converged": res.converged,
        "fitness": res.fitness,
        "inlier_rmse": res.inlier_rmse,
        "scale": res.T_target_source.scale,
    }


def near_mask(target: F64, source_in_target: F64, margin: float) -> np.ndarray:
    """(M,) mask of the target points inside the source's bounding box grown by ``margin``
    (speeds fine steps); all of them when fewer than 10 are inside."""
    lo = source_in_target.min(axis=0) - margin
    hi = source_in_target.max(axis=0) + margin
    return box_mask(target, lo, hi)


def box_mask(target: F64, lo: F64, hi: F64) -> np.ndarray:
    """(M,) mask of the target points inside the box ``lo``..``hi``; all of them when fewer
    than 10 are inside."""
    keep = np.all((target >= lo) & (target <= hi), axis=1)
    return keep if keep.sum() >= 10 else np.ones(len(target), bool)


def fine_chain(
    ps: PreparedCloud,
    pt: PreparedCloud,
    T: Sim3,
    cfg: RegistrationConfig,
    seed: int,
    *,
    first_points: int | None = None,
) -> tuple[Sim3, list[dict[str, Any]]]:
    """Run the fine registrators in order from ``T`` (centred frames); returns T and steps.

    With ``first_points`` and several steps, the first runs on a random subset of that many
    source points: it only brings the coarse alignment into the next step's range."""
    steps = []
    for i, section in enumerate(cfg.fine):
        src = ps
        if i == 0 and first_points is not None and len(cfg.fine) > 1:
            src = subset(ps, first_points, seed)
        resolution = max(pt.voxel, T.scale * src.voxel)
        near = near_mask(pt.xyz, T.apply(src.xyz), 10 * resolution)
        reg = build_registrator(section)
        if isinstance(reg, BaseRegistrator):
            job = Job(src.xyz, pt.xyz[near], T, resolution, seed + i)
            if isinstance(reg, IcpPointToPlane):  # the target's normals are computed once
                job.target_normals = pt.normals(reg.cfg.normal_radius * resolution)[near]
            res = reg.run(job)
        else:  # a plug-in that follows the Registrator protocol only
            res = reg.register(src.xyz, pt.xyz[near], T, resolution=resolution, seed=seed + i)
        steps.append(step_record(f"fine[{i}]:{section.type}", res))
        T = res.T_target_source
    return T, steps


def fitness_of(
    ps: PreparedCloud, pt: PreparedCloud, T: Sim3, cfg: RegistrationConfig
) -> tuple[float, float, F64, float]:
    """Final fitness, inlier RMSE, residuals (inf beyond 4 inlier distances), resolution."""
    resolution = max(pt.voxel, T.scale * ps.voxel)
    inlier = cfg.checks.inlier_distance * resolution
    residuals = nn_distances(T.apply(ps.xyz), pt.tree, 4 * inlier)
    inl = residuals <= inlier
    fitness = float(inl.mean())
    rmse = float(np.sqrt(np.mean(residuals[inl] ** 2))) if inl.any() else float("inf")
    return fitness, rmse, residuals, resolution


def subset(ps: PreparedCloud, points: int, seed: int) -> PreparedCloud:
    """``ps`` with at most ``points`` of its points (a random subset, fixed by ``seed``)."""
    return PreparedCloud(subsample(ps.xyz, points, seed), ps.spacing, ps.voxel, ps.points_in)


def inside_focus(xyz: F64, focus: tuple[F64, float]) -> np.ndarray:
    """(N,) mask of the (N, 3) points within a ``focus`` (centre, radius)."""
    return np.asarray(np.linalg.norm(xyz - focus[0], axis=1) <= focus[1])


def focused_subset(
    ps: PreparedCloud, points: int, seed: int, focus: tuple[F64, float] | None
) -> PreparedCloud:
    """:func:`subset`, but with a ``focus`` (centre, radius) half of the ``points`` drawn from
    inside it: the photographed object is a few per cent of a voxelised photo cloud whose
    floor reaches far, and a plain random subset would hold only a handful of its points."""
    if focus is None:
        return subset(ps, points, seed)
    inside = inside_focus(ps.xyz, focus)
    half = points // 2
    xyz = np.concatenate(
        [subsample(ps.xyz[inside], half, seed), subsample(ps.xyz[~inside], points - half, seed)]
    )
    return PreparedCloud(xyz, ps.spacing, ps.voxel, ps.points_in)


@dataclass
class Prepared:
    """Both clouds ready for registration, in frames centred on their medians.

    Attributes:
        ps: the prepared source (source frame minus ``c_source``).
        pt: the prepared target (target frame minus ``c_target``); :func:`focus_target`
            may replace it by a finer preparation of the part near the source.
        target_centred: (M, 3) every target point in the centred frame.
        to_source: the centring Sim3 of the source (source frame → centred).
        to_target: the centring Sim3 of the target.
        T_start: the hint mapped into the centred frames; None without a hint.
        steps: the step records so far.
        focus: the (lo, hi) corners of the box (centred target frame) that ``pt`` was
            prepared in by :func:`focus_target`; None while ``pt`` is the whole target.
        source_focus: (centre, radius) of the photographed object in the centred source
            frame (``hints.source_focus``); None without one.
        source_centred: (N, 3) every source point in the centred frame; None when not kept
            (it is, with a ``source_focus``, for the object's own fit).
        object_clouds: the source near the photographed object, prepared at up to so many
            points (the key), once per attempt (its fits, rounds and shift reuse it).
    """

    ps: PreparedCloud
    pt: PreparedCloud
    target_centred: F64
    to_source: Sim3
    to_target: Sim3
    T_start: Sim3 | None
    steps: list[dict[str, Any]]
    focus: tuple[F64, F64] | None = None
    source_focus: tuple[F64, float] | None = None
    source_centred: F64 | None = None
    object_clouds: dict[int, PreparedCloud] = field(default_factory=dict)

    def uncentred(self, T: Sim3) -> Sim3:
        """``T`` between the centred frames as T_target_source between the input frames."""
        return self.to_target.inverse() @ T @ self.to_source
