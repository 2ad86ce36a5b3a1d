"""Importing optional packages (the extras) with an error that names the extra to install."""

from __future__ import annotations

import importlib
from types import ModuleType

from fusion.errors import MissingDependency


def optional_import(module: str, extra: str, feature: str) -> ModuleType:
    """Import ``module`` (e.g. ``"probreg.cpd"``) or raise :class:`MissingDependency` saying
    that ``feature`` needs ``pip install 'fusion[extra]'``."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingDependency(module.split(".")[0], extra, feature) from exc
