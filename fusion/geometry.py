"""Small geometric estimators shared by stages (closed-form, vectorised)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from fusion.types import F64, Sim3


def estimate_similarity(
    src: ArrayLike,
    dst: ArrayLike,
    *,
    with_scale: bool = True,
    weights: ArrayLike | None = None,
) -> Sim3:
    """Least-squares similarity ``T_dst_src`` with ``dst ≈ T.apply(src)`` (Umeyama, 1991).

    Args:
        src: (N, 3) points in the source frame.
        dst: (N, 3) corresponding points in the target frame.
        with_scale: estimate the scale; otherwise scale is fixed to 1 (Kabsch).
        weights: optional (N,) non-negative weights.

    Raises:
        ValueError: fewer than 3 points, mismatched shapes, or degenerate (collinear) points.
    """
    P = np.asarray(src, dtype=np.float64)
    Q = np.asarray(dst, dtype=np.float64)
    if P.shape != Q.shape or P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"src and dst must both be (N, 3), got {P.shape} and {Q.shape}")
    if len(P) < 3:
        raise ValueError(f"need at least 3 point pairs, got {len(P)}")
    w = np.ones(len(P)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (len(P),) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights must be (N,), non-negative and not all zero")
    w = w / w.sum()
    mu_p = w @ P
    mu_q = w @ Q
    Pc = P - mu_p
    Qc = Q - mu_q
    cov = (Qc * w[:, None]).T @ Pc
    U, S, Vt = np.linalg.svd(cov)
    if S[1] <= 1e-12 * max(S[0], 1e-300):
        raise ValueError("points are degenerate (collinear or coincident): rotation undefined")
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    R = U @ D @ Vt
    if with_scale:
        var_p = float(w @ np.sum(Pc * Pc, axis=1))
        scale = float(np.trace(np.diag(S) @ D) / var_p)
    else:
        scale = 1.0
    t = mu_q - scale * R @ mu_p
    return Sim3(scale, R, t)


def rotation_from_quaternion(q: tuple[float, float, float, float]) -> F64:
    """(3, 3) rotation matrix of the Hamilton quaternion ``q = (w, x, y, z)``, normalised first.

    Raises:
        ValueError: a zero or non-finite quaternion.
    """
    v = np.asarray(q, dtype=np.float64)
    norm = np.linalg.norm(v)
    if not np.isfinite(norm) or norm == 0:
        raise ValueError(f"degenerate quaternion {v.tolist()}")
    w, x, y, z = v / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed random rotation matrix (3, 3): a normalised Gaussian quaternion."""
    w, x, y, z = rng.normal(size=4)
    return rotation_from_quaternion((w, x, y, z))
