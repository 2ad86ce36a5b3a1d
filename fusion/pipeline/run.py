"""Running a plan: under the run lock, each stage in order, from the cache when unchanged,
else into a new version folder published when complete; the manifest after each stage."""

from __future__ import annotations

import json
import logging
import shutil
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fusion.atomic import write_json_atomic, write_text_atomic
from fusion.errors import StageFailed
from fusion.memory import check_floor
from fusion.pipeline import store
from fusion.pipeline.cache import (
    STAGE_RECORD,
    HashCache,
    StageRecord,
    hash_path,
    load_record,
    record_intact,
    stage_key,
    stat_sig,
)
from fusion.pipeline.lock import run_lock
from fusion.pipeline.manifest import Manifest, package_versions
from fusion.pipeline.plan import Plan, PlannedStage, resolved_yaml
from fusion.pipeline.stage import StageContext, StageResult
from fusion.resources import ResourceMonitor

log = logging.getLogger(__name__)

RESOLVED_CONFIG = "config.resolved.yaml"

FailureHook = Callable[[Path, str, BaseException], None]
"""``on_failure(run_dir, stage_name, error)``: called once when a stage fails or is refused
(after the manifest says so), e.g. to write a report of the failed run. Its own errors are
logged, never raised over the stage's."""


@dataclass
class RunResult:
    """The outcome of :func:`execute`: the run directory, per-stage records and the manifest."""

    run_dir: Path
    records: list[StageRecord]
    manifest: dict[str, Any]


def execute(
    plan: Plan,
    run_dir: str | Path,
    *,
    force: bool = False,
    progress: bool = True,
    on_failure: FailureHook | None = None,
) -> RunResult:
    """Run the plan's stages in order into ``run_dir``; write the resolved config and manifest.

    Raises:
        ConfigError: another run holds the run directory's lock.
        FusionError: from a stage (input, registration, ...); earlier complete stages stay.
    """
    run_dir = Path(run_dir)
    _check_memory_up_front(plan)
    run_dir.mkdir(parents=True, exist_ok=True)
    with run_lock(run_dir):
        write_text_atomic(run_dir / RESOLVED_CONFIG, resolved_yaml(plan))
        manifest = Manifest(plan, run_dir)
        hashes = HashCache(run_dir / ".hash_cache.json")
        records: dict[str, StageRecord] = {}
        current: str | None = None
        t_run = time.perf_counter()
        try:
            for planned in plan.stages:
                current = planned.name
                record = _run_stage(planned, plan, run_dir, records, hashes, force, progress)
                records[current] = record
                manifest.add(record)
            current = None
        except BaseException as exc:  # the one place a stage failure is caught
            manifest.finish(time.perf_counter() - t_run, exc, current)
            hashes.save()
            if on_failure is not None and current is not None:
                _call_hook(on_failure, run_dir, current, exc)
            raise
        manifest.finish(time.perf_counter() - t_run, None, None)
        hashes.save()
    return RunResult(run_dir=run_dir, records=list(records.values()), manifest=manifest.data)


def _call_hook(hook: FailureHook, run_dir: Path, stage: str, error: BaseException) -> None:
    try:
        hook(run_dir, stage, error)
    except Exception:
        log.exception("the failure hook raised (the stage's own error follows)")


def _check_memory_up_front(plan: Plan) -> None:
    """Under a memory budget, plan every chunked stage whose inputs are all existing files
    before the run starts; one that reads earlier stages' artefacts plans when it starts, but
    the least any chunked stage needs is checked now (before hours of earlier stages)."""
    budget = plan.config.executor.max_memory
    if budget is None:
        return
    for planned in plan.stages:
        if not planned.cls.is_chunked():
            continue
        paths = [b.path for b in planned.bindings.values()]
        if any(p is None or not p.exists() for p in paths):
            check_floor(planned.cls.type_name, budget)
            continue
        inputs = {name: b.path for name, b in planned.bindings.items() if b.path is not None}
        planned.cls().memory_plan(planned.config, inputs, plan.config.executor)


def _bound_inputs(
    planned: PlannedStage, run_dir: Path, done: Mapping[str, StageRecord], hashes: HashCache
) -> tuple[dict[str, Path], dict[str, str]]:
    """Input name → path, and input name → content hash, of a stage about to run."""
    inputs: dict[str, Path] = {}
    input_hashes: dict[str, str] = {}
    for input_name, binding in planned.bindings.items():
        if binding.stage is not None:
            producer = done[binding.stage]
            artefact = binding.artefact or ""
            if artefact not in producer.artefacts:
                raise StageFailed(
                    f"stage {planned.name}: input {input_name} is {binding.describe()}, which "
                    f"stage {binding.stage} did not produce in this run"
                )
            inputs[input_name] = run_dir / binding.stage / producer.artefacts[artefact]
            input_hashes[input_name] = producer.artefact_hashes[artefact]
        else:
            assert binding.path is not None
            inputs[input_name] = binding.path
            input_hashes[input_name] = hashes.get(binding.path)
    return inputs, input_hashes


def _run_stage(
    planned: PlannedStage,
    plan: Plan,
    run_dir: Path,
    done: Mapping[str, StageRecord],
    hashes: HashCache,
    force: bool,
    progress: bool,
) -> StageRecord:
    inputs, input_hashes = _bound_inputs(planned, run_dir, done, hashes)
    config = planned.config.model_dump(mode="json")
    ver = package_versions().get("fusion", "?")
    key = stage_key(planned.cls.type_name, config, plan.config.seed, input_hashes, ver)
    store.recover(run_dir, planned.name)
    stage_dir = run_dir / planned.name
    previous = load_record(stage_dir)
    cached = previous is not None and previous.key == key and record_intact(previous, stage_dir)
    if cached and not force and previous is not None:
        log.info("stage %s: unchanged, using the cached result", planned.name)
        previous.status = "cached"
        return previous
    store.remove_leftovers(run_dir, planned.name)
    out_dir = store.new_version(run_dir, planned.name)
    ctx = StageContext(
        name=planned.name,
        config=planned.config,
        inputs=inputs,
        out_dir=out_dir,
        run_dir=run_dir,
        seed=plan.config.seed,
        executor=plan.config.executor,
        progress=progress,
    )
    log.info("stage %s (%s): running", planned.name, planned.cls.type_name)
    try:
        with ResourceMonitor() as mon:
            result = planned.cls().run(ctx)
        record = _make_record(planned, key, mon, result, out_dir, inputs)
        write_json_atomic(out_dir / STAGE_RECORD, record.to_dict())
        store.publish(run_dir, planned.name, out_dir)
    except BaseException:
        if store.current_version(run_dir, planned.name) != out_dir:
            shutil.rmtree(out_dir, ignore_errors=True)
        raise
    log.info(
        "stage %s: done in %.2f s, peak %.0f MiB", planned.name, record.wall_s, record.peak_rss_mb
    )
    return record


def _make_record(
    planned: PlannedStage,
    key: str,
    mon: ResourceMonitor,
    result: StageResult,
    out_dir: Path,
    inputs: Mapping[str, Path],
) -> StageRecord:
    optional = planned.cls.optional_outputs
    missing = [o for o in planned.cls.outputs if o not in result.artefacts and o not in optional]
    if missing:
        raise StageFailed(f"stage {planned.name}: did not produce {', '.join(missing)}")
    rel: dict[str, str] = {}
    digests: dict[str, str] = {}
    sigs: dict[str, list[int]] = {}
    for name, path in result.artefacts.items():
        p = Path(path).resolve()
        try:
            rel[name] = str(p.relative_to(out_dir.resolve()))
        except ValueError as exc:
            raise StageFailed(
                f"stage {planned.name}: artefact {name} ({p}) is outside its output folder"
            ) from exc
        if not p.exists():
            raise StageFailed(f"stage {planned.name}: artefact {name} ({p}) was not written")
        digests[name] = hash_path(p)
        sigs[name] = stat_sig(p)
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
