"""Checkpoint files of the learned models: a plain dict of tensors and primitives, written with
``torch.save`` and read with ``torch.load(..., weights_only=True)`` (no pickled code).

Layout (``format: fusion.learned/1``): ``model`` (name), ``hparams`` (the model's
hyper-parameters, see :mod:`.hparams`), ``state_dict``, ``train_config`` (the training config
as a dict), ``step``, ``metrics`` (validation figures), and, in training checkpoints only,
``optimizer`` and ``rng`` state for ``--resume``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from pydantic import ValidationError
from torch import nn

from fusion.errors import InputError
from fusion.registration.learned.hparams import HPARAMS, DeepGmrHParams, RpmNetHParams

FORMAT = "fusion.learned/1"
"""The checkpoint format tag."""


def save_checkpoint(
    path: str | Path,
    model: nn.Module,
    hp: DeepGmrHParams | RpmNetHParams,
    *,
    train_config: dict[str, Any],
    step: int,
    metrics: dict[str, float],
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write a checkpoint atomically (temporary name, then rename); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data: dict[str, Any] = {
        "format": FORMAT,
        "model": hp.model,
        "hparams": hp.model_dump(),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "train_config": train_config,
        "step": step,
        "metrics": metrics,
        **(extra or {}),
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(data, tmp)
    os.replace(tmp, path)
    return path


def read_checkpoint(path: str | Path, expected_model: str) -> dict[str, Any]:
    """The checkpoint dict of ``path``, checked to be a ``expected_model`` checkpoint.

    Raises:
        InputError: missing, unreadable or corrupt file, another format or model, invalid
            hyper-parameters (each names the file and what was expected).
    """
    path = Path(path)
    expected = f"a {expected_model} checkpoint saved by scripts/train_learned.py"
    if not path.is_file():
        raise InputError(path, "checkpoint not found", expected=expected)
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt files
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(path, f"not a readable checkpoint ({msg})", expected=expected) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(
            path,
            "not a fusion learned-model checkpoint",
            field="format",
            expected=f"{FORMAT!r} ({expected})",
        )
    if data.get("model") != expected_model:
        raise InputError(
            path, f"checkpoint of model {data.get('model')!r}", field="model", expected=expected
        )
    return data


def load_model(path: str | Path, expected_model: str) -> tuple[nn.Module, dict[str, Any]]:
    """The network stored in ``path`` (on the CPU, eval mode) and the checkpoint dict.

    Raises:
        InputError: see :func:`read_checkpoint`; also hyper-parameters that are not those of
            ``expected_model`` or weights whose names / shapes do not match them.
    """
    from fusion.registration.learned.models import build_model

    data = read_checkpoint(path, expected_model)
    try:
        hp = HPARAMS[expected_model].model_validate(data.get("hparams"))
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(x) for x in first["loc"])
        raise InputError(
            path,
            f"invalid hyper-parameters ({where}: {first['msg']})",
            field="hparams",
            expected=f"{expected_model} hyper-parameters",
        ) from None
    model = build_model(hp)
    state = data.get("state_dict")
    if not isinstance(state, dict):
        raise InputError(path, "no state_dict", field="state_dict", expected="model weights")
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        detail = "; ".join(lines[1:3]) if len(lines) > 1 else lines[0] if lines else ""
        raise InputError(
            path,
            f"weights do not match the hyper-parameters ({detail})",
            field="state_dict",
            expected=f"weights of a {expected_model} with {hp.model_dump()}",
        ) from None
    model.eval()
    return model, data
