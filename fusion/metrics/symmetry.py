"""Self-symmetries of an object, and registration errors that respect them.

A box or a bench looks the same after some rotations (a box without its bottom: a half turn
about the vertical). For such an object the truth of a registration is not one
transform but a set of equivalent ones, ``S ∘ T_target_source`` for each self-symmetry
``S`` of the target: no method can tell them apart from the geometry, and a perfect
registration may land on any of them (ICP then fits to the noise, yet a plain rotation
error says 180°). Benchmarks of 6-DoF pose on such objects score against the nearest
equivalent truth (BOP's symmetry-aware errors); this module finds the symmetries from the
object's own points and scores that way.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from fusion.geometry import estimate_similarity
from fusion.metrics.registration_error import TransformError, transform_error
from fusion.types import F64, Sim3


def _signed_permutations() -> list[F64]:
    """The 24 rotations that permute the coordinate axes (with signs), identity first."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[range(3), perm] = signs
            if np.linalg.det(m) > 0:
                out.append(m)
    out.sort(key=lambda m: -np.trace(m))
    return out


_AXIS_ROTATIONS = _signed_permutations()


def self_symmetries(
    points: ArrayLike,
    *,
    tolerance: float = 0.005,
    quantile: float = 0.98,
    max_points: int = 4000,
    icp_iterations: int = 30,
    seed: int = 0,
) -> list[Sim3]:
    """The rigid motions ``S`` that map the object ``points`` (N, 3: a dense, even sample of
    its whole surface) onto itself, the identity first.

    Candidates are the rotations about the centroid that permute the cloud's principal axes
    (a half turn about each; quarter turns where two principal spreads are within 25 %:
    sampling alone moves them by 10 %),
    each refined by point-to-point ICP until it settles. The sample is split into two random
    halves; a motion is kept when nearly all of one half lands on the other: the
    ``quantile`` of the moved half's distances to the other half is at most that of the two
    halves as they are (the sampling floor) plus ``tolerance`` × the bounding-box diagonal.
    A high quantile, not the mean: a statue whose arm is on one side only is not symmetric,
    though the arm moves the mean distance little. Only these discrete turns are found: an
    object with a continuous symmetry (a lone cylinder) gets its quarter turns, not the whole
    circle (the pair generator's objects have none).

    Args:
        points: the object's surface points (any frame; the motions are in that frame).
        tolerance: see above, as a share of the object's size (0.005: half the 1 % of a
            registration success).
        quantile: see above.
        max_points: the sample is thinned at random to this many points.
        icp_iterations: the most refinement steps per candidate.
        seed: of the thinning and the split into halves.
    """
    xyz = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    if len(xyz) > max_points:
        xyz = xyz[rng.choice(len(xyz), max_points, replace=False)]
    xyz = xyz[rng.permutation(len(xyz))]
    a, b = xyz[: len(xyz) // 2], xyz[len(xyz) // 2 :]
    size = float(np.linalg.norm(xyz.max(0) - xyz.min(0)))
    out = [Sim3.identity()]
    if len(a) < 10 or size <= 0:
        return out
    tree = cKDTree(b)
    d0 = tree.query(a)[0]
    limit = float(np.quantile(d0, quantile)) + tolerance * size
    gate = float(d0.mean()) + tolerance * size
    c = xyz.mean(0)
    cov = np.cov((xyz - c).T)
    spread, V = np.linalg.eigh(cov)
    for P in _AXIS_ROTATIONS[1:]:
        R = V @ P @ V.T
        # a symmetry keeps the covariance: axes may only swap where their spreads match
        if np.abs(R @ cov @ R.T - cov).max() > 0.25 * spread.max():
            continue
        T = _refine(Sim3(1.0, R, c - R @ c), a, b, tree, gate, icp_iterations, size)
        if T is None or float(np.quantile(tree.query(T.apply(a))[0], quantile)) > limit:
            continue
        if any((T.inverse() @ S).rotation_angle_deg() < 10.0 for S in out):
            continue
        out.append(T)
    return out


def _refine(
    T: Sim3, a: F64, b: F64, tree: cKDTree, gate: float, iterations: int, size: float
) -> Sim3 | None:
    """``T`` refined by point-to-point ICP of ``a`` onto ``b`` until its steps are below
    0.005° and 10⁻⁵ × ``size``; None when it is plainly no symmetry (the mean distance is
    over 5 × ``gate`` at the start, or over 2 × after two steps)."""
    for i in range(iterations):
        moved = T.apply(a)
        d, j = tree.query(moved)
        if (i == 0 and d.mean() > 5 * gate) or (i >= 2 and d.mean() > 2 * gate):
            return None
        step = estimate_similarity(moved, b[j], with_scale=False)
        T = step @ T
        if step.rotation_angle_deg() < 5e-3 and np.linalg.norm(step.t) < 1e-5 * size:
            break
    return T


def symmetric_transform_error(
    T_est: Sim3,
    T_true: Sim3,
    symmetries: list[Sim3] | tuple[Sim3, ...],
    reference_point: ArrayLike = (0.0, 0.0, 0.0),
) -> tuple[TransformError, int]:
    """The errors of ``T_est`` against the nearest (least rotation error) of the equivalent
    truths ``S ∘ T_true``, ``S`` in ``symmetries`` (self-symmetries of the target, in its
    frame, identity included), and the index of that ``S``."""
    errs = [transform_error(T_est, S @ T_true, reference_point) for S in symmetries]
    if not errs:
        raise ValueError("symmetries must hold at least the identity")
    best = int(np.argmin([e.rotation_deg for e in errs]))
    return errs[best], best
