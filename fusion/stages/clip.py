"""The ``clip`` stage: crop a cloud (e.g. the LiDAR) and the reference (the registered photo
cloud) to the object, by a convex hull, the camera hull or the camera frustums."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, Literal

from pydantic import Field

from fusion.atomic import write_json_atomic
from fusion.clip import ClipInputs, build_region, clip_file, las_bounds, load_cameras
from fusion.clip.frames import load_transform
from fusion.clip.regions import CameraHullConfig, CameraPlaneConfig, ConvexHullConfig
from fusion.clip.run import check_overlap, read_whole
from fusion.config import ExecutorConfig, StageConfig
from fusion.errors import InputError
from fusion.io import write_cloud
from fusion.io.tools import whole_cloud_bytes
from fusion.memory import MemoryPlan, executor_for, plan_for
from fusion.parallel import make_executor
from fusion.pipeline import Stage, StageContext, StageResult, register_stage
from fusion.types import Cloud

ClipMethod = ConvexHullConfig | CameraHullConfig | CameraPlaneConfig


class ClipConfig(StageConfig):
    """Options of the clipping."""

    type: str = "clip"
    method: ClipMethod = Field(default_factory=ConvexHullConfig, discriminator="type")
    """The clipper, selected by its `type`: `convex_hull` (3D hull of the reference, its
    outliers removed, grown by `margin_m`), `camera_hull` (2D hull of the camera centres grown
    by `margin_m`, between `floor_z_m` and `ceiling_z_m`) or `camera_plane` (in front of the
    cameras and inside their image frames)."""
    map_reference: bool = False
    """The reference is in the photo (SfM) frame (e.g. the raw photo cloud): map it into the
    cloud's frame with the `registration` input (registration.json or a synthetic truth.json).
    False: the reference is already in the cloud's frame (e.g. `register.registered`)."""
    output_format: Literal["las", "laz", "ply"] | None = None
    """Format of the clipped cloud; unset: the input's (LAS/LAZ stay LAS/LAZ, others PLY)."""
    chunk_points: int = Field(default=2_000_000, gt=0)
    """Points per chunk when streaming LAS/LAZ."""


@register_stage
class ClipStage(Stage):
    """Keeps the points of the cloud and of the reference that lie in the object's region."""

    type_name = "clip"
    Config = ClipConfig
    inputs: ClassVar[dict[str, bool]] = {
        "cloud": True,
        "reference": False,
        "cameras": False,
        "registration": False,
    }
    outputs = ("clipped", "reference_clipped", "clip_report")
    optional_outputs = ("reference_clipped",)
    summary = "crop the cloud and the reference to the object (convex hull, camera hull/planes)"

    def memory_plan(
        self, config: StageConfig, inputs: Mapping[str, Path], executor: ExecutorConfig
    ) -> MemoryPlan:
        """Chunks of the cloud (~400 B a point: the decoded chunk, its mask, the kept copy) and
        the reference held whole (~100 B a point)."""
        assert isinstance(config, ClipConfig)
        ref = inputs.get("reference")
        return plan_for(
            self.type_name,
            executor,
            config.chunk_points,
            400,
            0 if ref is None else whole_cloud_bytes(Path(ref)),
        )

    def run(self, ctx: StageContext) -> StageResult:
        """Build the region, clip the cloud (and the reference, when given), write clip.json
        with kept/removed counts."""
        cfg = ctx.config
        assert isinstance(cfg, ClipConfig)
        cloud_path = ctx.inputs["cloud"]
        memory = self.memory_plan(cfg, ctx.inputs, ctx.executor)
        registration = ctx.inputs.get("registration")
        reference = _reference(cfg, ctx.inputs)
        cams = None
        if "cameras" in ctx.inputs:
            cams = load_cameras(ctx.inputs["cameras"], registration)
        inputs = ClipInputs(
            reference=None if reference is None else reference.xyz,
            cameras=cams.views if cams else None,
            reference_name=str(ctx.inputs.get("reference")) if reference is not None else None,
            cameras_name=str(ctx.inputs.get("cameras")) if cams else None,
        )
        region = build_region(cfg.method, inputs)
        suffix = cfg.output_format or _same_format(cloud_path)
        clipped = ctx.out_dir / f"clipped.{suffix}"
        with make_executor(executor_for(ctx.executor, memory)) as ex:
            counts = clip_file(
                cloud_path, clipped, region, executor=ex, chunk_points=memory.chunk_points
            )
        report: dict[str, Any] = {
            "method": cfg.method.model_dump(mode="json"),
            "region": region.describe(),
            "cloud": counts.to_dict(),
        }
        artefacts = {"clipped": clipped}
        metrics: dict[str, Any] = {
            "method": cfg.method.type,
            "cloud_kept": counts.kept,
            "cloud_removed": counts.removed,
        }
        if reference is not None:
            inliers = inputs.diagnostics.get("reference_inliers")
            # A convex hull is the (grown) hull of its reference's inliers, so they are inside
            # it by construction and the outliers are out: no need to test a million points.
            mask = region.contains(reference.xyz) if inliers is None else inliers
            artefacts["reference_clipped"] = ctx.out_dir / "reference_clipped.ply"
            write_cloud(artefacts["reference_clipped"], reference.select(mask))
            kept = int(mask.sum())
            report["reference"] = {
                "file": str(ctx.inputs["reference"]),
                "points": len(reference),
                "kept": kept,
                "removed": len(reference) - kept,
            }
            metrics.update(reference_kept=kept, reference_removed=len(reference) - kept)
        artefacts["clip_report"] = write_json_atomic(ctx.out_dir / "clip.json", report)
        metrics["memory"] = memory.to_dict()
        return StageResult(artefacts=artefacts, metrics=metrics)


def _reference(cfg: ClipConfig, inputs: Mapping[str, Path]) -> Cloud | None:
    """The reference cloud in the cloud's frame (mapped when `map_reference`), checked to
    overlap the cloud; None without a reference input."""
    ref_path = inputs.get("reference")
    if ref_path is None:
        return None
    reference = read_whole(ref_path)
    if cfg.map_reference:
        registration = inputs.get("registration")
        if registration is None:
            raise InputError(
                ref_path, "map_reference needs a registration input", expected="inputs.registration"
            )
        reference = reference.transformed(load_transform(registration))
    check_overlap(
        las_bounds(inputs["cloud"]),
        (reference.xyz.min(axis=0), reference.xyz.max(axis=0)),
        str(inputs["cloud"]),
        str(ref_path),
        slack=0.0,
    )
    return reference


def _same_format(path: Path) -> str:
    suffix = path.suffix.lower().lstrip(".")
    return suffix if suffix in ("las", "laz") else "ply"
