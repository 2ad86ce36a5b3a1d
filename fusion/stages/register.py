"""The ``register`` stage: find T_lidar_photo (a similarity) mapping the photo cloud onto the
LiDAR, write registration.json, the registered cloud and a residual histogram.

With the optional ``cameras`` input (the SfM or dense stage's cameras.json) the cameras' image
axes give gravity in the photo frame (:mod:`fusion.sfm.gravity`): the photo cloud is levelled,
the `upright_fpfh` coarse step searches only yaw, scale and position over the whole scan, a
tilted result is refused, and the cameras are written in the LiDAR frame (``cameras.json``).
"""

from __future__ import annotations

from typing import ClassVar

from pydantic import Field

from fusion.config import StageConfig
from fusion.pipeline import Stage, StageContext, StageResult, register_stage
from fusion.registration.cameras import (
    camera_scale_range,
    read_views,
    with_camera_focus,
    with_camera_gravity,
    write_registered_cameras,
)
from fusion.registration.config import RegistrationConfig
from fusion.registration.outputs import write_outputs
from fusion.registration.reading import read_points
from fusion.registration.run import register_clouds


class RegisterConfig(StageConfig, RegistrationConfig):
    """Options of the registration (preprocess, hints, coarse, fine chain, checks)."""

    type: str = "register"
    """The stage type: `register`."""
    seed: int | None = Field(default=None, ge=0)
    """Seed of the random sampling (RANSAC, subsets); unset: the run's seed."""
    camera_gravity: bool = True
    """With the `cameras` input and no `hints.source_up`: take the photo frame's up direction
    from the cameras (photos are held upright)."""
    camera_height_m: tuple[float, float] | None = (0.4, 2.5)
    """With the `cameras` input and gravity from them: the cameras were this high above the
    floor (m; a phone or camera held by hand, crouching to overhead, or on a tripod), which
    bounds the scale search; set it for drone or pole photos, null: the scale range comes from
    the clouds' extents alone."""
    max_camera_roll_deg: float = Field(default=15.0, gt=0)
    """Camera gravity is not used (a warning says so) when the cameras' x axes scatter about
    the horizontal by more than this RMS angle (the photos were not held upright)."""
    camera_focus: float | None = Field(default=0.4, gt=0)
    """With the `cameras` input and no `hints.source_focus`: the photographed object is the
    point the cameras' optical axes converge on, within this share of their median distance
    to it (`hints.source_focus`); null: no focus."""


@register_stage
class RegisterStage(Stage):
    """Registers the photogrammetry cloud (source) onto the LiDAR (target), scale included."""

    type_name = "register"
    Config = RegisterConfig
    inputs: ClassVar[dict[str, bool]] = {"photo_cloud": True, "lidar": True, "cameras": False}
    outputs = ("registration", "registered", "residuals", "cameras")
    optional_outputs = ("cameras",)
    summary = "register the photo cloud onto the LiDAR: scale search, coarse, fine, checks"

    def run(self, ctx: StageContext) -> StageResult:
        """Read both clouds (LAS streamed and subsampled), register, check, write outputs."""

        cfg = ctx.config
        assert isinstance(cfg, RegisterConfig)
        seed = ctx.seed if cfg.seed is None else cfg.seed
        src_path, tgt_path = ctx.inputs["photo_cloud"], ctx.inputs["lidar"]
        limit = cfg.preprocess.max_read_points
        source = read_points(src_path, max_points=limit, seed=seed)
        target = read_points(tgt_path, max_points=limit, seed=seed)
        cameras = ctx.inputs.get("cameras")
        views = None if cameras is None else read_views(cameras)
        reg_cfg = camera_scale_range(
            with_camera_gravity(cfg, views, cameras), views, source.xyz, cameras
        )
        reg_cfg = with_camera_focus(reg_cfg, views, cameras)
        outcome = register_clouds(
            source.xyz,
            target.xyz,
            reg_cfg,
            seed=seed,
            source_name=str(src_path),
            target_name=str(tgt_path),
        )
        paths = write_outputs(
            outcome, source, ctx.out_dir, source=str(src_path), target=str(tgt_path)
        )
        if views is not None and cameras is not None:
            paths["cameras"] = write_registered_cameras(
                cameras, views, outcome.result.T_target_source, ctx.out_dir / "cameras.json"
            )
        res = outcome.result
        return StageResult(
            artefacts=paths,
            transforms={"T_lidar_photo": res.T_target_source},
            metrics={
                "fitness": res.fitness,
                "inlier_rmse": res.inlier_rmse,
                "scale": res.T_target_source.scale,
                "runtime_s": res.runtime_s,
                "steps": {s["step"]: s["time_s"] for s in outcome.steps},
            },
        )
