"""Run configuration: pydantic models (``extra="forbid"`` everywhere), YAML loading, overrides.

A run config is a YAML mapping::

    name: demo                 # run name: the run directory is runs/<name> unless --out is given
    seed: 0                    # seed handed to every stage
    executor: {type: local, workers: 2}
    stages:                    # ordered: stages run top to bottom
      scene:                   # the stage's name (its artefacts go to <run>/scene/)
        type: synth            # the stage type (defaults to the name)
        ...                    # the stage type's own options
        inputs: {lidar: other_stage.lidar}   # optional: bind inputs explicitly

Every stage type has its own model (see :mod:`fusion.stages`); the whole file is validated
before anything runs, and every error names the file, the key path and what was expected.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from fusion.errors import ConfigError


class StrictModel(BaseModel):
    """Base of every config model: unknown keys are errors, attribute docstrings become help."""

    model_config = ConfigDict(extra="forbid", use_attribute_docstrings=True, validate_default=True)


class ExecutorConfig(StrictModel):
    """Where chunked work runs."""

    type: Literal["local", "dask"] = "local"
    """`local`: worker processes on this machine; `dask`: tasks on a Dask cluster."""
    workers: int = Field(default=2, ge=0)
    """Number of local worker processes (ignored by `dask`); 0 runs the chunks in this
    process, one after the other."""
    max_in_flight: int = Field(default=4, gt=0)
    """At most this many chunks are queued or running at once (bounds memory)."""
    address: str | None = None
    """Dask scheduler address (e.g. `tcp://host:8786`); empty starts a LocalCluster."""
    start_method: Literal["auto", "fork", "forkserver", "spawn"] = "auto"
    """How local workers start: `auto` forks on Linux (no start-up cost; workers only run
    numpy kernels), `forkserver` or `spawn` start clean interpreters (each imports fusion)."""
    retries: int = Field(default=2, ge=0)
    """Extra tries of a chunk whose worker failed or died."""
    max_memory: int | None = None
    """Memory budget of a chunked stage (align_axes, clip, fuse), as bytes or a size such as
    `4GiB` or `512MB`; `fusion run --max-memory` overrides it. Before a stage starts, its peak
    is estimated as 256 MiB + what it holds whole (fuse: ~200 B a voxel, at most one per point;
    clip: ~100 B a reference point) + (tasks in flight + 1) × chunk_points × bytes a point
    (align ~100, clip ~400, fuse ~200) + 64 MiB a task in flight; its chunk_points (down to
    50,000) and then max_in_flight (down to 1) are lowered until the estimate fits, and a
    budget even that exceeds is refused (exit code 7) before the stage writes anything. The
    values used are in the stage's `memory` metrics. Empty: no budget."""

    @field_validator("max_memory", mode="before")
    @classmethod
    def _size(cls, v: object) -> object:
        if v is None or (isinstance(v, str) and v.strip().lower() in ("", "none")):
            return None
        if not isinstance(v, (int, float, str)):
            raise ValueError("expected a size such as '4GiB' or '512MB'")
        try:
            return parse_bytes(v)
        except ValueError as exc:  # the error report adds the value itself
            raise ValueError(str(exc).split(", got ")[0]) from None


class StageConfig(StrictModel):
    """Options common to every stage."""

    type: str
    """The stage type (see `fusion stages`). Defaults to the stage's name."""
    inputs: dict[str, str | None] = Field(default_factory=dict)
    """Bind a named input to `stage.artefact` or to a file path (relative to the config file),
    or to null to leave an optional input unbound. Unbound inputs take the latest earlier
    stage's artefact of the same name."""


class RunConfig(StrictModel):
    """A whole run: its name, seed, executor and ordered stages."""

    name: str = Field(default="run", pattern=r"^[A-Za-z0-9_.-]+$")
    """Run name; the run directory is `runs/<name>` unless `--out` is given (letters, digits,
    `_`, `.`, `-`; not only dots: `.` and `..` would name runs/ itself or its parent)."""
    seed: int = 0
    """Seed handed to every stage (random sampling, synthetic data)."""
    executor: ExecutorConfig = Field(default_factory=ExecutorConfig)
    """Executor for chunked work."""
    stages: dict[str, StageConfig] = Field(default_factory=dict)
    """Ordered mapping stage name → stage options. Stages run top to bottom."""

    @field_validator("name")
    @classmethod
    def _not_only_dots(cls, v: str) -> str:
        if set(v) == {"."}:
            raise ValueError(f"a run name of only dots would put the run outside runs/, got {v!r}")
        return v


_UNITS = {
    "": 1,
    "b": 1,
    "k": 1000,
    "kb": 1000,
    "m": 1000**2,
    "mb": 1000**2,
    "g": 1000**3,
    "gb": 1000**3,
    "t": 1000**4,
    "tb": 1000**4,
    "kib": 1 << 10,
    "mib": 1 << 20,
    "gib": 1 << 30,
    "tib": 1 << 40,
}
_SIZE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([a-zA-Z]*)\s*$")


def parse_bytes(value: int | float | str) -> int:
    """``4GiB``, ``512MB``, ``1.5G``, ``2_000_000`` or an int → bytes (K/M/G/T are powers of
    1000, KiB/MiB/GiB/TiB of 1024).

    Raises:
        ValueError: not a positive size.
    """
    if isinstance(value, bool):
        raise ValueError(f"expected a size such as '4GiB' or '512MB', got {value!r}")
    if isinstance(value, (int, float)):
        number, unit = float(value), ""
    else:
        m = _SIZE.match(value.replace("_", ""))
        if m is None or m.group(2).lower() not in _UNITS:
            raise ValueError(f"expected a size such as '4GiB' or '512MB', got {value!r}")
        number, unit = float(m.group(1)), m.group(2).lower()
    total = number * _UNITS[unit]
    if not math.isfinite(total) or total > 2**63:
        raise ValueError(f"expected a size below 8 EiB, got {value!r}")
    size = int(total)
    if size <= 0:
        raise ValueError(f"expected a positive size, got {value!r}")
    return size


# --------------------------------------------------------------------------- YAML + overrides


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping with ``yaml.safe_load``.

    Raises:
        ConfigError: missing file, YAML syntax error, or a top level that is not a mapping.
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError("file does not exist" if not p.exists() else "not a file", file=p)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"invalid YAML{where}: {problem}", file=p) from exc
    except UnicodeDecodeError as exc:
        raise ConfigError("not a UTF-8 text file", file=p) from exc
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"expected a mapping at the top level, got {type(data).__name__}", file=p)
    return data


_TOKEN = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def parse_key_path(key: str) -> list[str | int]:
    """``"stages.register.fine[0].max_iterations"`` → ``["stages", "register", "fine", 0, ...]``."""
    parts: list[str | int] = []
    pos = 0
    for m in _TOKEN.finditer(key):
        if m.start() != pos and key[pos : m.start()] != ".":
            raise ConfigError(f"cannot parse key path {key!r}", key=key)
        parts.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
        pos = m.end()
    if not parts or pos != len(key):
        raise ConfigError(f"cannot parse key path {key!r}", key=key)
    return parts


def format_key_path(loc: Sequence[str | int]) -> str:
    """Inverse of :func:`parse_key_path`."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def apply_override(data: dict[str, Any], assignment: str) -> None:
    """Apply ``key.path=value`` (value parsed as YAML) to the raw config mapping in place.

    A path whose first part names a stage may omit ``stages.`` (``scene.seed=3``).
    """
    if "=" not in assignment:
        raise ConfigError(f"--set expects key=value, got {assignment!r}")
    key, _, raw_value = assignment.partition("=")
    key = key.strip()
    try:
        value = yaml.safe_load(raw_value) if raw_value.strip() else ""
    except yaml.YAMLError as exc:
        raise ConfigError(f"cannot parse value {raw_value!r}: {exc}", key=key) from exc
    parts = parse_key_path(key)
    stages = data.get("stages")
    if isinstance(stages, dict) and parts[0] in stages and parts[0] not in RunConfig.model_fields:
        parts = ["stages", *parts]
    node: Any = data
    for i, part in enumerate(parts[:-1]):
        nxt = parts[i + 1]
        if isinstance(part, int):
            if not isinstance(node, list) or part > len(node):
                raise ConfigError(f"index {part} out of range", key=format_key_path(parts[: i + 1]))
            if part == len(node):  # one past the end appends a new item
                node.append([] if isinstance(nxt, int) else {})
            node = node[part]
            continue
        if not isinstance(node, dict):
            raise ConfigError("is not a mapping", key=format_key_path(parts[:i]))
        if part not in node or node[part] is None:
            node[part] = [] if isinstance(nxt, int) else {}
        node = node[part]
    last = parts[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last > len(node):
            raise ConfigError(f"index {last} out of range", key=key)
        if last == len(node):
            node.append(value)
        else:
            node[last] = value
    else:
        if not isinstance(node, dict):
            raise ConfigError("is not a mapping", key=format_key_path(parts[:-1]))
        node[last] = value


# --------------------------------------------------------------------------- error messages


def _model_at(model: type[BaseModel], loc: Sequence[str | int]) -> type[BaseModel] | None:
    """The pydantic model class that owns the last key of ``loc`` (for typo suggestions)."""
    current: Any = model
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        if not (isinstance(current, type) and issubclass(current, BaseModel)):
            return None
        field = current.model_fields.get(str(part))
        if field is None:
            return None
        current = _inner_model(field.annotation)
    return current if isinstance(current, type) and issubclass(current, BaseModel) else None


def _inner_model(annotation: Any) -> Any:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()) or ():
        found = _inner_model(arg)
        if found is not None:
            return found
    return None


def suggest(name: str, choices: Sequence[str]) -> str:
    """``"; did you mean 'x'?"`` when a close match exists, else ``""``."""
    match = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.6)
    return f"; did you mean '{match[0]}'?" if match else ""


def _describe(err: Mapping[str, Any], owner: type[BaseModel] | None) -> str:
    kind = err["type"]
    got = err.get("input")
    ctx = err.get("ctx") or {}
    key = err["loc"][-1] if err["loc"] else ""
    if kind == "extra_forbidden":
        fields = list(owner.model_fields) if owner is not None else []
        known = f" (known keys: {', '.join(fields)})" if fields else ""
        return f"unknown key '{key}'{suggest(str(key), fields) or known}"
    if kind == "missing":
        return "required key is missing"
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {
            "greater_than": ">",
            "greater_than_equal": ">=",
            "less_than": "<",
            "less_than_equal": "<=",
        }[kind]
        bound = next(iter(ctx.values()), "?")
        if kind == "greater_than" and bound == 0:
            what = "a positive integer" if isinstance(got, int) else "a positive number"
            return f"expected {what}, got {got!r}"
        return f"expected a value {op} {bound}, got {got!r}"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return f"expected an integer, got {got!r}"
    if kind in ("float_type", "float_parsing"):
        return f"expected a number, got {got!r}"
    if kind in ("bool_type", "bool_parsing"):
        return f"expected true or false, got {got!r}"
    if kind in ("string_type",):
        return f"expected a string, got {got!r}"
    if kind in ("dict_type", "model_type", "model_attributes_type"):
        return f"expected a mapping, got {type(got).__name__} {got!r}"
    if kind in ("list_type", "tuple_type"):
        return f"expected a list, got {got!r}"
    if kind == "literal_error":
        return f"expected {ctx.get('expected', 'one of the allowed values')}, got {got!r}"
    if kind == "string_pattern_mismatch":
        return f"expected a string matching {ctx.get('pattern')}, got {got!r}"
    if kind in ("too_short", "too_long"):
        return f"{err['msg'].lower()}, got {got!r}"
    msg = str(err.get("msg", "invalid value"))
    return f"{msg[0].lower()}{msg[1:]}, got {got!r}" if msg else f"invalid value {got!r}"


def validation_to_config_error(
    exc: ValidationError,
    model: type[BaseModel],
    *,
    file: str | Path | None,
    prefix: Sequence[str | int] = (),
) -> ConfigError:
    """Turn the first pydantic error into a one-line :class:`ConfigError` naming the key path.

    Further errors are counted in the message so that a user fixes one thing at a time.
    """
    errors = exc.errors()
    first = errors[0]
    loc = [p for p in first["loc"] if not (isinstance(p, str) and p.startswith("function-"))]
    message = _describe(first, _model_at(model, loc))
    if len(errors) > 1:
        message += f" (and {len(errors) - 1} more error{'s' if len(errors) > 2 else ''})"
    return ConfigError(message, file=file, key=format_key_path([*prefix, *loc]) or None)


def model_help(model: type[BaseModel], indent: str = "  ") -> list[str]:
    """Lines ``name (type, default X): description`` for each field of ``model`` (for --help)."""
    lines = []
    for name, field in model.model_fields.items():
        default = field.get_default(call_default_factory=True)
        shown = "required" if field.is_required() else f"default {default!r}"
        ann = getattr(field.annotation, "__name__", None) or str(field.annotation)
        ann = ann.replace("typing.", "")
        doc = " ".join((field.description or "").split())
        lines.append(f"{indent}{name} ({ann}, {shown}): {doc}")
    return lines
