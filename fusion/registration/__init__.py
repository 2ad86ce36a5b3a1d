"""Registration of a photogrammetry cloud onto a LiDAR cloud, with scale recovery.

``register_clouds(source, target, RegistrationConfig())`` runs preprocess → scale search with a
coarse registrator → fine chain → checks. Registrators live in a registry (``registry()``),
filled by the explicit imports below and the entry-point group ``fusion.registrators``.
"""

from __future__ import annotations

# The built-in registrators register themselves on import; the learned ones import no torch.
from fusion.registration import classical as _classical  # noqa: F401  isort: skip
from fusion.registration import learned as _learned  # noqa: F401  isort: skip

from fusion.registration.base import (
    REGISTRATORS,
    Registrator,
    RegistratorConfig,
    build_registrator,
    known_names,
    register_registrator,
    registry,
)
from fusion.registration.config import RegistrationConfig
from fusion.registration.run import RegistrationOutcome, register_clouds

__all__ = [
    "REGISTRATORS",
    "RegistrationConfig",
    "RegistrationOutcome",
    "Registrator",
    "RegistratorConfig",
    "build_registrator",
    "known_names",
    "register_clouds",
    "register_registrator",
    "registry",
]
