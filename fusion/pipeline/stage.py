"""The stage API: what a stage type declares, what it gets when it runs, what it returns, and
the registry of stage types."""

from __future__ import annotations

import importlib.util
import pkgutil
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from fusion.config import ExecutorConfig, StageConfig
from fusion.memory import MemoryPlan
from fusion.registry import Registry
from fusion.types import Sim3


@dataclass
class StageContext:
    """What a running stage gets.

    Attributes:
        name: the stage's name in the config.
        config: its validated config model.
        inputs: input name → path of the bound artefact or file.
        out_dir: folder to write artefacts into (a new version folder, published on success).
        run_dir: the run directory.
        seed: the run's seed.
        executor: executor settings for chunked work.
        progress: whether to show progress bars.
    """

    name: str
    config: StageConfig
    inputs: dict[str, Path]
    out_dir: Path
    run_dir: Path
    seed: int
    executor: ExecutorConfig
    progress: bool = True


@dataclass
class StageResult:
    """What a stage returns: its artefacts (paths inside ``out_dir``), transforms and metrics."""

    artefacts: dict[str, Path]
    transforms: dict[str, Sim3] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)


class Stage(ABC):
    """A pipeline stage type. Subclasses set the class attributes and implement :meth:`run`."""

    type_name: ClassVar[str]
    """The name a config selects the stage by (``type:``)."""
    Config: ClassVar[type[StageConfig]]
    """The stage's config model."""
    inputs: ClassVar[Mapping[str, bool]] = {}
    """Input name → required."""
    outputs: ClassVar[Sequence[str]] = ()
    """Names of the artefacts the stage produces (every one, but for ``optional_outputs``)."""
    optional_outputs: ClassVar[Sequence[str]] = ()
    """Outputs a run may leave out (e.g. with an optional input unbound); a stage bound to
    one that is missing fails with a message naming it."""
    summary: ClassVar[str] = ""
    """One line for `fusion stages`."""

    @abstractmethod
    def run(self, ctx: StageContext) -> StageResult:
        """Produce the declared outputs into ``ctx.out_dir``."""

    def memory_plan(
        self, config: StageConfig, inputs: Mapping[str, Path], executor: ExecutorConfig
    ) -> MemoryPlan | None:
        """The chunk size and tasks in flight this stage uses under ``executor.max_memory``
        (see :mod:`fusion.memory`); None for a stage that is not chunked.

        Raises:
            ResourceError: the budget cannot be met, even with the smallest chunks.
        """
        return None

    @classmethod
    def is_chunked(cls) -> bool:
        """Whether the stage plans its memory (overrides :meth:`memory_plan`)."""
        return cls.memory_plan is not Stage.memory_plan


def _builtin_stages() -> dict[str, str]:
    """Stage name → module of every module in :mod:`fusion.stages` (found without importing)."""
    spec = importlib.util.find_spec("fusion.stages")
    paths = list(spec.submodule_search_locations or []) if spec is not None else []
    return {m.name: f"fusion.stages.{m.name}" for m in pkgutil.iter_modules(paths)}


STAGES: Registry[type[Stage]] = Registry("stage", group="fusion.stages", builtins=_builtin_stages())
"""Registered stage types by name: the built-in ones of :mod:`fusion.stages` (each imported on
its first look-up, as they import this module) and entry-point plug-ins (``fusion.stages``)."""


def register_stage(cls: type[Stage]) -> type[Stage]:
    """Class decorator registering a stage type under ``cls.type_name``."""
    return STAGES.register(cls.type_name, cls)


def load_stage_types() -> Registry[type[Stage]]:
    """The registry with the built-in stages and entry-point plug-ins loaded."""
    return STAGES
