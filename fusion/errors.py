"""The one exception tree of fusion.

Library code raises these; only :mod:`fusion.cli` turns them into messages and exit codes.
Every error carries a one-line, human-readable message that names the file, the field and
what was expected where those are known.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path


class FusionError(Exception):
    """Base of every error fusion raises on purpose. ``exit_code`` is the CLI's exit status.

    Errors cross process boundaries (worker → parent) intact: pickling rebuilds them from the
    finished message and their attributes rather than from ``__init__``'s arguments.
    """

    exit_code: int = 1

    def __reduce__(self) -> tuple[object, ...]:
        return (_rebuild, (type(self), str(self), dict(self.__dict__)))


def _rebuild(cls: type[FusionError], message: str, state: dict[str, object]) -> FusionError:
    err = cls.__new__(cls)
    Exception.__init__(err, message)
    err.__dict__.update(state)
    return err


class ConfigError(FusionError):
    """A configuration file or override is invalid (unknown key, wrong type, bad value)."""

    exit_code = 2

    def __init__(self, message: str, *, file: str | Path | None = None, key: str | None = None):
        self.file = str(file) if file is not None else None
        self.key = key
        prefix = ""
        if self.file:
            prefix += f"{Path(self.file).name}: "
        if key:
            prefix += f"{key}: "
        super().__init__(prefix + message)


class InputError(FusionError):
    """An input file is missing, unreadable or malformed.

    Args:
        file: the offending file.
        problem: what is wrong, e.g. ``"header point count 1000 disagrees with file size"``.
        field: the field or record concerned, if any (``"header.point_count"``).
        expected: what was expected, if it can be said (``"a multiple of 34 bytes"``).
    """

    exit_code = 3

    def __init__(
        self,
        file: str | Path | None,
        problem: str,
        *,
        field: str | None = None,
        expected: str | None = None,
    ):
        self.file = str(file) if file is not None else None
        self.problem = problem
        self.field = field
        self.expected = expected
        parts = [f"{self.file}: " if self.file else ""]
        if field:
            parts.append(f"{field}: ")
        parts.append(problem)
        if expected:
            parts.append(f" (expected {expected})")
        super().__init__("".join(parts))


class RegistrationFailed(FusionError):
    """A registration did not converge or its result failed the quality checks."""

    exit_code = 4

    def __init__(self, message: str, diagnostics: Mapping[str, object] | None = None):
        self.diagnostics = dict(diagnostics or {})
        super().__init__(message)


class AlignmentFailed(FusionError):
    """Axis alignment found no trustworthy building orientation (no walls, low confidence)."""

    exit_code = 4

    def __init__(self, message: str, diagnostics: Mapping[str, object] | None = None):
        self.diagnostics = dict(diagnostics or {})
        super().__init__(message)


class StageFailed(FusionError):
    """A pipeline stage could not produce its outputs for a reason other than bad input."""

    exit_code = 5


class MissingDependency(FusionError):
    """An optional extra is needed for the requested feature (``pip install fusion[learned]``)."""

    exit_code = 6

    def __init__(self, package: str, extra: str, feature: str):
        self.package = package
        self.extra = extra
        super().__init__(
            f"{feature} needs the optional package '{package}': "
            f"install it with `pip install 'fusion[{extra}]'`"
        )


class ResourceError(FusionError):
    """A run would exceed a configured resource limit (memory, disk)."""

    exit_code = 7


EXIT_CODES: dict[str, int] = {
    "ok": 0,
    "error": FusionError.exit_code,
    "config": ConfigError.exit_code,
    "input": InputError.exit_code,
    "registration or alignment failed": RegistrationFailed.exit_code,
    "stage": StageFailed.exit_code,
    "dependency": MissingDependency.exit_code,
    "resource": ResourceError.exit_code,
    "interrupted": 130,
}
"""Documented exit codes of the ``fusion`` command."""
