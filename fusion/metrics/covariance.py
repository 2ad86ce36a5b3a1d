"""Covariance (eigenvalue) features of local neighbourhoods: structure and density checks.

With the eigenvalues λ1 ≥ λ2 ≥ λ3 of each point's k-neighbourhood covariance:
linearity (λ1−λ2)/λ1, planarity (λ2−λ3)/λ1, sphericity λ3/λ1, omnivariance (λ1λ2λ3)^(1/3) / Σλ
(scale-free) and surface variation (change of curvature) λ3/Σλ.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from fusion.metrics.knn import PERCENTILES, query_chunks

F64 = NDArray[np.float64]
FEATURES = ("linearity", "planarity", "sphericity", "omnivariance", "surface_variation")


def eigen_features(xyz: F64, k: int = 20, *, chunk_points: int = 100_000) -> dict[str, F64]:
    """Per-point eigenvalue features (each (n,)) over the k nearest neighbours (incl. itself).

    Raises:
        ValueError: fewer than k points.
    """
    pts = np.asarray(xyz, dtype=np.float64)
    if len(pts) < k or k < 3:
        raise ValueError(f"need at least k={k} ≥ 3 points, got {len(pts)}")
    tree = cKDTree(pts)
    out = {name: np.empty(len(pts)) for name in FEATURES}
    for sl, _, idx in query_chunks(tree, pts, k, chunk_points=chunk_points):
        nb = pts[idx]
        nb = nb - nb.mean(axis=1, keepdims=True)
        cov = np.einsum("nki,nkj->nij", nb, nb) / k
        lam = np.linalg.eigvalsh(cov)[:, ::-1].clip(min=0.0)  # λ1 ≥ λ2 ≥ λ3
        l1, l2, l3 = lam[:, 0], lam[:, 1], lam[:, 2]
        total = lam.sum(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            out["linearity"][sl] = (l1 - l2) / l1
            out["planarity"][sl] = (l2 - l3) / l1
            out["sphericity"][sl] = l3 / l1
            out["omnivariance"][sl] = np.cbrt(l1 * l2 * l3) / total
            out["surface_variation"][sl] = l3 / total
    return out


@dataclass(frozen=True)
class FeatureStats:
    """Mean, std and percentiles of each eigenvalue feature over the points."""

    k: int
    stats: dict[str, dict[str, float]]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        return {"k": self.k, **self.stats}


def feature_stats(xyz: F64, k: int = 20) -> FeatureStats:
    """Distributions of the eigenvalue features of a cloud."""
    feats = eigen_features(xyz, k)
    stats: dict[str, dict[str, float]] = {}
    for name, values in feats.items():
        v = values[np.isfinite(values)]
        stats[name] = {
            "mean": float(v.mean()),
            "std": float(v.std()),
            **{
                f"p{p}": float(x)
                for p, x in zip(PERCENTILES, np.percentile(v, PERCENTILES), strict=True)
            },
        }
    return FeatureStats(k=k, stats=stats)
