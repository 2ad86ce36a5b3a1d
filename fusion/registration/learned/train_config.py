"""Training configs of the learned models (pydantic StrictModels, no torch): unknown keys are
errors. ``configs/train_deepgmr.yaml`` and ``configs/train_rpmnet.yaml`` are instances."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationError

from fusion.config import StrictModel, apply_override, load_yaml, validation_to_config_error
from fusion.errors import ConfigError
from fusion.registration.learned.data import PairSpec
from fusion.registration.learned.hparams import DeepGmrHParams, RpmNetHParams


class _TrainConfig(StrictModel):
    seed: int = Field(default=0, ge=0)
    """Seed of the training pair stream (step k draws from `[seed, k]`)."""
    batch_size: int = Field(default=8, gt=0)
    """Pairs per optimisation step."""
    learning_rate: float = Field(default=1e-3, gt=0)
    """Adam learning rate at the start (cosine decay to 10 % over the budget)."""
    weight_decay: float = Field(default=0.0, ge=0)
    """Adam weight decay."""
    grad_clip: float = Field(default=1.0, gt=0)
    """Gradient norm clip."""
    max_steps: int = Field(default=100_000, gt=0)
    """Step limit (the time budget usually ends training first)."""
    time_budget_s: float = Field(default=840.0, gt=0)
    """Wall-clock budget of the whole training, validation included (resume adds to it)."""
    threads: int = Field(default=2, gt=0)
    """torch.set_num_threads."""
    val_pairs: int = Field(default=48, gt=0)
    """Held-out validation pairs (fixed seed `val_seed`, never drawn in training)."""
    val_seed: int = Field(default=10_000, ge=0)
    """Seed of the validation set."""
    val_every: int = Field(default=50, gt=0)
    """Validate, log a row and write `last.pt` every this many steps."""
    device: Literal["auto", "cpu", "cuda"] = "cpu"
    """Where training runs."""
    init_weights: str | None = None
    """Start from the weights of this checkpoint instead of a random network, e.g.
    `fusion/registration/learned/weights/rpmnet.pt` (or just `rpmnet.pt`) to fine-tune the
    committed model on your own clouds
    (`data.clouds`); its hyper-parameters replace `hparams`, except the ones that do not
    shape the network (`points`, `inference_points` and the iteration counts) where the
    config sets them, e.g. to go on training on denser clouds. Relative paths: the working
    directory, then the committed models' folder. Ignored when resuming (`last.pt` holds the
    weights)."""
    out_dir: str = "runs/train"
    """Output folder: `last.pt` (resumable), `best.pt` (best validation), `log.csv`,
    `curves.png`, `train_config.yaml`. The CLI's `--out` overrides it."""


class TrainDeepGmrConfig(_TrainConfig):
    """Training of the DeepGMR-style model (any rotation)."""

    model: Literal["deepgmr"] = "deepgmr"
    """`deepgmr`."""
    hparams: DeepGmrHParams = Field(default_factory=DeepGmrHParams)
    """Network shape."""
    data: PairSpec = Field(default_factory=PairSpec)
    """Pair generation (training and validation)."""


class TrainRpmNetConfig(_TrainConfig):
    """Training of the RPM-Net-style model (rotations up to `data.max_rotation_deg`)."""

    model: Literal["rpmnet"] = "rpmnet"
    """`rpmnet`."""
    hparams: RpmNetHParams = Field(default_factory=RpmNetHParams)
    """Network shape."""
    data: PairSpec = Field(default_factory=lambda: PairSpec(max_rotation_deg=45.0))
    """Pair generation (training and validation)."""


TrainConfig = TrainDeepGmrConfig | TrainRpmNetConfig
TRAIN_CONFIGS: dict[str, type[TrainDeepGmrConfig] | type[TrainRpmNetConfig]] = {
    "deepgmr": TrainDeepGmrConfig,
    "rpmnet": TrainRpmNetConfig,
}


def load_train_config(
    path: str | Path | None, model: str, overrides: Sequence[str] = ()
) -> TrainConfig:
    """The training config of ``model`` from a YAML file (``None``: the defaults), with
    ``key.path=value`` overrides applied (values parsed as YAML).

    Raises:
        ConfigError: unknown model, unknown keys, invalid values, or a file for another model.
    """
    if model not in TRAIN_CONFIGS:
        raise ConfigError(f"unknown model {model!r} (known: {', '.join(TRAIN_CONFIGS)})")
    cls = TRAIN_CONFIGS[model]
    data = load_yaml(path) if path is not None else {}
    for assignment in overrides:
        apply_override(data, assignment)
    if data.get("model", model) != model:
        raise ConfigError(
            f"the file trains {data.get('model')!r}, not {model!r}", file=path, key="model"
        )
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        raise validation_to_config_error(exc, cls, file=path) from None
