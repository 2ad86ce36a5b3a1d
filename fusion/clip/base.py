"""The clipper registry: config models selected by ``type`` and factories building regions.

A clipper type is a config model (a :class:`ClipperConfig` subclass whose ``type`` is a
``Literal`` of its name) plus a factory ``(config, ClipInputs) -> Region``. Built-in types are
registered by explicit imports in :mod:`fusion.clip`; third parties add theirs through the
entry-point group ``fusion.clippers`` (each entry point names a :class:`ClipperEntry`; see
:mod:`fusion.registry`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from pydantic import ValidationError

from fusion.config import StrictModel, validation_to_config_error
from fusion.errors import ConfigError
from fusion.registry import ConfigEntry, ConfigRegistry
from fusion.types import F64, CameraView


class ClipperConfig(StrictModel):
    """Base of every clipper's options; ``type`` selects the clipper."""

    type: str
    """The clipper type: `convex_hull`, `camera_hull` or `camera_plane`."""


@dataclass
class ClipInputs:
    """What a clipper may build its region from (all in the frame of the cloud to clip).

    Attributes:
        reference: (M, 3) float64 reference points (e.g. the registered photo cloud), or None.
        cameras: calibrated views in the same frame, or None.
        reference_name: file the reference came from (for error messages).
        cameras_name: file the cameras came from.
    """

    reference: F64 | None = None
    cameras: list[CameraView] | None = None
    reference_name: str | None = None
    cameras_name: str | None = None
    diagnostics: dict[str, Any] = field(default_factory=dict)


class Region(Protocol):
    """A picklable region of space; ``contains`` is vectorised and works on any chunk."""

    def contains(self, xyz: F64) -> Any:
        """(N,) bool: which of the (N, 3) points (cloud frame) lie inside."""
        ...

    def describe(self) -> dict[str, Any]:
        """JSON-ready description (type, sizes, bounds)."""
        ...


Factory = Callable[[Any, ClipInputs], Region]


ClipperEntry = ConfigEntry[ClipperConfig, Factory]
"""One registry entry: its config model, its factory and a one-line summary."""


CLIPPERS: ConfigRegistry[ClipperConfig, Factory] = ConfigRegistry(
    "clipper", group="fusion.clippers"
)
"""Registered clipper types by name; the built-ins register on importing :mod:`fusion.clip`,
plug-ins through the entry-point group ``fusion.clippers``."""


register_clipper = CLIPPERS.add
"""Add a clipper type: ``register_clipper(name, config_model, factory, summary)``."""


def registry() -> ConfigRegistry[ClipperConfig, Factory]:
    """The registry with the built-in types and entry-point plug-ins loaded."""
    return CLIPPERS


def known_names() -> list[str]:
    """Sorted names of the registered clipper types."""
    return CLIPPERS.names()


def validate_clipper_config(data: Any) -> ClipperConfig:
    """Validate one clipper section (a mapping with ``type``) into its config model.

    Raises:
        ConfigError: not a mapping, unknown ``type`` (listing the known ones), bad options.
    """
    if isinstance(data, ClipperConfig):
        return data
    if not isinstance(data, dict):
        raise ConfigError(f"expected a mapping with a 'type', got {data!r}", key="method")
    model = CLIPPERS.lookup(data.get("type"), key="method.type").config
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise validation_to_config_error(exc, model, file=None, prefix=["method"]) from None


def build_region(config: ClipperConfig | dict[str, Any], inputs: ClipInputs) -> Region:
    """The region a clipper config section describes, built from ``inputs``.

    Raises:
        ConfigError: invalid section. InputError: inputs the clipper cannot use (too few or
            degenerate points, missing cameras or reference).
    """
    cfg = validate_clipper_config(config)
    return CLIPPERS[cfg.type].factory(cfg, inputs)
