"""The one place where a registrator's ``register()`` is scaffolded: the job it is handed, the
estimate it computes, and the timing and fitness that turn the estimate into a
:class:`~fusion.types.RegistrationResult`.

A registrator subclasses :class:`BaseRegistrator` and writes only :meth:`~BaseRegistrator.solve`
(the algorithm); ``register`` and ``run`` (timing, fitness and inlier RMSE at the configured
inlier distance, packing) are shared.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from pydantic import Field
from scipy.spatial import cKDTree

from fusion.registration.base import RegistratorConfig
from fusion.registration.preprocess import fitness_rmse
from fusion.types import F64, RegistrationResult, Sim3


@dataclass
class Job:
    """What a registrator is asked to do.

    Attributes:
        source: (N, 3) source points, source frame.
        target: (M, 3) target points, target frame (its units are the output's).
        T_init: the starting T_target_source; None: no prior (global registrators search
            widely, local ones start from the identity).
        resolution: the characteristic point spacing in target units (config distances are
            multiples of it).
        seed: seed of any random sampling.
        target_normals: (M, 3) unit normals of ``target`` when the caller has them.
        target_tree: a KD-tree of ``target`` when the caller has one (else built on demand).
        scale_range: (lo, hi) target units per source unit the scale is known to lie in
            (e.g. from the cameras' height above the floor); global registrators search it
            instead of a range of their own.
        source_focus: (centre, radius) of the photographed object, source frame (from the
            cameras); global registrators may draw their samples there.
    """

    source: F64
    target: F64
    T_init: Sim3 | None
    resolution: float = 1.0
    seed: int = 0
    target_normals: F64 | None = None
    target_tree: cKDTree | None = field(default=None, repr=False)
    scale_range: tuple[float, float] | None = None
    source_focus: tuple[F64, float] | None = None

    @property
    def start(self) -> Sim3:
        """The starting transform (the identity without a prior)."""
        return self.T_init if self.T_init is not None else Sim3.identity()

    @functools.cached_property
    def tree(self) -> cKDTree:
        """A KD-tree of ``target`` (the caller's, or built once)."""
        return self.target_tree if self.target_tree is not None else cKDTree(self.target)


@dataclass
class Estimate:
    """What an algorithm found, before it is scored and timed.

    Attributes:
        T: the full T_target_source (the start composed with the refinement).
        converged: whether the method's own criterion was met.
        iterations: iterations run.
        diagnostics: method-specific extras (JSON-ready).
        fitness_rmse: the method's own (fitness, inlier RMSE) when it scores differently
            (a coarse consensus); None: fitness and RMSE at the inlier distance.
        resolution: the resolution the fitness is measured at when the method chose its own.
    """

    T: Sim3
    converged: bool
    iterations: int
    diagnostics: dict[str, Any] = field(default_factory=dict)
    fitness_rmse: tuple[float, float] | None = None
    resolution: float | None = None


class FineConfig(RegistratorConfig):
    """Base of the options of a registrator scored at an inlier distance."""

    inlier_distance: float = Field(default=2.0, gt=0)
    """Distance for the reported fitness and RMSE, in resolutions."""


C = TypeVar("C", bound=RegistratorConfig)


class BaseRegistrator(Generic[C]):
    """A configured registrator: ``solve`` is the algorithm, the rest is shared."""

    def __init__(self, cfg: C) -> None:
        self.cfg = cfg

    def register(
        self,
        source: F64,
        target: F64,
        T_target_source_init: Sim3 | None,
        *,
        resolution: float = 1.0,
        seed: int = 0,
    ) -> RegistrationResult:
        """Map (N, 3) ``source`` onto (M, 3) ``target`` from ``T_target_source_init`` (None:
        no prior); ``resolution`` in target units; returns the full transform, timed, with
        its fitness and inlier RMSE."""
        return self.run(Job(source, target, T_target_source_init, resolution, seed))

    def run(self, job: Job) -> RegistrationResult:
        """:meth:`register` on a prepared :class:`Job` (normals, KD-tree)."""
        t0 = time.perf_counter()
        est = self.solve(job)
        return pack(est, job, self.inlier_distance(), t0)

    def solve(self, job: Job) -> Estimate:
        """The algorithm (each registrator writes this one)."""
        raise NotImplementedError

    def inlier_distance(self) -> float:
        """The inlier distance of the reported fitness, in resolutions."""
        return self.cfg.inlier_distance if isinstance(self.cfg, FineConfig) else 2.0


def pack(est: Estimate, job: Job, inlier_distance: float, t0: float) -> RegistrationResult:
    """The RegistrationResult of ``est``: fitness and inlier RMSE of the mapped source at
    ``inlier_distance`` resolutions (unless the estimate brings its own), time since ``t0``."""
    if est.fitness_rmse is not None:
        fitness, rmse = est.fitness_rmse
    else:
        resolution = est.resolution if est.resolution is not None else job.resolution
        fitness, rmse = fitness_rmse(
            est.T.apply(job.source), job.tree, inlier_distance * resolution
        )
    return RegistrationResult(
        T_target_source=est.T,
        converged=est.converged,
        iterations=est.iterations,
        fitness=fitness,
        inlier_rmse=rmse,
        runtime_s=time.perf_counter() - t0,
        diagnostics=est.diagnostics,
    )
