"""The ``metrics`` stage: accuracy figures of a cloud, against a reference and the truth."""

from __future__ import annotations

from typing import ClassVar

from pydantic import Field

from fusion.atomic import write_json_atomic
from fusion.config import StageConfig
from fusion.metrics.evaluate import MetricsOptions, evaluate, summary
from fusion.pipeline import Stage, StageContext, StageResult, register_stage


class MetricsConfig(StageConfig):
    """Options of the quality metrics."""

    type: str = "metrics"
    k: int = Field(default=50, gt=0)
    """Neighbours of the kNN distance statistics."""
    feature_k: int = Field(default=20, ge=3)
    """Neighbours of the covariance (eigenvalue) features."""
    max_points: int = Field(default=500_000, ge=0)
    """Evaluate a uniform random subset of at most this many points; 0 = every point (for LAS
    files the kNN statistics then run by tiles in bounded memory, the other figures on a
    500,000-point subsample). LAS files are streamed, so memory stays bounded."""
    tau_m: float | None = Field(default=None, gt=0)
    """Threshold of precision / recall / F-score, in the clouds' units; unset: 5 × the
    reference's median nearest-neighbour spacing."""
    object_sizes: bool = True
    """With a truth file: measure each object and compare it with the true sizes. The object
    is looked for within `object_margin_m` of its true box, segmented from the floor it stands
    on, and each side located from the points alone (a face's median, or an unseen side's
    outermost points); an `object_id` attribute is not used."""
    object_margin_m: float = Field(default=0.3, gt=0)
    """How far around an object's true box its points are looked for (m)."""

    def options(self, seed: int, workers: int) -> MetricsOptions:
        """The options of :func:`~fusion.metrics.evaluate.evaluate` this config asks for."""
        return MetricsOptions(
            k=self.k,
            feature_k=self.feature_k,
            max_points=self.max_points,
            tau_m=self.tau_m,
            object_sizes=self.object_sizes,
            object_margin_m=self.object_margin_m,
            seed=seed,
            workers=workers,
        )


@register_stage
class MetricsStage(Stage):
    """kNN statistics, eigenvalue features, cloud-to-cloud scores and object sizes."""

    type_name = "metrics"
    Config = MetricsConfig
    inputs: ClassVar[dict[str, bool]] = {
        "cloud": True,
        "reference": False,
        "truth": False,
        "registration": False,
        "alignment": False,
        "cameras": False,
    }
    outputs = ("metrics",)
    summary = "quality metrics of a cloud (kNN, covariance features, C2C, P/R/F, sizes)"

    def run(self, ctx: StageContext) -> StageResult:
        """Compute every metric the inputs allow and write metrics.json."""
        cfg = ctx.config
        assert isinstance(cfg, MetricsConfig)
        result = evaluate(
            ctx.inputs["cloud"],
            cfg.options(ctx.seed, ctx.executor.workers),
            reference=ctx.inputs.get("reference"),
            truth=ctx.inputs.get("truth"),
            registration=ctx.inputs.get("registration"),
            alignment=ctx.inputs.get("alignment"),
            cameras=ctx.inputs.get("cameras"),
        )
        out = write_json_atomic(ctx.out_dir / "metrics.json", result)
        return StageResult(artefacts={"metrics": out}, metrics=summary(result))
