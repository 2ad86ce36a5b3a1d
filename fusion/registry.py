"""One generic plug-in registry, :class:`Registry`, with one instance per kind of plug-in.

The instances: stage types (:data:`fusion.pipeline.stage.STAGES`, entry-point group
``fusion.stages``), registrators (:data:`fusion.registration.base.REGISTRATORS`,
``fusion.registrators``), clippers (:data:`fusion.clip.base.CLIPPERS`, ``fusion.clippers``) and
point-cloud readers and writers (:data:`fusion.io.READERS` / :data:`fusion.io.WRITERS`,
``fusion.readers`` / ``fusion.writers``).

Built-in entries are registered by explicit imports inside the package that owns the
registry; a registry whose built-ins would import its own module back (the stages import the
pipeline) names them in ``builtins`` instead, and they are imported on the first look-up.

Third parties use one convention for every kind: an entry point in the kind's group whose name
is the entry's name and whose object is the entry itself (a :class:`~fusion.pipeline.Stage`
subclass, a ``RegistratorEntry``, a ``ClipperEntry``, a reader or writer function). A plug-in
that fails to load is logged and skipped, so a broken plug-in never breaks the built-ins.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Generic, TypeVar

from fusion.config import suggest
from fusion.errors import ConfigError

log = logging.getLogger(__name__)

T = TypeVar("T")
C = TypeVar("C")
F = TypeVar("F")


@dataclass(frozen=True)
class ConfigEntry(Generic[C, F]):
    """An entry that a config section selects by its ``type``.

    Attributes:
        name: the ``type`` value.
        config: the section's config model.
        factory: builds the configured object from a validated section.
        summary: one line for listings (`fusion stages`).
    """

    name: str
    config: type[C]
    factory: F
    summary: str = ""


class Registry(Mapping[str, T], Generic[T]):
    """Name → entry of one kind of plug-in; a read-only mapping once filled.

    Args:
        kind: what an entry is, for messages ("stage", "registrator", "clipper", "reader").
        group: the entry-point group third parties register into, or None.
        builtins: modules that register the built-in entries, imported on the first look-up;
            a mapping name → module imports only the module of the name looked up (so that
            `fusion align-axes` does not import every stage), all of them when listing.
    """

    def __init__(
        self,
        kind: str,
        *,
        group: str | None = None,
        builtins: Sequence[str] | Mapping[str, str] = (),
    ):
        self.kind = kind
        self.group = group
        self.builtins = builtins
        self._entries: dict[str, T] = {}
        self._loaded = False

    def register(self, name: str, entry: T) -> T:
        """Add ``entry`` under ``name`` (a later registration replaces an earlier one)."""
        self._entries[name] = entry
        return entry

    def _load(self) -> None:
        if self._loaded:
            return
        self._loaded = True
        modules = self.builtins.values() if isinstance(self.builtins, Mapping) else self.builtins
        for module in modules:
            importlib.import_module(module)
        if self.group is None:
            return
        for ep in entry_points(group=self.group):
            try:
                self.register(ep.name, ep.load())
            except Exception as exc:  # a broken plug-in must not break the built-ins
                log.warning("could not load %s plug-in %r: %s", self.kind, ep.name, exc)

    def names(self) -> list[str]:
        """Sorted names of the registered entries (built-ins and plug-ins)."""
        self._load()
        return sorted(self._entries)

    def unknown(self, name: object) -> str:
        """The message for an unknown name: a close match when there is one, and every name."""
        names = self.names()
        return (
            f"unknown {self.kind} type {str(name)!r}{suggest(str(name), names)} "
            f"(known types: {', '.join(names) or '-'})"
        )

    def lookup(self, name: object, *, file: str | Path | None = None, key: str | None = None) -> T:
        """The entry registered as ``name``.

        Raises:
            ConfigError: no such entry; names ``file`` and ``key`` (the config field that gave
                the name), suggests a close match and lists the known names.
        """
        if isinstance(self.builtins, Mapping) and name in self.builtins:
            importlib.import_module(self.builtins[str(name)])
            if str(name) in self._entries:
                return self._entries[str(name)]
        self._load()
        entry = self._entries.get(str(name)) if isinstance(name, str) else None
        if entry is None:
            raise ConfigError(self.unknown(name), file=file, key=key)
        return entry

    def __getitem__(self, name: str) -> T:
        self._load()
        return self._entries[name]

    def __iter__(self) -> Iterator[str]:
        self._load()
        return iter(self._entries)

    def __len__(self) -> int:
        self._load()
        return len(self._entries)

    def __contains__(self, name: object) -> bool:
        self._load()
        return name in self._entries


class ConfigRegistry(Registry[ConfigEntry[C, F]]):
    """A registry of entries selected by a config section's ``type``."""

    def add(self, name: str, config: type[C], factory: F, summary: str = "") -> None:
        """Register ``config`` and ``factory`` as type ``name`` (replacing an earlier one)."""
        self.register(name, ConfigEntry(name, config, factory, summary))
