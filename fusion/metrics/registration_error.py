"""Errors of an estimated similarity against the true one."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from fusion.types import Sim3


@dataclass(frozen=True)
class TransformError:
    """How far ``T_est`` is from ``T_true`` (both mapping the same source into the same target).

    Attributes:
        rotation_deg: angle of ``R_trueᵀ R_est``.
        translation: distance between the images of the reference point under the two
            transforms, in target units (the reference point defaults to the source origin;
            pass the source cloud's centroid for a meaningful figure).
        scale_rel: |s_est / s_true − 1|.
    """

    rotation_deg: float
    translation: float
    scale_rel: float

    def to_dict(self) -> dict[str, float]:
        """JSON-ready form."""
        return dict(self.__dict__)


def transform_error(
    T_est: Sim3, T_true: Sim3, reference_point: ArrayLike = (0.0, 0.0, 0.0)
) -> TransformError:
    """Rotation, translation and relative scale errors of ``T_est`` against ``T_true``."""
    dR = T_true.R.T @ T_est.R
    angle = float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1.0, 1.0))))
    p = np.asarray(reference_point, dtype=np.float64).reshape(3)
    translation = float(np.linalg.norm(T_est.apply(p) - T_true.apply(p)))
    return TransformError(angle, translation, abs(T_est.scale / T_true.scale - 1.0))
