"""The ``synth`` stage: generate a synthetic scene with known truth into the run directory."""

from __future__ import annotations

from typing import ClassVar

from pydantic import Field

from fusion.config import StageConfig
from fusion.pipeline import Stage, StageContext, StageResult, register_stage
from fusion.synth import SceneSpec, generate_scene
from fusion.types import Sim3


class SynthConfig(StageConfig):
    """Options of the synthetic scene generator."""

    type: str = "synth"
    scene: SceneSpec = Field(default_factory=SceneSpec)
    """The scene spec (building, objects, LiDAR, photos, photo cloud); `fusion stages synth`
    and `fusion config show --docs` list its fields. Its `seed` defaults to the run's seed."""


@register_stage
class SynthStage(Stage):
    """Writes a LiDAR scan, photos, a photogrammetry-style cloud and truth.json."""

    type_name = "synth"
    Config = SynthConfig
    inputs: ClassVar[dict[str, bool]] = {}
    outputs = ("lidar", "photos", "video", "photo_cloud", "truth", "mesh", "target_mesh")
    summary = "generate a synthetic scene with known truth (LiDAR, photos, photo cloud)"

    def run(self, ctx: StageContext) -> StageResult:
        """Generate the scene; the run's seed is used unless the scene sets its own."""
        cfg = ctx.config
        assert isinstance(cfg, SynthConfig)
        spec = cfg.scene
        if "seed" not in spec.model_fields_set:
            spec = spec.model_copy(update={"seed": ctx.seed})
        out = generate_scene(spec, ctx.out_dir, progress=ctx.progress)
        truth = out.truth
        return StageResult(
            artefacts={
                "lidar": out.lidar,
                "photos": out.photos_dir,
                "video": out.video,
                "photo_cloud": out.photo_cloud,
                "truth": out.truth_path,
                "mesh": out.mesh,
                "target_mesh": out.target_mesh,
            },
            transforms={"T_lidar_photo": Sim3.from_dict(truth["T_lidar_photo"])},
            metrics={
                "lidar_points": truth.get("lidar", {}).get("points"),
                "photos": len(out.images),
                "building_yaw_deg": truth.get("building_yaw_deg"),
                "timings_s": out.timings_s,
            },
        )
