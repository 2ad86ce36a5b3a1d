"""Coherent Point Drift, rigid with scale (Myronenko & Song 2010): a fast implementation and
probreg's as a selectable reference.

Fast CPD: the source points are the GMM centroids, the target points the data. The E-step
never holds the M × N posterior matrix: it runs in float32 over chunks of target points
(``chunk_elements`` entries at a time, so memory is bounded), and accumulates only what the
M-step needs (``P1`` (M,), ``Pt1`` (N,), ``P X`` (M, 3)). Two accelerations keep it fast on
large clouds:

* while the Gaussians are wide (σ large), the iterations run on random subsets of at most
  ``dense_points`` points per cloud (the mixture is smooth at that width);
* once the ``knn``-th nearest centroid of most target points lies beyond ``truncate`` σ (or
  the subsets' σ has settled), the E-step runs on all points and sums only over each target
  point's ``knn`` nearest centroids (a KD-tree query; the neglected terms are below
  exp(-truncate²/2) each once σ has shrunk).
"""

from __future__ import annotations

import logging
from typing import Literal

import numpy as np
from pydantic import Field
from scipy.spatial import cKDTree

from fusion.optional import optional_import
from fusion.registration.base import register_registrator
from fusion.registration.preprocess import subsample
from fusion.registration.template import BaseRegistrator, Estimate, FineConfig, Job
from fusion.types import Sim3

log = logging.getLogger(__name__)


class CpdConfig(FineConfig):
    """Fast rigid CPD with scale (float32, chunked E-step, bounded memory)."""

    type: Literal["cpd"] = "cpd"
    """`cpd`."""
    with_scale: bool = True
    """Solve for the scale too."""
    w: float = Field(default=0.1, ge=0, lt=1)
    """Weight of the uniform outlier component (robustness to partial overlap and noise)."""
    max_iterations: int = Field(default=60, gt=0)
    """Iteration limit."""
    tolerance: float = Field(default=1e-5, gt=0)
    """Stop when σ² changes by less than this share."""
    initial_sigma: float | None = Field(default=None, gt=0)
    """Initial Gaussian width in resolutions; unset: CPD's usual estimate from all pairs."""
    dense_points: int = Field(default=1500, gt=10)
    """While the E-step is dense, use at most this many points per cloud (random subset)."""
    knn: int = Field(default=16, gt=0)
    """Centroids per target point in the truncated E-step."""
    truncate: float = Field(default=3.5, gt=0)
    """Switch to the truncated E-step once the knn-th neighbour is beyond this many σ."""
    chunk_elements: int = Field(default=4_000_000, gt=0)
    """Posterior entries per E-step chunk (4M float32 ≈ 16 MB per temporary)."""


class ProbregCpdConfig(FineConfig):
    """probreg's rigid CPD with scale (reference implementation; M × N memory)."""

    type: Literal["cpd_probreg"] = "cpd_probreg"
    """`cpd_probreg`."""
    w: float = Field(default=0.1, ge=0, lt=1)
    """Weight of the uniform outlier component."""
    max_iterations: int = Field(default=60, gt=0)
    """Iteration limit."""
    tolerance: float = Field(default=1e-5, gt=0)
    """probreg's convergence tolerance."""
    max_points: int = Field(default=5000, gt=10)
    """Random subset per cloud (probreg's memory grows with M × N)."""


def _initial_sigma2(X: np.ndarray, Y: np.ndarray) -> float:
    """CPD's σ² = Σ‖x − y‖² / (3 M N) over all pairs, in closed form."""
    M, N = len(Y), len(X)
    sx = (X.astype(np.float64) ** 2).sum()
    sy = (Y.astype(np.float64) ** 2).sum()
    cross = X.astype(np.float64).sum(0) @ Y.astype(np.float64).sum(0)
    return float((M * sx + N * sy - 2 * cross) / (3 * M * N))


def _estep_dense(
    X: np.ndarray, TY: np.ndarray, sigma2: float, w: float, chunk_elements: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Chunked float32 E-step over all pairs: returns P1 (M,), Pt1 (N,), PX (M, 3)."""
    M, N = len(TY), len(X)
    c = (2 * np.pi * sigma2) ** 1.5 * w / (1 - w) * M / N
    Yf = TY.astype(np.float32)
    y2 = (Yf * Yf).sum(1)[:, None]
    P1 = np.zeros(M, np.float64)
    Pt1 = np.zeros(N, np.float64)
    PX = np.zeros((M, 3), np.float64)
    step = max(1, chunk_elements // max(M, 1))
    inv = np.float32(-0.5 / sigma2)
    for a in range(0, N, step):
        Xc = X[a : a + step].astype(np.float32)
        K = Yf @ Xc.T
        K *= -2.0
        K += y2
        K += (Xc * Xc).sum(1)[None, :]
        np.maximum(K, 0.0, out=K)
        K *= inv
        np.exp(K, out=K)
        den = K.sum(0, dtype=np.float64) + c
        K /= den.astype(np.float32)[None, :]
        P1 += K.sum(1, dtype=np.float64)
        Pt1[a : a + step] = K.sum(0, dtype=np.float64)
        PX += (K @ Xc).astype(np.float64)
    return P1, Pt1, PX


def _estep_knn(
    X: np.ndarray, TY: np.ndarray, sigma2: float, w: float, d: np.ndarray, idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Truncated E-step over each target point's ``knn`` nearest centroids (distances d)."""
    M, N = len(TY), len(X)
    c = (2 * np.pi * sigma2) ** 1.5 * w / (1 - w) * M / N
    K = np.exp(-0.5 * (d * d) / sigma2)
    P = K / (K.sum(1, keepdims=True) + c)
    flat = idx.reshape(-1)
    pf = P.reshape(-1)
    P1 = np.bincount(flat, weights=pf, minlength=M)
    Pt1 = P.sum(1)
    PX = np.stack(
        [
            np.bincount(flat, weights=(P * X[:, j : j + 1]).reshape(-1), minlength=M)
            for j in range(3)
        ],
        axis=1,
    )
    return P1, Pt1, PX


def _mstep(
    X: np.ndarray, Y: np.ndarray, P1: np.ndarray, Pt1: np.ndarray, PX: np.ndarray, with_scale: bool
) -> tuple[Sim3, float] | None:
    """Closed-form rigid + scale update; returns (T, σ²) or None when no mass is left."""
    Np = float(P1.sum())
    if Np < 1e-9:
        return None
    mu_x = (Pt1 @ X) / Np
    mu_y = (P1 @ Y) / Np
    A = PX.T @ Y - Np * np.outer(mu_x, mu_y)
    U, S, Vt = np.linalg.svd(A)
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt)) or 1.0
    R = U @ D @ Vt
    trAR = float(np.sum(S * np.diag(D)))
    yy = float(P1 @ np.sum((Y - mu_y) ** 2, axis=1))
    xx = float(Pt1 @ np.sum((X - mu_x) ** 2, axis=1))
    s = trAR / yy if with_scale else 1.0
    if not np.isfinite(s) or s <= 0:
        return None
    t = mu_x - s * R @ mu_y
    sigma2 = (xx - s * trAR) / (3 * Np)
    return Sim3(s, R, t), max(float(sigma2), 0.0)


def _knn_reach(X: np.ndarray, Y: np.ndarray, k: int, sample: int = 2000) -> float:
    """Median distance from target points to their k-th nearest source point after the best
    centring (a proxy for the aligned state), on a sample; in target units at scale 1."""
    Yc = Y - Y.mean(axis=0) + X.mean(axis=0)
    pick = X if len(X) <= sample else X[np.random.default_rng(0).choice(len(X), sample, False)]
    d, _ = cKDTree(Yc).query(pick, k=k)
    d = np.asarray(d).reshape(len(pick), -1)
    # Misaligned clouds overestimate the reach; the source's own k-th neighbour spacing bounds it.
    ds, _ = cKDTree(Y).query(Y[: min(len(Y), sample)], k=k + 1)
    own = float(np.median(np.asarray(ds).reshape(-1, k + 1)[:, -1]))
    return min(float(np.median(d[:, -1])), own)


class FastCpd(BaseRegistrator[CpdConfig]):
    """Rigid CPD with scale; memory O(chunk + (M + N) · knn)."""

    def solve(self, job: Job) -> Estimate:
        """Fit the source (centroids) to the target (data); (N, 3) / (M, 3), target units."""
        source, target, resolution, seed = job.source, job.target, job.resolution, job.seed
        cfg = self.cfg
        # Work in a frame centred on the target for float32 precision.
        c = target.mean(axis=0)
        X = target - c
        Y = job.start.apply(source) - c
        Xs = subsample(X, cfg.dense_points, seed)
        Ys = subsample(Y, cfg.dense_points, seed + 1)
        T = Sim3.identity()
        sigma2 = (
            (cfg.initial_sigma * resolution) ** 2
            if cfg.initial_sigma is not None
            else _initial_sigma2(Xs, T.apply(Ys))
        )
        floor = (1e-6 * resolution) ** 2
        converged = False
        sparse_iters = 0
        it = 0
        knn = min(cfg.knn, len(Y))
        d_k = _knn_reach(X, Y, knn)  # typical distance of the knn-th centroid
        dense_settled = False
        for it in range(1, cfg.max_iterations + 1):  # noqa: B007  (reported after the loop)
            sparse = dense_settled or T.scale * d_k > cfg.truncate * np.sqrt(sigma2)
            if sparse:
                TY_full = T.apply(Y)
                d, idx = cKDTree(TY_full).query(X, k=knn)
                d = d.reshape(len(X), -1)
                idx = idx.reshape(len(X), -1)
                sparse_iters += 1
                P1, Pt1, PX = _estep_knn(X, TY_full, sigma2, cfg.w, d, idx)
                upd = _mstep(X, Y, P1, Pt1, PX, cfg.with_scale)
            else:
                P1, Pt1, PX = _estep_dense(Xs, T.apply(Ys), sigma2, cfg.w, cfg.chunk_elements)
                upd = _mstep(Xs, Ys, P1, Pt1, PX, cfg.with_scale)
            if upd is None:
                break
            T, new_sigma2 = upd
            change = abs(sigma2 - new_sigma2) / max(sigma2, 1e-300)
            sigma2 = max(new_sigma2, floor)
            if not sparse and change < 1e-3:  # the subsets' mixture has settled
                dense_settled = True
            if sparse and (change < cfg.tolerance or sigma2 <= floor):
                converged = True
                break
        centre = Sim3(1.0, np.eye(3), c)
        T_full = centre @ T @ centre.inverse() @ job.start
        diagnostics = {"sigma": float(np.sqrt(sigma2)), "truncated_iterations": sparse_iters}
        return Estimate(T_full, converged, it, diagnostics)


class ProbregCpd(BaseRegistrator[ProbregCpdConfig]):
    """probreg's rigid CPD with scale on random subsets (the reference)."""

    def solve(self, job: Job) -> Estimate:
        """Fit the (subsampled) source to the (subsampled) target with probreg. It has
        converged when probreg stopped on its tolerance before the iteration limit (its
        per-iteration callback counts the iterations) with a finite, positive scale."""
        cpd = optional_import("probreg.cpd", "registration", "the cpd_probreg registrator")
        cfg = self.cfg
        c = job.target.mean(axis=0)
        Y = subsample(job.start.apply(job.source) - c, cfg.max_points, job.seed)
        X = subsample(job.target - c, cfg.max_points, job.seed + 1)
        iterations: list[int] = []
        res = cpd.registration_cpd(
            Y,
            X,
            "rigid",
            w=cfg.w,
            maxiter=cfg.max_iterations,
            tol=cfg.tolerance,
            update_scale=True,
            callbacks=[lambda _tf: iterations.append(1)],
        )
        tf = res.transformation
        scale = float(tf.scale)
        finite = bool(np.isfinite(scale) and scale > 0 and np.isfinite(float(res.sigma2)))
        if not finite:  # nothing usable: the start, not converged
            return Estimate(job.start, False, len(iterations), {"sigma2": float(res.sigma2)})
        T = Sim3(scale, np.asarray(tf.rot), np.asarray(tf.t))
        centre = Sim3(1.0, np.eye(3), c)
        converged = len(iterations) < cfg.max_iterations
        return Estimate(
            centre @ T @ centre.inverse() @ job.start,
            converged,
            len(iterations),
            {"sigma2": float(res.sigma2)},
        )


register_registrator(
    "cpd", CpdConfig, lambda cfg: FastCpd(cfg), "fine: fast rigid CPD with scale (chunked)"
)
register_registrator(
    "cpd_probreg",
    ProbregCpdConfig,
    lambda cfg: ProbregCpd(cfg),
    "fine: probreg's rigid CPD with scale (reference, slow)",
)
