"""Cloud-to-cloud distances, Chamfer and Hausdorff, precision / recall / F-score at τ.

Precision, recall and F-score follow the Tanks and Temples benchmark: precision is the share
of the evaluated cloud's points within τ of the reference, recall the share of the reference's
points within τ of the evaluated cloud, F = 2PR / (P + R).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from fusion.metrics.knn import query_chunks

F64 = NDArray[np.float64]


def nearest_distances(src: F64, dst: F64, *, chunk_points: int = 500_000) -> F64:
    """(n,) distance from each point of ``src`` to its nearest point of ``dst``.

    Raises:
        ValueError: an empty cloud.
    """
    a = np.asarray(src, dtype=np.float64)
    b = np.asarray(dst, dtype=np.float64)
    if len(a) == 0 or len(b) == 0:
        raise ValueError("cloud-to-cloud distances need two non-empty clouds")
    tree = cKDTree(b)
    out = np.empty(len(a))
    for sl, d, _ in query_chunks(tree, a, 1, chunk_points=chunk_points):
        out[sl] = d[:, 0]
    return out


def distance_summary(d: F64, bins: int = 40) -> dict[str, Any]:
    """Mean, median, RMS, 95th percentile and maximum of distances, and their histogram
    (``bins`` bins from 0 to the 99th percentile; farther distances in the last bin)."""
    top = float(np.percentile(d, 99)) or float(d.max()) or 1.0
    counts, edges = np.histogram(np.minimum(d, top), bins=bins, range=(0.0, top))
    return {
        "mean": float(d.mean()),
        "median": float(np.median(d)),
        "rms": float(np.sqrt(np.mean(d * d))),
        "p95": float(np.percentile(d, 95)),
        "max": float(d.max()),
        "histogram": {"edges": edges.tolist(), "counts": counts.tolist()},
    }


@dataclass(frozen=True)
class C2CResult:
    """Both directions of cloud-to-cloud distances and the scores derived from them.

    Attributes:
        to_reference: summary of distances from the evaluated cloud to the reference.
        from_reference: summary of distances from the reference to the evaluated cloud.
        chamfer: mean of the two mean distances.
        hausdorff: the larger of the two maximum distances.
        tau: the threshold of the scores (cloud units).
        precision: share of evaluated points within τ of the reference.
        recall: share of reference points within τ of the evaluated cloud.
        fscore: harmonic mean of precision and recall (0 when both are 0).
    """

    to_reference: dict[str, Any]
    from_reference: dict[str, Any]
    chamfer: float
    hausdorff: float
    tau: float
    precision: float
    recall: float
    fscore: float

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        return dict(self.__dict__)


def precision_recall_f(d_to_ref: F64, d_from_ref: F64, tau: float) -> tuple[float, float, float]:
    """Precision, recall and F-score at threshold ``tau`` from both distance arrays."""
    p = float(np.mean(d_to_ref <= tau))
    r = float(np.mean(d_from_ref <= tau))
    f = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return p, r, f


def cloud_to_cloud(evaluated: F64, reference: F64, tau: float) -> C2CResult:
    """All cloud-to-cloud figures of ``evaluated`` against ``reference`` at threshold ``tau``.

    Raises:
        ValueError: an empty cloud or a non-positive ``tau``.
    """
    if not tau > 0:
        raise ValueError(f"tau must be positive, got {tau}")
    to_ref = nearest_distances(evaluated, reference)
    from_ref = nearest_distances(reference, evaluated)
    p, r, f = precision_recall_f(to_ref, from_ref, tau)
    a, b = distance_summary(to_ref), distance_summary(from_ref)
    return C2CResult(
        to_reference=a,
        from_reference=b,
        chamfer=(a["mean"] + b["mean"]) / 2,
        hausdorff=max(a["max"], b["max"]),
        tau=tau,
        precision=p,
        recall=r,
        fscore=f,
    )
