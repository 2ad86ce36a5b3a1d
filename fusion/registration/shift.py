"""The translation that lays the photographed object onto the scan, the rest of the result
kept: the last step of a registration with a known object (see
:func:`fusion.registration.run.object_shift`).

The fits before it weigh the object and the room around it together; where the photo cloud
bends a little away from the object (SfM drift), the room's surfaces pull the object off by
several millimetres while every check passes, and the rotation and scale they fix are still
right. The object's own surfaces fix where it stands: a point-to-plane least-squares fit of
the three translation components alone, the directions its surfaces do not constrain (no
face across them) left as they were."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from fusion.registration.classical.icp import robust_weights
from fusion.registration.preprocess import query_workers
from fusion.types import F64


@dataclass(frozen=True)
class PlaneShift:
    """The result of :func:`plane_shift`.

    Attributes:
        shift: (3,) the translation to add, target units.
        constrained: how many directions the object's surfaces constrain (0-3); the shift
            has no component along the others.
        points: the source points with a target plane within reach at the end.
        iterations: the iterations run.
        direction_points: (3,) at the last iteration, how many points (weighted) constrain
            each principal direction (the columns of ``directions``), fewest first: the
            weighted sum of the squared normal components along it.
        directions: (3, 3) those directions.
    """

    shift: F64
    constrained: int
    points: int
    iterations: int
    direction_points: F64
    directions: F64


def plane_shift(
    source: F64,
    target: F64,
    target_normals: F64,
    resolution: float,
    *,
    tree: cKDTree | None = None,
    max_distance: float = 2.0,
    kernel_scale: float = 1.0,
    min_points: float = 100.0,
    max_iterations: int = 30,
    tolerance: float = 1e-4,
) -> PlaneShift:
    """The translation ``t`` minimising the robust point-to-plane cost of the (N, 3) mapped
    ``source`` points moved by ``t`` against the (M, 3) ``target`` points and their unit
    normals.

    Correspondences are the nearest target points within ``max_distance`` resolutions,
    weighted by Tukey's kernel at ``kernel_scale`` resolutions. A direction is constrained
    when the weighted sum of the squared normal components along it reaches ``min_points``
    (as many points on a face across it: a floor alone constrains only the vertical); the
    shift is solved in the constrained directions only. Stops when a step moves less than
    ``tolerance`` resolutions."""
    tree = cKDTree(target) if tree is None else tree
    d_max = max_distance * resolution
    k = kernel_scale * resolution
    t = np.zeros(3)
    constrained, points, it = 0, 0, 0
    lam, V = np.zeros(3), np.eye(3)
    for it in range(1, max_iterations + 1):
        x = source + t
        d, idx = tree.query(x, k=1, distance_upper_bound=d_max, workers=query_workers(len(x)))
        ok = np.isfinite(d)
        points = int(ok.sum())
        if points < 10:
            return PlaneShift(np.zeros(3), 0, points, it, lam, V)
        n = target_normals[idx[ok]]
        r = np.einsum("ij,ij->i", x[ok] - target[idx[ok]], n)
        w = robust_weights(r, "tukey", k)
        if w.sum() <= 0:
            return PlaneShift(np.zeros(3), 0, points, it, lam, V)
        H = (n * w[:, None]).T @ n
        b = (n * w[:, None]).T @ r
        lam, V = np.linalg.eigh(H)
        keep = lam >= min_points
        constrained = int(keep.sum())
        step = -(V[:, keep] @ ((V[:, keep].T @ b) / lam[keep]))
        t = t + step
        if np.linalg.norm(step) < tolerance * resolution:
            break
    return PlaneShift(t, constrained, points, it, lam, V)
