"""Config models of the learned registrators and their registration (imports no torch).

``deepgmr`` and ``rpmnet`` are registered here with factories that import torch only when a
registrator is built: validating a config needs no torch, building one without it raises
:class:`~fusion.errors.MissingDependency` naming the ``learned`` extra.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, SerializeAsAny, field_validator

from fusion.registration.base import (
    Registrator,
    RegistratorConfig,
    register_registrator,
    validate_sections,
)


def _refine_validator(value: Any, handler: Any) -> Any:
    return validate_sections(value, handler, many=False)


class _LearnedConfig(RegistratorConfig):
    weights: str | None = None
    """Checkpoint (a file from `scripts/train_learned.py`); null: the committed model
    `<type>.pt` shipped in the package (`fusion/registration/learned/weights/`). Relative
    paths: the working directory, then that folder."""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """Where the network runs; `auto`: CUDA when available, else the CPU."""
    points: int | None = Field(default=None, gt=16)
    """Points per cloud the network sees (random subset); null: the model's inference default
    (its `inference_points`, else its training count)."""
    sampling: Literal["random", "even", "even_principal"] | None = None
    """How those points are picked: `random`, a random subset; `even`, spatially even (one
    point per cell of a grid along the input axes, then a random subset: for fine steps);
    `even_principal`, the same grid along each cloud's principal axes (unchanged by a turn:
    for global steps); null: the model's default (its `inference_sampling`)."""
    refine: SerializeAsAny[RegistratorConfig] | None = None
    """A classical step run after the network from its result, e.g. `{type:
    icp_point_to_point, with_scale: true}`; null: none (in a registration the fine chain
    refines anyway)."""
    resolution: float | None = Field(default=None, gt=0)
    """Resolution (target units) handed to `refine` and used for the reported fitness; null:
    1.5 × the target's median point spacing (coarse steps get no resolution from the caller)."""
    inlier_distance: float = Field(default=2.0, gt=0)
    """Distance of the reported fitness and RMSE, in resolutions."""

    _v_refine = field_validator("refine", mode="wrap")(
        classmethod(lambda cls, v, h: _refine_validator(v, h))
    )


class DeepGmrConfig(_LearnedConfig):
    """DeepGMR-style: rotation-invariant point features → soft assignment to J Gaussian
    components → closed-form mixtures of both clouds → weighted Procrustes (with scale) →
    by default, the maximum-likelihood pose of the source under the target's mixture."""

    type: Literal["deepgmr"] = "deepgmr"
    """`deepgmr`."""
    solve: Literal["ml", "closed_form"] = "ml"
    """How the transform follows from the network's mixtures. `ml` (default): from the
    closed form, the pose that makes the source's points most likely under the target's
    mixture (refined on the target's points first; expectation-maximisation, anisotropic
    covariances, scale included; `fusion.registration.learned.mixture`). `closed_form`: the
    paper's weighted Procrustes of the two mixtures' means alone (coarser: on the
    benchmark's partial, noisy pairs a median of about 30° against about 1°)."""
    ml_points: int = Field(default=1024, gt=16)
    """Points per cloud of the `ml` solve (random subsets)."""
    mixture_iterations: int = Field(default=20, ge=0)
    """Expectation-maximisation iterations of the target's mixture on its points (`ml`)."""
    ml_iterations: int = Field(default=60, gt=0)
    """Most expectation-maximisation iterations of the pose (`ml`; 20 of them annealed)."""
    network_scale: bool = False
    """Start from the residual scale of the mixtures' weighted Procrustes too; false
    (default): from the ratio of the two clouds' robust radii (the normalisation) alone
    (with the committed model both give the same scale within 0.1 %; partial overlap biases
    both, which is why `ml` estimates the scale again)."""


class RpmNetConfig(_LearnedConfig):
    """RPM-Net-style: hybrid xyz + PPF features, annealed Sinkhorn soft correspondences with
    learned β, α, weighted SVD (with scale), iterated."""

    type: Literal["rpmnet"] = "rpmnet"
    """`rpmnet`."""
    iterations: int | None = Field(default=None, gt=0)
    """Correspondence / SVD iterations; null: the model's inference default."""


def _build(cfg: _LearnedConfig) -> Registrator:
    from fusion.optional import optional_import

    optional_import("torch", "learned", f"the {cfg.type} registrator")
    from fusion.registration.learned.registrator import LearnedRegistrator

    return LearnedRegistrator(cfg)


register_registrator(
    "deepgmr",
    DeepGmrConfig,
    _build,
    "coarse (any rotation): DeepGMR-style learned GMM, maximum-likelihood pose (torch)",
)
register_registrator(
    "rpmnet", RpmNetConfig, _build, "coarse/fine: RPM-Net-style learned soft matching (torch)"
)
