"""Command-line options generated from the config models, and the stage commands built on them.

Every field of a config model becomes an option: ``voxel_size_m`` → ``--voxel-size-m``, its
type gives the parsing (a ``Literal`` gives choices, a bool ``--x / --no-x``, a fixed tuple N
values), its attribute docstring gives the help and its default is quoted from the model, so
nothing is written twice. A nested model's fields get its name as a prefix (``--colour-k``); a
field selecting one of several models by ``type`` gives a choice option and the members' fields
(the help says which types take each). Fields no single option can hold (lists, mappings) are
set with ``--set KEY=VALUE`` (a YAML value). Options are only set when given, so the model's
own default applies otherwise.

A stage command (:class:`StageCommand`) is a thin front of its stage: it builds the stage's
config model from its options, binds the stage's inputs to its file arguments, runs the stage
(the same :meth:`~fusion.pipeline.Stage.run` a pipeline run calls) into a temporary folder and
moves the artefacts to where ``--out`` asks.
"""

from __future__ import annotations

import argparse
import contextlib
import shutil
import types
import typing
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

from fusion.config import (
    ExecutorConfig,
    RunConfig,
    StageConfig,
    apply_override,
    parse_key_path,
    validation_to_config_error,
)
from fusion.errors import ConfigError, InputError
from fusion.pipeline import STAGES, StageContext, StageResult

SECTIONS: dict[str, type[BaseModel]] = {"run": RunConfig, "executor": ExecutorConfig}
"""Models besides the stage's own whose fields a command may take (``run:seed``)."""
_SCALARS = (bool, int, float, str)


def _strip_none(ann: Any) -> Any:
    if typing.get_origin(ann) is typing.Annotated:
        ann = typing.get_args(ann)[0]
    args = typing.get_args(ann)
    if typing.get_origin(ann) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return rest[0] if len(rest) == 1 else typing.Union[tuple(rest)]  # noqa: UP007
    return ann


def _models_of(ann: Any) -> list[type[BaseModel]]:
    """The models of a union of models (a field selected by ``type``), else []."""
    if typing.get_origin(ann) not in (typing.Union, types.UnionType):
        return []
    args = typing.get_args(ann)
    ok = all(isinstance(a, type) and issubclass(a, BaseModel) for a in args)
    return list(args) if ok else []


def _default_text(info: FieldInfo) -> str:
    if info.is_required():
        return "required"
    value = info.get_default(call_default_factory=True)
    if isinstance(value, BaseModel):
        return ""
    return "unset" if value is None else repr(value) if isinstance(value, str) else str(value)


def _help(info: FieldInfo, extra: str = "") -> str:
    text = " ".join((info.description or "").split()).replace("%", "%%")
    default = _default_text(info)
    return f"{text}{extra}" + (f" (default: {default})" if default else "")


def _parse_kwargs(ann: Any) -> dict[str, Any] | None:
    """argparse keyword arguments for a field type, None when one option cannot hold it."""
    ann = _strip_none(ann)
    if ann is bool:
        return {"action": argparse.BooleanOptionalAction}
    if typing.get_origin(ann) is Literal:
        choices = list(typing.get_args(ann))
        return {"choices": choices, "type": type(choices[0])}
    if ann in _SCALARS:
        return {"type": ann}
    args = typing.get_args(ann)
    if typing.get_origin(ann) is tuple and args and Ellipsis not in args and args[0] in _SCALARS:
        return {"type": args[0], "nargs": len(args), "metavar": tuple("XYZW"[: len(args)])}
    return None


@dataclass
class Generated:
    """The options generated for one command: option dest → (section, key path, model field)."""

    fields: dict[str, tuple[str, str, FieldInfo]] = field(default_factory=dict)
    unions: dict[str, str] = field(default_factory=dict)
    """Key path of a field selected by ``type`` → its default type (used when only the
    members' options are given)."""

    def add_model(
        self,
        parser: argparse._ActionsContainer,
        model: type[BaseModel],
        *,
        section: str = "stage",
        aliases: Mapping[str, Sequence[str]] = {},
        skip: Sequence[str] = (),
        only: Sequence[str] | None = None,
        path: str = "",
        flag: str = "",
    ) -> None:
        """Add an option for each field of ``model`` (recursing into nested models)."""
        for name, info in model.model_fields.items():
            key = f"{path}{name}"
            if key in skip or (only is not None and key not in only):
                continue
            if section == "stage" and not path and name in StageConfig.model_fields:
                continue  # `type` and `inputs` are the command's own business
            ann = _strip_none(info.annotation)
            nested = dict(aliases=aliases, skip=skip, section=section)
            if isinstance(ann, type) and issubclass(ann, BaseModel):
                prefix = f"{flag}{name.replace('_', '-')}-"
                self.add_model(parser, ann, path=f"{key}.", flag=prefix, **nested)  # type: ignore[arg-type]
            elif members := _models_of(ann):
                self._add_union(parser, key, info, members, aliases)
            elif (kwargs := _parse_kwargs(info.annotation)) is not None:
                own = section if section != "stage" and name == "type" else name  # --executor
                flags = [f"--{flag}{own.replace('_', '-')}", *aliases.get(key, ())]
                self._add(parser, flags, section, key, info, _help(info), kwargs)

    def _add(
        self,
        parser: argparse._ActionsContainer,
        flags: Sequence[str],
        section: str,
        key: str,
        info: FieldInfo,
        help_text: str,
        kwargs: dict[str, Any],
    ) -> None:
        dest = f"{section}:{key}"
        if "choices" not in kwargs and "action" not in kwargs:
            kwargs.setdefault("metavar", key.rsplit(".", 1)[-1].upper())
        parser.add_argument(*flags, dest=dest, default=argparse.SUPPRESS, help=help_text, **kwargs)
        self.fields[dest] = (section, key, info)

    def _add_union(
        self,
        parser: argparse._ActionsContainer,
        key: str,
        info: FieldInfo,
        members: list[type[BaseModel]],
        aliases: Mapping[str, Sequence[str]],
    ) -> None:
        """A field selecting one of ``members`` by ``type``: a choice option for the type and
        one option per member field (the help names the types that take it)."""
        names = [typing.get_args(m.model_fields["type"].annotation)[0] for m in members]
        default = info.get_default(call_default_factory=True)
        self.unions[key] = str(getattr(default, "type", names[0]))
        flags = [f"--{key.replace('_', '-')}", *aliases.get(f"{key}.type", ())]
        kwargs = {"choices": names, "type": str}
        text = f"{_help(info)} (default: {self.unions[key]!r})"
        self._add(parser, flags, "stage", f"{key}.type", info, text, kwargs)
        seen: dict[str, list[tuple[str, FieldInfo]]] = {}
        for name, member in zip(names, members, strict=True):
            for fname, finfo in member.model_fields.items():
                if fname != "type" and _parse_kwargs(finfo.annotation) is not None:
                    seen.setdefault(fname, []).append((name, finfo))
        for fname, takers in seen.items():
            first = takers[0][1]
            text = " ".join((first.description or "").split()).replace("%", "%%")
            by_type = "; ".join(f"{t}: default {_default_text(i)}" for t, i in takers)
            path = f"{key}.{fname}"
            flags = [f"--{fname.replace('_', '-')}", *aliases.get(path, ())]
            kwargs = _parse_kwargs(first.annotation) or {}
            self._add(parser, flags, "stage", path, first, f"{text} ({by_type})", kwargs)

    def values(self, args: argparse.Namespace) -> dict[str, dict[str, Any]]:
        """Section → key path → value of the options given on the command line."""
        out: dict[str, dict[str, Any]] = {}
        for dest, value in vars(args).items():
            if dest in self.fields:
                section, key, _ = self.fields[dest]
                value = list(value) if isinstance(value, tuple) else value
                out.setdefault(section, {})[key] = value
        stage = out.get("stage", {})
        for key, default in self.unions.items():
            if any(k.startswith(f"{key}.") for k in stage):
                stage.setdefault(f"{key}.type", default)
        return out


def build_model(
    model: type[BaseModel],
    given: Mapping[str, Any],
    *,
    base: Mapping[str, Any] | None = None,
    sets: Sequence[str] = (),
    file: str | Path | None = None,
) -> Any:
    """``model`` from ``base`` data, ``--set`` assignments and the given options (key path →
    value), in that order of precedence (last wins).

    Raises:
        ConfigError: invalid values, naming the key path.
    """
    data: dict[str, Any] = dict(base or {})
    for assignment in sets:
        apply_override(data, assignment)
    for key, value in given.items():
        node = data
        parts = [str(p) for p in parse_key_path(key)]
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise validation_to_config_error(exc, model, file=file) from None


Place = Callable[[StageResult, Path, argparse.Namespace], dict[str, Path]]
"""Moves a stage's artefacts from its temporary folder to their final paths (name → path)."""


def place_in_folder(result: StageResult, tmp: Path, args: argparse.Namespace) -> dict[str, Path]:
    """Every artefact into the folder ``--out`` under its own name (replacing what is there)."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    placed = {}
    for name, path in result.artefacts.items():
        target = out / Path(path).relative_to(tmp)
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        Path(path).replace(target)
        placed[name] = target
    return placed


def place_beside(main: str, out_arg: str = "out") -> Place:
    """The artefact ``main`` to the file ``args.<out_arg>``, the others beside it named after
    it (``OUT.yaw.json`` for ``yaw.json`` beside ``OUT.las``: ``OUT.yaw.json``)."""

    def place(result: StageResult, tmp: Path, args: argparse.Namespace) -> dict[str, Path]:
        out = Path(getattr(args, out_arg))
        placed = {}
        for name, path in result.artefacts.items():
            target = out if name == main else out.with_name(f"{out.stem}.{Path(path).name}")
            Path(path).replace(target)
            placed[name] = target
        return placed

    return place


@dataclass
class StageCommand:
    """A sub-command that runs one stage on files.

    Attributes:
        stage: the stage type.
        inputs: stage input → the argparse dest of the file argument binding it.
        place: where the artefacts go (:func:`place_in_folder`, :func:`place_beside`).
        out_dir: the argparse dest of the path the temporary folder is made beside.
        run_options: RunConfig / ExecutorConfig fields the command takes (``executor:workers``).
        aliases: key path → extra flags kept for compatibility (``voxel_size_m``: --voxel-size).
        skip: stage fields without an option of their own (still settable with --set).
        prepare: adjusts the config data from the arguments before validation (optional).
    """

    stage: str
    inputs: Mapping[str, str]
    place: Place = place_in_folder
    out_dir: str = "out"
    run_options: Sequence[str] = ()
    aliases: Mapping[str, Sequence[str]] = field(default_factory=dict)
    skip: Sequence[str] = ()
    prepare: Callable[[dict[str, Any], argparse.Namespace], None] | None = None
    generated: Generated = field(default_factory=Generated)

    def add_options(self, parser: argparse.ArgumentParser) -> None:
        """The stage's config options, the run and executor options, and --set."""
        model = STAGES.lookup(self.stage).Config
        self.generated = add_config_options(
            parser, model, self.stage, self.aliases, self.skip, self.run_options
        )

    def config(self, args: argparse.Namespace) -> tuple[StageConfig, RunConfig, ExecutorConfig]:
        """The stage's config, the run's and the executor's, from the parsed arguments."""
        data: dict[str, Any] = {}
        if self.prepare is not None:
            self.prepare(data, args)
        values = self.generated.values(args)
        config = build_model(
            STAGES.lookup(self.stage).Config, values.get("stage", {}), base=data, sets=args.set
        )
        run = build_model(RunConfig, values.get("run", {}))
        executor = build_model(ExecutorConfig, values.get("executor", {}))
        return config, run, executor

    def run(self, args: argparse.Namespace) -> tuple[StageResult, dict[str, Path]]:
        """Build the config, run the stage into a temporary folder, place its artefacts."""
        cls = STAGES.lookup(self.stage)
        config, run, executor = self.config(args)
        inputs = {k: Path(getattr(args, d)) for k, d in self.inputs.items() if getattr(args, d)}
        missing = [k for k, req in cls.inputs.items() if req and k not in inputs]
        if missing:
            raise ConfigError(f"{self.stage} needs the input(s) {', '.join(missing)}")
        anchor = Path(getattr(args, self.out_dir))
        for path in inputs.values():
            if path.exists() and path.resolve() == anchor.resolve():
                raise InputError(
                    path, "output would overwrite the input; inputs are never modified"
                )
        anchor.parent.mkdir(parents=True, exist_ok=True)
        tmp = anchor.parent / f".{anchor.name}.tmp-{uuid.uuid4().hex[:8]}"
        tmp.mkdir()
        try:
            ctx = StageContext(
                self.stage, config, inputs, tmp, tmp, run.seed, executor, not args.quiet
            )
            result = cls().run(ctx)
            return result, self.place(result, tmp, args)
        finally:
            with contextlib.suppress(FileNotFoundError):
                shutil.rmtree(tmp)


def add_config_options(
    parser: argparse.ArgumentParser,
    model: type[BaseModel],
    stage: str,
    aliases: Mapping[str, Sequence[str]] = {},
    skip: Sequence[str] = (),
    run_options: Sequence[str] = (),
) -> Generated:
    """Options for ``model``'s fields, the ``run_options`` (``section:key``) and --set; the
    parser's ``generated`` default holds what was added (for :meth:`Generated.values`)."""
    generated = Generated()
    group = parser.add_argument_group(f"options of the {stage} stage")
    generated.add_model(group, model, aliases=aliases, skip=skip)
    by_section: dict[str, list[str]] = {}
    for option in run_options:
        section, _, key = option.partition(":")
        by_section.setdefault(section, []).append(key)
    for section, keys in by_section.items():
        group = parser.add_argument_group(f"{section} options")
        generated.add_model(group, SECTIONS[section], section=section, aliases=aliases, only=keys)
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"any option of `fusion stages {stage}` by its key path, e.g. a list or a nested "
        "field (VALUE is YAML); repeatable",
    )
    parser.set_defaults(generated=generated)
    return generated
