"""Stages, their registry, whole-config validation, and the run loop with caching and manifest.

A stage type is a :class:`Stage` subclass registered with :func:`register_stage`. It declares a
config model (a :class:`~fusion.config.StageConfig` subclass), named inputs and named outputs
(artefacts). :func:`plan_run` validates the whole config and binds every input before anything
runs; :func:`execute` runs the stages in order into a run directory.

Caching: a stage's key is the hash of its type, resolved config, the run seed and the content
hashes of its inputs. When ``<run>/<stage>/.stage.json`` holds the same key and its artefacts
are intact, the stage is not recomputed (unless ``force``).

Atomicity: a stage writes into a temporary folder that replaces ``<run>/<stage>/`` only when
the stage has finished, so a complete earlier result is never replaced by a partial one.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import platform
import re
import shutil
import sys
import time
import uuid
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, entry_points, version
from pathlib import Path
from typing import Any, ClassVar

import yaml
from pydantic import ValidationError

from fusion.atomic import write_json_atomic, write_text_atomic
from fusion.config import (
    ExecutorConfig,
    RunConfig,
    StageConfig,
    apply_override,
    load_yaml,
    suggest,
    validation_to_config_error,
)
from fusion.errors import ConfigError, StageFailed
from fusion.memory import MemoryPlan, check_floor
from fusion.resources import ResourceMonitor
from fusion.types import Sim3

log = logging.getLogger(__name__)

STAGE_RECORD = ".stage.json"
MANIFEST = "manifest.json"
RESOLVED_CONFIG = "config.resolved.yaml"


# --------------------------------------------------------------------------- stage API


@dataclass
class StageContext:
    """What a running stage gets.

    Attributes:
        name: the stage's name in the config.
        config: its validated config model.
        inputs: input name → path of the bound artefact or file.
        out_dir: folder to write artefacts into (a temporary folder, renamed on success).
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
    """Names of the artefacts the stage always produces."""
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


STAGES: dict[str, type[Stage]] = {}
"""Registered stage types by name."""
_stage_plugins_loaded = False


def register_stage(cls: type[Stage]) -> type[Stage]:
    """Class decorator registering a stage type under ``cls.type_name``."""
    STAGES[cls.type_name] = cls
    return cls


def load_stage_types() -> dict[str, type[Stage]]:
    """The registry with the built-in stages and entry-point plug-ins (group ``fusion.stages``)."""
    global _stage_plugins_loaded
    import fusion.stages  # noqa: F401  registers the built-in stages

    if not _stage_plugins_loaded:
        _stage_plugins_loaded = True
        for ep in entry_points(group="fusion.stages"):
            try:
                register_stage(ep.load())
            except Exception as exc:
                log.warning("could not load stage plug-in %r: %s", ep.name, exc)
    return STAGES


# --------------------------------------------------------------------------- planning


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


def plan_run(
    data: Mapping[str, Any], *, source: str | Path | None = None, overrides: Sequence[str] = ()
) -> Plan:
    """Validate a raw config mapping (after ``--set`` overrides) into a :class:`Plan`.

    Raises:
        ConfigError: anything wrong with the config, naming the file and key path.
    """
    registry = load_stage_types()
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
        planned.append(_plan_stage(str(name), options, planned, registry, source, base))
    run_config.stages = {p.name: p.config for p in planned}
    return Plan(config=run_config, stages=planned, source=Path(source) if source else None)


def _plan_stage(
    name: str,
    options: Any,
    earlier: list[PlannedStage],
    registry: Mapping[str, type[Stage]],
    source: str | Path | None,
    base: Path,
) -> PlannedStage:
    key = f"stages.{name}"
    if not re.fullmatch(r"[A-Za-z_][\w-]*", name):
        raise ConfigError("stage names are letters, digits, '_' and '-'", file=source, key=key)
    if options is None:
        options = {}
    if not isinstance(options, dict):
        raise ConfigError(
            f"expected a mapping of stage options, got {options!r}", file=source, key=key
        )
    options = {"type": name, **options}
    type_name = options["type"]
    if type_name not in registry:
        known = ", ".join(sorted(registry))
        hint = suggest(str(type_name), list(registry))
        raise ConfigError(
            f"unknown stage type '{type_name}'{hint} (known types: {known})",
            file=source,
            key=f"{key}.type",
        )
    cls = registry[type_name]
    try:
        config = cls.Config.model_validate(options)
    except ValidationError as exc:
        raise validation_to_config_error(
            exc, cls.Config, file=source, prefix=["stages", name]
        ) from None
    bindings = _bind_inputs(name, cls, config, earlier, source, base)
    return PlannedStage(name=name, cls=cls, config=config, bindings=bindings)


def _bind_inputs(
    name: str,
    cls: type[Stage],
    config: StageConfig,
    earlier: list[PlannedStage],
    source: str | Path | None,
    base: Path,
) -> dict[str, Binding]:
    by_name = {p.name: p for p in earlier}
    bindings: dict[str, Binding] = {}
    for input_name in config.inputs:
        if input_name not in cls.inputs:
            raise ConfigError(
                f"stage type '{cls.type_name}' has no input '{input_name}'"
                f"{suggest(input_name, list(cls.inputs))} (inputs: {', '.join(cls.inputs) or '-'})",
                file=source,
                key=f"stages.{name}.inputs.{input_name}",
            )
    for input_name, required in cls.inputs.items():
        key = f"stages.{name}.inputs.{input_name}"
        ref = config.inputs.get(input_name)
        if input_name in config.inputs and ref is None:
            if required:
                raise ConfigError(
                    f"required input '{input_name}' cannot be null", file=source, key=key
                )
            continue  # explicitly unbound
        if ref is not None:
            m = _REF.match(ref)
            if m and m.group(1) in by_name:
                producer = by_name[m.group(1)]
                if m.group(2) not in producer.cls.outputs:
                    raise ConfigError(
                        f"stage '{producer.name}' has no output '{m.group(2)}' (outputs: "
                        f"{', '.join(producer.cls.outputs)})",
                        file=source,
                        key=key,
                    )
                bindings[input_name] = Binding(producer.name, m.group(2), None)
                continue
            if m and m.group(1) == name:
                raise ConfigError(
                    "a stage cannot take its own output as input", file=source, key=key
                )
            path = Path(ref).expanduser()
            path = path if path.is_absolute() else base / path
            if not path.exists():
                later = " (stages can only use outputs of stages above them)" if m else ""
                raise ConfigError(
                    f"'{ref}' is neither an earlier stage's output nor an existing file{later}",
                    file=source,
                    key=key,
                )
            bindings[input_name] = Binding(None, None, path.resolve())
            continue
        producer_match = next((p for p in reversed(earlier) if input_name in p.cls.outputs), None)
        if producer_match is not None:
            bindings[input_name] = Binding(producer_match.name, input_name, None)
        elif required:
            raise ConfigError(
                f"required input '{input_name}' is not produced by any earlier stage; "
                f"set it to a file or 'stage.artefact'",
                file=source,
                key=key,
            )
    return bindings


def load_plan(path: str | Path, overrides: Sequence[str] = ()) -> Plan:
    """Read a YAML config file, apply overrides, and validate it."""
    return plan_run(load_yaml(path), source=path, overrides=overrides)


def resolved_yaml(plan: Plan) -> str:
    """The resolved config as YAML text."""
    return yaml.safe_dump(plan.resolved(), sort_keys=False, allow_unicode=True)


# --------------------------------------------------------------------------- hashing


def hash_path(path: Path, chunk_bytes: int = 1 << 22) -> str:
    """sha256 of a file's content, or of a folder's (relative names + contents, sorted)."""
    h = hashlib.sha256()
    if path.is_dir():
        for child in sorted(p for p in path.rglob("*") if p.is_file()):
            h.update(str(child.relative_to(path)).encode())
            h.update(hash_path(child).encode())
        return h.hexdigest()
    with path.open("rb") as f:
        while block := f.read(chunk_bytes):
            h.update(block)
    return h.hexdigest()


def _stat_sig(path: Path) -> list[int]:
    if path.is_dir():
        files = [p for p in path.rglob("*") if p.is_file()]
        return [
            len(files),
            sum(p.stat().st_size for p in files),
            max((p.stat().st_mtime_ns for p in files), default=0),
        ]
    st = path.stat()
    return [1, st.st_size, st.st_mtime_ns]


class HashCache:
    """Content hashes of files keyed by (path, size, mtime), kept in the run directory."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.entries: dict[str, Any] = {}
        if path.is_file():
            try:
                self.entries = json.loads(path.read_text())
            except (OSError, ValueError):
                self.entries = {}

    def get(self, target: Path) -> str:
        """The content hash of ``target``, computed only when it changed."""
        key = str(target.resolve())
        sig = _stat_sig(target)
        hit = self.entries.get(key)
        if hit and hit[0] == sig:
            return str(hit[1])
        digest = hash_path(target)
        self.entries[key] = [sig, digest]
        return digest

    def save(self) -> None:
        """Persist the cache (atomically)."""
        write_json_atomic(self.path, self.entries)


# --------------------------------------------------------------------------- running


@dataclass
class StageRecord:
    """What a finished stage left: written to ``<stage>/.stage.json`` and to the manifest."""

    name: str
    type: str
    key: str
    status: str
    wall_s: float
    peak_rss_mb: float
    artefacts: dict[str, str]
    artefact_hashes: dict[str, str]
    artefact_sigs: dict[str, list[int]]
    inputs: dict[str, str]
    transforms: dict[str, Any]
    metrics: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return dict(self.__dict__)


def _package_versions() -> dict[str, str]:
    names = [
        "fusion",
        "numpy",
        "scipy",
        "open3d",
        "laspy",
        "lazrs",
        "pydantic",
        "pyyaml",
        "pycolmap",
        "opencv-python-headless",
        "probreg",
        "small_gicp",
        "dask",
        "distributed",
        "torch",
        "pye57",
        "pyproj",
        "matplotlib",
    ]
    out = {"python": platform.python_version()}
    for n in names:
        try:
            out[n] = version(n)
        except PackageNotFoundError:
            continue
    return out


def _stage_key(planned: PlannedStage, seed: int, input_hashes: Mapping[str, str]) -> str:
    payload = {
        "type": planned.cls.type_name,
        "config": planned.config.model_dump(mode="json"),
        "seed": seed,
        "inputs": dict(sorted(input_hashes.items())),
        "fusion": _package_versions().get("fusion", "?"),
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _load_record(stage_dir: Path) -> StageRecord | None:
    path = stage_dir / STAGE_RECORD
    if not path.is_file():
        return None
    try:
        return StageRecord(**json.loads(path.read_text()))
    except (OSError, ValueError, TypeError):
        return None


def _record_intact(record: StageRecord, stage_dir: Path) -> bool:
    for name, rel in record.artefacts.items():
        p = stage_dir / rel
        if not p.exists() or _stat_sig(p) != record.artefact_sigs.get(name):
            return False
    return True


@dataclass
class RunResult:
    """The outcome of :func:`execute`: the run directory, per-stage records and the manifest."""

    run_dir: Path
    records: list[StageRecord]
    manifest: dict[str, Any]


def execute(
    plan: Plan, run_dir: str | Path, *, force: bool = False, progress: bool = True
) -> RunResult:
    """Run the plan's stages in order into ``run_dir``; write the resolved config and manifest.

    Raises:
        FusionError: from a stage (input, registration, ...); earlier complete stages stay.
    """
    run_dir = Path(run_dir)
    _check_memory_up_front(plan)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(run_dir / RESOLVED_CONFIG, resolved_yaml(plan))
    hashes = HashCache(run_dir / ".hash_cache.json")
    manifest: dict[str, Any] = {
        "fusion_version": _package_versions().get("fusion"),
        "config_file": str(plan.source) if plan.source else None,
        "config": plan.resolved(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": sys.argv,
        "platform": {"system": platform.platform(), "cpus": os.cpu_count()},
        "packages": _package_versions(),
        "status": "running",
        "stages": [],
        "transforms": {},
        "metrics": {},
    }
    records: dict[str, StageRecord] = {}
    t_run = time.perf_counter()
    try:
        for planned in plan.stages:
            record = _run_stage(planned, plan, run_dir, records, hashes, force, progress)
            records[planned.name] = record
            manifest["stages"].append(record.to_dict())
            for k, v in record.transforms.items():
                manifest["transforms"][f"{planned.name}.{k}"] = v
            if record.metrics:
                manifest["metrics"][planned.name] = record.metrics
            write_json_atomic(run_dir / MANIFEST, manifest)
        manifest["status"] = "complete"
    except BaseException as exc:
        manifest["status"] = "failed"
        manifest["error"] = f"{type(exc).__name__}: {exc}"
        raise
    finally:
        manifest["wall_s"] = time.perf_counter() - t_run
        hashes.save()
        write_json_atomic(run_dir / MANIFEST, manifest)
    return RunResult(run_dir=run_dir, records=list(records.values()), manifest=manifest)


def _check_memory_up_front(plan: Plan) -> None:
    """Under a memory budget, plan every chunked stage whose inputs are all existing files
    before the run starts; one that reads earlier stages' artefacts plans when it starts, but
    the least any chunked stage needs is checked now (before hours of earlier stages)."""
    budget = plan.config.executor.max_memory
    if budget is None:
        return
    for planned in plan.stages:
        if planned.cls.memory_plan is Stage.memory_plan:
            continue  # not a chunked stage
        paths = [b.path for b in planned.bindings.values()]
        if any(p is None or not p.exists() for p in paths):
            check_floor(planned.cls.type_name, budget)
            continue
        inputs = {name: b.path for name, b in planned.bindings.items() if b.path is not None}
        planned.cls().memory_plan(planned.config, inputs, plan.config.executor)


def _run_stage(
    planned: PlannedStage,
    plan: Plan,
    run_dir: Path,
    done: Mapping[str, StageRecord],
    hashes: HashCache,
    force: bool,
    progress: bool,
) -> StageRecord:
    inputs: dict[str, Path] = {}
    input_hashes: dict[str, str] = {}
    for input_name, binding in planned.bindings.items():
        if binding.stage is not None:
            producer = done[binding.stage]
            inputs[input_name] = (
                run_dir / binding.stage / producer.artefacts[binding.artefact or ""]
            )
            input_hashes[input_name] = producer.artefact_hashes[binding.artefact or ""]
        else:
            assert binding.path is not None
            inputs[input_name] = binding.path
            input_hashes[input_name] = hashes.get(binding.path)
    key = _stage_key(planned, plan.config.seed, input_hashes)
    stage_dir = run_dir / planned.name
    previous = _load_record(stage_dir)
    if (
        not force
        and previous is not None
        and previous.key == key
        and _record_intact(previous, stage_dir)
    ):
        log.info("stage %s: unchanged, using the cached result", planned.name)
        previous.status = "cached"
        return previous
    _remove_leftovers(run_dir, planned.name)
    tmp_dir = run_dir / f".{planned.name}.tmp-{uuid.uuid4().hex[:8]}"
    tmp_dir.mkdir()
    ctx = StageContext(
        name=planned.name,
        config=planned.config,
        inputs=inputs,
        out_dir=tmp_dir,
        run_dir=run_dir,
        seed=plan.config.seed,
        executor=plan.config.executor,
        progress=progress,
    )
    log.info("stage %s (%s): running", planned.name, planned.cls.type_name)
    try:
        with ResourceMonitor() as mon:
            result = planned.cls().run(ctx)
        record = _make_record(planned, key, mon, result, tmp_dir, inputs)
        write_json_atomic(tmp_dir / STAGE_RECORD, record.to_dict())
        _swap_in(tmp_dir, stage_dir)
    except BaseException:
        shutil.rmtree(tmp_dir, ignore_errors=True)
        raise
    log.info(
        "stage %s: done in %.2f s, peak %.0f MiB", planned.name, record.wall_s, record.peak_rss_mb
    )
    return record


def _remove_leftovers(run_dir: Path, name: str) -> None:
    """Remove the temporary folders of a run of stage ``name`` that was killed before it could
    clean up (``.NAME.tmp-*``, ``.NAME.old-*``); they never hold the stage's current result."""
    for pattern in (f".{name}.tmp-*", f".{name}.old-*"):
        for stale in run_dir.glob(pattern):
            log.info("removing %s left by an interrupted run", stale.name)
            shutil.rmtree(stale, ignore_errors=True)


def _make_record(
    planned: PlannedStage,
    key: str,
    mon: ResourceMonitor,
    result: StageResult,
    tmp_dir: Path,
    inputs: Mapping[str, Path],
) -> StageRecord:
    missing = [o for o in planned.cls.outputs if o not in result.artefacts]
    if missing:
        raise StageFailed(f"stage {planned.name}: did not produce {', '.join(missing)}")
    rel: dict[str, str] = {}
    digests: dict[str, str] = {}
    sigs: dict[str, list[int]] = {}
    for name, path in result.artefacts.items():
        p = Path(path).resolve()
        try:
            rel[name] = str(p.relative_to(tmp_dir.resolve()))
        except ValueError as exc:
            raise StageFailed(
                f"stage {planned.name}: artefact {name} ({p}) is outside its output folder"
            ) from exc
        if not p.exists():
            raise StageFailed(f"stage {planned.name}: artefact {name} ({p}) was not written")
        digests[name] = hash_path(p)
        sigs[name] = _stat_sig(p)
    return StageRecord(
        name=planned.name,
        type=planned.cls.type_name,
        key=key,
        status="ran",
        wall_s=round(mon.wall_s, 4),
        peak_rss_mb=round(mon.peak_rss_mb, 1),
        artefacts=rel,
        artefact_hashes=digests,
        artefact_sigs=sigs,
        inputs={k: str(v) for k, v in inputs.items()},
        transforms={k: v.to_dict() for k, v in result.transforms.items()},
        metrics=json.loads(json.dumps(result.metrics, default=_json_scalar)),
    )


def _json_scalar(obj: Any) -> Any:
    try:
        return obj.item()
    except AttributeError:
        return obj.tolist() if hasattr(obj, "tolist") else str(obj)


def _swap_in(tmp_dir: Path, stage_dir: Path) -> None:
    """Replace ``stage_dir`` by ``tmp_dir`` (a complete result) with renames only."""
    old = None
    if stage_dir.exists():
        old = stage_dir.with_name(f".{stage_dir.name}.old-{uuid.uuid4().hex[:8]}")
        os.replace(stage_dir, old)
    os.replace(tmp_dir, stage_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
