"""fusion: one accurate, metric, coloured point cloud from a LiDAR scan and photos.

The public API re-exported here is small; modules are imported lazily where heavy.
"""

from __future__ import annotations

from fusion.errors import (
    ConfigError,
    FusionError,
    InputError,
    MissingDependency,
    RegistrationFailed,
    StageFailed,
)
from fusion.geometry import estimate_similarity
from fusion.types import CameraView, Cloud, RegistrationResult, Sim3

__version__ = "0.1.0"

__all__ = [
    "CameraView",
    "Cloud",
    "ConfigError",
    "FusionError",
    "InputError",
    "MissingDependency",
    "RegistrationFailed",
    "RegistrationResult",
    "Sim3",
    "StageFailed",
    "__version__",
    "estimate_similarity",
]
