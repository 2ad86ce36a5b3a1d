"""Whole-config validation and input binding: a raw config mapping becomes a :class:`Plan`
(every stage's config model and where each of its inputs comes from) before anything runs."""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from fusion.config import (
    RunConfig,
    StageConfig,
    apply_override,
    load_yaml,
    suggest,
    validation_to_config_error,
)
from fusion.errors import ConfigError
from fusion.pipeline.stage import STAGES, Stage


@dataclass(frozen=True)
class Binding:
    """Where an input comes from: an earlier stage's artefact, or a file."""

    stage: str | None
    artefact: str | None
    path: Path | None

    def describe(self) -> str:
        """``stage.artefact`` or the file path."""
        return f"{self.stage}.{self.artefact}" if self.stage else str(self.path)


@dataclass
class PlannedStage:
    """A validated stage: its name, type, config model and input bindings."""

    name: str
    cls: type[Stage]
    config: StageConfig
    bindings: dict[str, Binding]


@dataclass
class Plan:
    """A validated run: the top-level config and its stages in order."""

    config: RunConfig
    stages: list[PlannedStage]
    source: Path | None

    def resolved(self) -> dict[str, Any]:
        """The resolved config (every default filled in), as plain data."""
        top = self.config.model_dump(mode="json", exclude={"stages"})
        top["stages"] = {s.name: s.config.model_dump(mode="json") for s in self.stages}
        return top


_REF = re.compile(r"^([A-Za-z_][\w-]*)\.([A-Za-z_]\w*)$")
_NAME = re.compile(r"[A-Za-z_][\w-]*")


def plan_run(
    data: Mapping[str, Any], *, source: str | Path | None = None, overrides: Sequence[str] = ()
) -> Plan:
    """Validate a raw config mapping (after ``--set`` overrides) into a :class:`Plan`.

    Raises:
        ConfigError: anything wrong with the config, naming the file and key path.
    """
    raw: dict[str, Any] = json.loads(json.dumps(data, default=str))
    for assignment in overrides:
        apply_override(raw, assignment)
    raw_stages = raw.get("stages")
    if raw_stages is None:
        raw_stages = {}
    if not isinstance(raw_stages, dict):
        raise ConfigError(
            f"expected a mapping of stage name → options, got {type(raw_stages).__name__}",
            file=source,
            key="stages",
        )
    top = {k: v for k, v in raw.items() if k != "stages"}
    try:
        run_config = RunConfig.model_validate(top)
    except ValidationError as exc:
        raise validation_to_config_error(exc, RunConfig, file=source) from None
    base = Path(source).resolve().parent if source is not None else Path.cwd()
    planned: list[PlannedStage] = []
    for name, options in raw_stages.items():
        planned.append(_plan_stage(str(name), options, planned, source, base))
    run_config.stages = {p.name: p.config for p in planned}
    return Plan(config=run_config, stages=planned, source=Path(source) if source else None)


def _plan_stage(
    name: str, options: Any, earlier: list[PlannedStage], source: str | Path | None, base: Path
) -> PlannedStage:
    key = f"stages.{name}"
    if not _NAME.fullmatch(name):
        raise ConfigError("stage names are letters, digits, '_' and '-'", file=source, key=key)
    if options is None:
        options = {}
    if not isinstance(options, dict):
        raise ConfigError(
            f"expected a mapping of stage options, got {options!r}", file=source, key=key
        )
    options = {"type": name, **options}
    cls = STAGES.lookup(options["type"], file=source, key=f"{key}.type")
    try:
        config = cls.Config.model_validate(options)
    except ValidationError as exc:
        raise validation_to_config_error(
            exc, cls.Config, file=source, prefix=["stages", name]
        ) from None
    binder = _Binder(name, cls, earlier, source, base)
    return PlannedStage(name=name, cls=cls, config=config, bindings=binder.bind(config))


@dataclass
class _Binder:
    """Binds one stage's inputs to earlier stages' artefacts or to files."""

    name: str
    cls: type[Stage]
    earlier: list[PlannedStage]
    source: str | Path | None
    base: Path

    def _error(self, message: str, input_name: str) -> ConfigError:
        key = f"stages.{self.name}.inputs.{input_name}"
        return ConfigError(message, file=self.source, key=key)

    def bind(self, config: StageConfig) -> dict[str, Binding]:
        """Every input's binding: explicit (`inputs:`), else the latest earlier producer.

        Raises:
            ConfigError: an unknown input, a reference to a missing output or file, or a
                required input nothing produces.
        """
        for input_name in config.inputs:
            if input_name not in self.cls.inputs:
                raise self._error(
                    f"stage type '{self.cls.type_name}' has no input '{input_name}'"
                    f"{suggest(input_name, list(self.cls.inputs))} "
                    f"(inputs: {', '.join(self.cls.inputs) or '-'})",
                    input_name,
                )
        bindings: dict[str, Binding] = {}
        for input_name, required in self.cls.inputs.items():
            if input_name in config.inputs:
                ref = config.inputs[input_name]
                if ref is None and required:
                    raise self._error(f"required input '{input_name}' cannot be null", input_name)
                if ref is not None:
                    bindings[input_name] = self._explicit(input_name, ref)
                continue  # bound explicitly, or explicitly unbound
            producer = next(
                (p for p in reversed(self.earlier) if input_name in p.cls.outputs), None
            )
            if producer is not None:
                bindings[input_name] = Binding(producer.name, input_name, None)
            elif required:
                raise self._error(
                    f"required input '{input_name}' is not produced by any earlier stage; "
                    "set it to a file or 'stage.artefact'",
                    input_name,
                )
        return bindings

    def _explicit(self, input_name: str, ref: str) -> Binding:
        by_name = {p.name: p for p in self.earlier}
        m = _REF.match(ref)
        if m and m.group(1) in by_name:
            producer = by_name[m.group(1)]
            if m.group(2) not in producer.cls.outputs:
                raise self._error(
                    f"stage '{producer.name}' has no output '{m.group(2)}' (outputs: "
                    f"{', '.join(producer.cls.outputs)})",
                    input_name,
                )
            return Binding(producer.name, m.group(2), None)
        if m and m.group(1) == self.name:
            raise self._error("a stage cannot take its own output as input", input_name)
        path = Path(ref).expanduser()
        path = path if path.is_absolute() else self.base / path
        if not path.exists():
            later = " (stages can only use outputs of stages above them)" if m else ""
            raise self._error(
                f"'{ref}' is neither an earlier stage's output nor an existing file{later}",
                input_name,
            )
        return Binding(None, None, path.resolve())


def load_plan(path: str | Path, overrides: Sequence[str] = ()) -> Plan:
    """Read a YAML config file, apply overrides, and validate it."""
    return plan_run(load_yaml(path), source=path, overrides=overrides)


def resolved_yaml(plan: Plan) -> str:
    """The resolved config as YAML text."""
    return yaml.safe_dump(plan.resolved(), sort_keys=False, allow_unicode=True)
