"""The pipeline: stage types and their registry, whole-config validation with input binding,
content hashing and the stage cache, the run (lock, versioned stage folders, manifest).

A stage type is a :class:`Stage` subclass registered with :func:`register_stage`. It declares a
config model (a :class:`~fusion.config.StageConfig` subclass), named inputs and named outputs
(artefacts). :func:`plan_run` validates the whole config and binds every input before anything
runs; :func:`execute` runs the stages in order into a run directory.

Modules: :mod:`.stage` (the stage API and registry), :mod:`.plan` (validation and binding),
:mod:`.cache` (hashes, stage records, cache keys), :mod:`.store` (versioned stage folders and
their atomic swap), :mod:`.lock` (one run per directory), :mod:`.manifest`, :mod:`.run`.
"""

from fusion.pipeline.cache import STAGE_RECORD, HashCache, StageRecord, hash_path
from fusion.pipeline.lock import LOCK_FILE, run_lock
from fusion.pipeline.manifest import MANIFEST, Manifest, package_versions
from fusion.pipeline.plan import Binding, Plan, PlannedStage, load_plan, plan_run, resolved_yaml
from fusion.pipeline.run import RESOLVED_CONFIG, FailureHook, RunResult, execute
from fusion.pipeline.stage import (
    STAGES,
    Stage,
    StageContext,
    StageResult,
    load_stage_types,
    register_stage,
)

__all__ = [
    "LOCK_FILE",
    "MANIFEST",
    "RESOLVED_CONFIG",
    "STAGES",
    "STAGE_RECORD",
    "Binding",
    "FailureHook",
    "HashCache",
    "Manifest",
    "Plan",
    "PlannedStage",
    "RunResult",
    "Stage",
    "StageContext",
    "StageRecord",
    "StageResult",
    "execute",
    "hash_path",
    "load_plan",
    "load_stage_types",
    "package_versions",
    "plan_run",
    "register_stage",
    "resolved_yaml",
    "run_lock",
]
