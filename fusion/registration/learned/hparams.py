"""Hyper-parameters of the learned models (pydantic, no torch): stored in every checkpoint and
validated when one is loaded, so a checkpoint of another model or shape is refused clearly."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from fusion.config import StrictModel


class _SampledHParams(StrictModel):
    """The fields both models share: how many points a cloud is trained and run on, and how
    the registrator picks them (one declaration, so the two models cannot drift apart)."""

    points: int = Field(default=512, gt=16)
    """Points per cloud the network is trained on (and, by default, run on)."""
    inference_points: int | None = Field(default=None, gt=16)
    """Points per cloud it runs on by default (the registrator's `points`); null: `points`.
    Denser clouds than in training give finer matches (set when the checkpoint is made)."""
    inference_sampling: Literal["random", "even", "even_principal"] = "random"
    """How the registrator picks those points by default (its `sampling`): a random subset,
    or spatially even (:func:`fusion.registration.learned.common.pick_points`)."""


class DeepGmrHParams(_SampledHParams):
    """Shape of the DeepGMR-style network."""

    model: Literal["deepgmr"] = "deepgmr"
    """`deepgmr`."""
    components: int = Field(default=16, gt=1)
    """Gaussian components J each cloud's points are softly assigned to."""
    neighbours: int = Field(default=16, gt=2)
    """k of the k-nearest-neighbour rotation-invariant features."""
    width: int = Field(default=64, gt=3)
    """Channel width of the point MLPs."""


class RpmNetHParams(_SampledHParams):
    """Shape of the RPM-Net-style network."""

    model: Literal["rpmnet"] = "rpmnet"
    """`rpmnet`."""
    neighbours: int = Field(default=16, gt=2)
    """k of the neighbourhoods (normals and PPF-style features)."""
    width: int = Field(default=64, gt=3)
    """Feature width."""
    dilation: int = Field(default=1, gt=0)
    """Neighbourhoods of every d-th of the k·d nearest points: d times the reach for the
    same cost (1: the k nearest)."""
    train_iterations: int = Field(default=2, gt=0)
    """Correspondence / SVD iterations in training."""
    iterations: int = Field(default=5, gt=0)
    """Iterations at inference (the registrator's default)."""
    sinkhorn_iterations: int = Field(default=5, gt=0)
    """Row / column normalisations of the annealed Sinkhorn step."""


HParams = DeepGmrHParams | RpmNetHParams
HPARAMS: dict[str, type[DeepGmrHParams] | type[RpmNetHParams]] = {
    "deepgmr": DeepGmrHParams,
    "rpmnet": RpmNetHParams,
}
"""Hyper-parameter model of each model name."""
