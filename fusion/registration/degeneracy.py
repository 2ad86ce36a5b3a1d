"""A covariance for every transform, and the directions the fit does not constrain.

At the solution, the point-to-plane cost ``Σ (n · (x − q))²`` of the mapped source points
``x`` against their nearest target points ``q`` (normals ``n``) has the Gauss-Newton
information matrix ``H = JᵀJ`` in the perturbation ``δ = [ω, τ, log s]`` applied on the left in
the target frame, about the centroid ``c`` of the mapped source::

    x → c + exp(log s) · exp([ω]×) · (x − c) + τ

The covariance is ``σ² · k · H⁻¹``: ``σ²`` the residual variance (never below a per-point
noise floor), ``k`` the number of source points within a correlation length of each other
(neighbouring residuals share their surface patch and normal, so N points carry about N / k
independent measurements). That σ still shrinks with the crop's size; whether a direction is
*observable* at all is told by the conditioning: the eigenvalues of ``H / N`` with rotation and
scale in lengths at the source's radius of gyration ``L`` (so that they compare with
translation), relative to the largest. A direction is weak when its eigenvalue share is below
``min_information_ratio`` or its σ exceeds ``max_sigma`` resolutions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy.spatial import cKDTree

from fusion.registration.classical.icp import plane_jacobian
from fusion.registration.config import DegeneracyConfig
from fusion.types import F64, Sim3

PARAMETERISATION = (
    "left-multiplied perturbation [rotation vector (rad), translation (target units), "
    "log scale] in the target frame, about the centroid of the registered source "
    "(`pivot`): x -> pivot + exp(log s) exp([w]x) (x - pivot) + t"
)
"""The words of the covariance's parameterisation (registration.json)."""

Kind = Literal["translation", "rotation", "scale"]

_KIND_UNIT = {"translation": "m", "rotation": "deg", "scale": "%"}
_WORDS = {
    "translation": "every surface there runs along this direction (a corridor, or a wall "
    "and its floor, or a repeated structure)",
    "rotation": "the surfaces are nearly symmetric about this axis",
    "scale": "nothing fixes the size (bare planes meeting in a corner, or one wall and a floor)",
}


@dataclass
class WeakDirection:
    """One direction of the pose the fit does not constrain well enough.

    Attributes:
        kind: ``translation``, ``rotation`` or ``scale`` (the dominant part of the direction).
        axis: (3,) unit axis in the target frame (translation: along; rotation: about; scale:
            zeros).
        sigma: its standard deviation in ``unit`` (m: target units, deg, %).
        information_ratio: its eigenvalue relative to the largest (0: unobservable).
        words: why, in words.
    """

    kind: Kind
    axis: F64
    sigma: float
    information_ratio: float
    words: str

    @property
    def unit(self) -> str:
        """The unit of ``sigma``."""
        return _KIND_UNIT[self.kind]

    def describe(self, unobservable_below: float = 0.0) -> str:
        """E.g. "translation along (0.93, 0.37, 0.00) is not constrained: σ 0.41 m (...)";
        a direction whose information ratio is below ``unobservable_below`` is called
        unobservable (its σ then only reflects noise, not how far it may slide)."""
        ax = ", ".join(f"{v:.2f}" for v in self.axis)
        unit = "target units" if self.kind == "translation" else self.unit
        where = {"translation": f" along ({ax})", "rotation": f" about ({ax})", "scale": ""}
        level = "unobservable" if self.information_ratio < unobservable_below else "weak"
        return (
            f"{self.kind}{where[self.kind]} is not constrained: σ {self.sigma:.3g} {unit}, "
            f"information {self.information_ratio:.1e} of the strongest, {level} "
            f"({self.words})"
        )

    def to_dict(self, unobservable_below: float = 0.0) -> dict[str, Any]:
        """JSON-ready form (the shared registration.json schema)."""
        return {
            "kind": self.kind,
            "axis": [float(v) for v in self.axis],
            "sigma": self.sigma,
            "unit": self.unit,
            "information_ratio": self.information_ratio,
            "words": self.describe(unobservable_below),
        }


@dataclass
class PoseCovariance:
    """The covariance of a registration and its weak directions.

    Attributes:
        matrix: (7, 7) or (6, 6) covariance in :data:`PARAMETERISATION`.
        pivot: (3,) the centroid of the registered source, target frame.
        with_scale: whether the scale was estimated (7 parameters).
        weak: the directions found weak, weakest first.
        points: source points in the cost; ``correlated``: points per correlation patch.
        noise: the residual σ used (target units).
    """

    matrix: F64
    pivot: F64
    with_scale: bool
    weak: list[WeakDirection] = field(default_factory=list)
    points: int = 0
    correlated: float = 1.0
    noise: float = 0.0

    def sigma(self) -> dict[str, Any]:
        """Per-component σ: rotation (deg) and translation (target units) per target axis,
        scale in % (None when fixed)."""
        d = np.sqrt(np.maximum(np.diag(self.matrix), 0.0))
        return {
            "rotation_deg": [float(np.degrees(v)) for v in d[0:3]],
            "translation": [float(v) for v in d[3:6]],
            "scale_pct": float(100.0 * d[6]) if self.with_scale else None,
        }

    def to_dict(self) -> dict[str, Any]:
        """The ``covariance`` entry of registration.json."""
        return {
            "parameterisation": PARAMETERISATION,
            "pivot": [float(v) for v in self.pivot],
            "matrix": self.matrix.tolist(),
            "points": self.points,
            "points_per_correlation_patch": self.correlated,
            "residual_sigma": self.noise,
        }


def pose_error(T_est: Sim3, T_true: Sim3, pivot: F64) -> F64:
    """(7,) the error of ``T_est`` in :data:`PARAMETERISATION` about ``pivot``: the
    perturbation that takes the estimate to the truth (rad, target units, log scale)."""
    from scipy.spatial.transform import Rotation

    D = T_true @ T_est.inverse()
    w = Rotation.from_matrix(D.R).as_rotvec()
    return np.concatenate([w, D.apply(pivot) - pivot, [np.log(D.scale)]])


def pose_covariance(
    source_in_target: F64,
    target: F64,
    target_normals: F64,
    tree: cKDTree,
    *,
    resolution: float,
    inlier_distance: float,
    with_scale: bool,
    cfg: DegeneracyConfig,
) -> PoseCovariance:
    """The covariance of the registration whose mapped (N, 3) source is ``source_in_target``
    against the (M, 3) ``target`` with unit ``target_normals`` (``tree`` of the target), and
    its weak directions; distances in target units.

    Raises:
        ValueError: fewer than 10 source points within ``inlier_distance`` of the target.
    """
    d, idx = tree.query(source_in_target, k=1, distance_upper_bound=inlier_distance)
    ok = np.isfinite(d)
    if ok.sum() < 10:
        raise ValueError("fewer than 10 source points on the target")
    x = source_in_target[ok]
    n = target_normals[idx[ok]]
    r = np.einsum("ij,ij->i", x - target[idx[ok]], n)
    pivot = x.mean(axis=0)
    J = plane_jacobian(x - pivot, n, with_scale)
    p = J.shape[1]
    H = J.T @ J
    floor = cfg.noise_floor * resolution
    noise = float(np.sqrt(max(float(np.sum(r**2)) / max(len(r) - p, 1), floor**2)))
    patch = cfg.correlation_length * resolution
    counts = cKDTree(x).query_ball_point(x[:: max(1, len(x) // 500)], patch, return_length=True)
    correlated = max(1.0, float(np.mean(counts)))
    L = max(float(np.sqrt(np.mean(np.sum((x - pivot) ** 2, axis=1)))), resolution)
    D = np.ones(p)
    D[0:3] = 1.0 / L
    if with_scale:
        D[6] = 1.0 / L
    Hn = D[:, None] * H * D[None, :] / len(x)  # information per point, lengths at L
    lam, V = np.linalg.eigh(Hn)
    lam = np.maximum(lam, 1e-300)
    cov_n = V @ np.diag(noise**2 * correlated / (len(x) * lam)) @ V.T
    matrix = D[:, None] * cov_n * D[None, :]
    weak = []
    for i in np.argsort(lam):
        ratio = float(lam[i] / lam.max())
        sigma_len = float(noise * np.sqrt(correlated / (len(x) * lam[i])))
        if ratio >= cfg.min_information_ratio and sigma_len <= cfg.max_sigma * resolution:
            continue
        weak.append(_direction(V[:, i], sigma_len, ratio, L))
    return PoseCovariance(matrix, pivot, with_scale, weak, len(x), correlated, noise)


def _direction(v: F64, sigma_len: float, ratio: float, L: float) -> WeakDirection:
    """The weak direction of the normalised eigenvector ``v`` (σ ``sigma_len`` in lengths at
    the radius of gyration ``L``), named by its dominant part."""
    parts: dict[Kind, float] = {
        "rotation": float(np.sum(v[0:3] ** 2)),
        "translation": float(np.sum(v[3:6] ** 2)),
        "scale": float(v[6] ** 2) if len(v) > 6 else 0.0,
    }
    kind = max(parts, key=lambda k: parts[k])
    if kind == "translation":
        axis, sigma = v[3:6] / np.linalg.norm(v[3:6]), sigma_len
    elif kind == "rotation":
        axis, sigma = v[0:3] / np.linalg.norm(v[0:3]), float(np.degrees(sigma_len / L))
    else:
        axis, sigma = np.zeros(3), 100.0 * sigma_len / L
    if kind != "scale":
        axis = axis * (1.0 if axis[int(np.argmax(np.abs(axis)))] > 0 else -1.0)
    return WeakDirection(kind, axis, sigma, ratio, _WORDS[kind])


def degeneracy_report(cov: PoseCovariance | None, cfg: DegeneracyConfig) -> dict[str, Any]:
    """The ``covariance``, ``sigma`` and ``degeneracy`` entries of registration.json (the
    shared schema); empty when there is no covariance. The verdict: ``constrained`` (no weak
    direction), ``degenerate`` (a weak one, refused) or ``accepted_flagged`` (a weak one,
    accepted because ``action`` is ``flag``)."""
    if cov is None:
        return {}
    verdict = "constrained"
    if cov.weak:
        verdict = "accepted_flagged" if cfg.action == "flag" else "degenerate"
    return {
        "covariance": cov.to_dict(),
        "sigma": cov.sigma(),
        "degeneracy": {
            "verdict": verdict,
            "weak_directions": [w.to_dict(cfg.min_information_ratio) for w in cov.weak],
            "tolerance": {
                "max_sigma_resolutions": cfg.max_sigma,
                "min_information_ratio": cfg.min_information_ratio,
                "noise_floor_resolutions": cfg.noise_floor,
                "correlation_length_resolutions": cfg.correlation_length,
            },
        },
    }
