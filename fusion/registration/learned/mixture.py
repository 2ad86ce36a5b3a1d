"""The maximum-likelihood pose of a cloud under a Gaussian mixture (numpy, no torch).

DeepGMR (Yuan et al., ECCV 2020) poses registration as maximum likelihood: the transform that
makes the moved source most likely under the target's Gaussian mixture. The network gives
each point's component assignments; with them held fixed and the covariances taken as
isotropic, the optimum is the weighted Procrustes of the two mixtures' means (the closed form
of :class:`~fusion.registration.learned.models.DeepGMR`). Here the same objective is solved
without those two approximations, from the closed form's answer:

1. :func:`refine_mixture`: expectation-maximisation of the target's mixture on the target's
   points, from the network's (the network's soft assignments give broad components: a few
   iterations make them the sharp density of the surface they segment);
2. :func:`ml_similarity`: expectation-maximisation of the source points' pose under that
   mixture (anisotropic covariances, posteriors recomputed each iteration, the covariances
   widened at first and narrowed to their floor), Gauss-Newton for the similarity. With the
   scale free, the likelihood includes the volume term ``3 N log s`` of the change of
   variables (without it, shrinking the cloud toward the means always pays).

Both work in the network's normalised frames (centroid at the origin, unit robust radius):
lengths (``floor_radii``, ``anneal_from_radii``) are in robust radii of the cloud.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fusion.types import F64, Sim3


@dataclass(frozen=True)
class Mixture:
    """A 3-D Gaussian mixture: weights (J,), means (J, 3), covariances (J, 3, 3)."""

    weights: F64
    means: F64
    covs: F64


@dataclass(frozen=True)
class _Widened:
    """The mixture with its covariances widened by ``var``: precisions P (J, 3, 3), and the
    log-densities as one linear form of each point's features [y yᵀ, y, 1] (13,):
    log πⱼ N(y | μⱼ, Σⱼ + var I) = features @ W[:, j] (yᵀPy − 2 yᵀPμ + μᵀPμ, expanded)."""

    P: F64
    Pmu: F64
    W: F64

    @classmethod
    def of(cls, mix: Mixture, var: float) -> _Widened:
        C = mix.covs + var * np.eye(3)
        P = np.asarray(np.linalg.inv(C), dtype=np.float64)
        logdet = np.linalg.slogdet(C)[1]
        Pmu = np.einsum("jik,jk->ji", P, mix.means)
        const = (
            np.log(mix.weights + 1e-12)
            - 0.5 * logdet
            - 0.5 * (mix.means * Pmu).sum(-1)
            - 1.5 * np.log(2 * np.pi)
        )
        W = np.vstack([-0.5 * P.reshape(len(P), 9).T, Pmu.T, const[None]])
        return cls(P, Pmu, W)


def _features(y: F64) -> F64:
    """(N, 13) features [y yᵀ (flattened), y, 1] of (N, 3) points."""
    return np.hstack([(y[:, :, None] * y[:, None, :]).reshape(len(y), 9), y, np.ones((len(y), 1))])


def _posteriors(features: F64, widened: _Widened) -> tuple[F64, F64]:
    """Posteriors (J, N) of the points with ``features`` (N, 13), and each point's
    log-likelihood (N,). (Components along the first axis: numpy reduces a short first
    axis several times faster than a short last one.)"""
    lp = widened.W.T @ features.T
    top = lp.max(axis=0)
    e = np.exp(lp - top)
    total = e.sum(axis=0)
    return e / total, top + np.log(total)


def log_likelihood(points: F64, mix: Mixture, floor_radii: float) -> float:
    """Mean log-likelihood of (N, 3) points under the mixture (covariances + floor²)."""
    return float(_posteriors(_features(points), _Widened.of(mix, floor_radii**2))[1].mean())


def refine_mixture(
    points: F64, mix: Mixture, iterations: int, floor_radii: float = 0.01
) -> Mixture:
    """``iterations`` of expectation-maximisation of the mixture on (N, 3) points, from
    ``mix`` (posteriors with the covariances widened by ``floor_radii``²; a component that
    keeps fewer than 3 points' worth of posterior keeps its previous parameters)."""
    w, mu, cov = mix.weights, mix.means, mix.covs
    features = _features(points)
    outer = features[:, :9]
    for _ in range(iterations):
        g = _posteriors(features, _Widened.of(Mixture(w, mu, cov), floor_radii**2))[0]
        n_j = g.sum(axis=1)
        keep = n_j >= 3.0
        safe = np.maximum(n_j, 1e-12)
        mu_new = (g @ points) / safe[:, None]
        second = (g @ outer).reshape(-1, 3, 3) / safe[:, None, None]
        cov_new = second - mu_new[:, :, None] * mu_new[:, None, :]
        mu = np.where(keep[:, None], mu_new, mu)
        cov = np.where(keep[:, None, None], cov_new, cov)
        w = np.where(keep, n_j, w * len(points))
        w = w / w.sum()
    return Mixture(w, mu, cov)


@dataclass(frozen=True)
class MlResult:
    """The pose found, its mean log-likelihood per point, iterations run, and whether the
    last step was below the tolerance."""

    T: Sim3
    log_likelihood: float
    iterations: int
    converged: bool


def _rotation(w: F64) -> F64:
    """The rotation matrix of rotation vector ``w`` (3,) (Rodrigues)."""
    theta = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(theta) / theta * K + (1 - np.cos(theta)) / theta**2 * (K @ K)


def ml_similarity(
    points: F64,
    mix: Mixture,
    T_init: Sim3,
    *,
    iterations: int = 60,
    anneal_iterations: int = 20,
    anneal_from_radii: float = 0.3,
    floor_radii: float = 0.02,
    with_scale: bool = True,
    tolerance: float = 1e-4,
) -> MlResult:
    """The similarity ``T`` maximising the likelihood of ``T(points)`` under ``mix``, by
    expectation-maximisation from ``T_init``.

    Each iteration computes the points' posteriors under the mixture with covariances
    widened by σ² + ``floor_radii``², σ falling linearly from ``anneal_from_radii`` to 0 over the
    first ``anneal_iterations`` (a wide basin first, the sharp mixture last), then takes one
    Gauss-Newton step of the expected negative log-likelihood in (rotation vector,
    translation, log scale) about the current pose. ``with_scale`` false: the scale of
    ``T_init`` is kept. After the annealing it stops once a step is below ``tolerance``
    (radians, radii): ``converged``; else after ``iterations`` in all.
    """
    n = len(points)
    s, R, t = T_init.scale, T_init.R.copy(), T_init.t.copy()
    J = np.zeros((n, 3, 7))
    J[:, :, 3:6] = np.eye(3)
    converged, it = False, 0
    widened: _Widened | None = None
    widened_var = -1.0
    for it in range(1, iterations + 1):
        a = min((it - 1) / max(anneal_iterations - 1, 1), 1.0)
        var = (anneal_from_radii * (1 - a)) ** 2 + floor_radii**2
        if widened is None or var != widened_var:
            widened, widened_var = _Widened.of(mix, var), var
        u = s * points @ R.T
        y = u + t
        g = _posteriors(_features(y), widened)[0]
        A = (g.T @ widened.P.reshape(len(widened.P), 9)).reshape(n, 3, 3)  # Σ_j γ_ij P_j
        b = (A @ y[:, :, None])[:, :, 0] - g.T @ widened.Pmu  # Σ_j γ_ij P_j (y_i − μ_j)
        # J_i = [−[u_i]×, I, u_i]: d y_i / d (rotation vector, translation, log scale)
        J[:, 0, 1], J[:, 0, 2], J[:, 1, 2] = u[:, 2], -u[:, 1], u[:, 0]
        J[:, 1, 0], J[:, 2, 0], J[:, 2, 1] = -u[:, 2], u[:, 1], -u[:, 0]
        J[:, :, 6] = u
        Jf = J.reshape(3 * n, 7)
        H = Jf.T @ (A @ J).reshape(3 * n, 7)
        grad = Jf.T @ b.reshape(3 * n)
        if with_scale:
            grad[6] -= 3.0 * n  # the volume term of the change of variables
        else:
            H[6, :], H[:, 6], H[6, 6], grad[6] = 0.0, 0.0, 1.0, 0.0
        H += 1e-9 * np.trace(H) * np.eye(7)
        step = np.asarray(-np.linalg.solve(H, grad), dtype=np.float64)
        R = _rotation(step[:3]) @ R
        t = t + step[3:6]
        s = s * float(np.exp(step[6]))
        if a >= 1.0 and float(np.abs(step).max()) < tolerance:
            converged = True
            break
    T = Sim3(s, R, t)
    ll = log_likelihood(T.apply(points), mix, floor_radii)
    return MlResult(T, ll, it, converged)
