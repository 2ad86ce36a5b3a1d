"""Training for a few steps on tiny data: checkpoints, log, curve, resume; the config model."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from fusion.errors import ConfigError

pytest.importorskip("torch")

from fusion.registration.learned.train_config import load_train_config

REPO = Path(__file__).resolve().parents[2]
TINY = [
    "batch_size=2",
    "val_pairs=2",
    "val_every=2",
    "max_steps=4",
    "data.sample_points=[300, 400]",
    "hparams.width=8",
    "hparams.points=48",
]


@pytest.mark.slow
@pytest.mark.parametrize("model", ["deepgmr", "rpmnet"])
def test_a_few_steps_write_checkpoints_and_resume(model: str, tmp_path: Path) -> None:
    import torch

    from fusion.registration.learned.checkpoint import load_model
    from fusion.registration.learned.training import train

    extra = ["hparams.components=4"] if model == "deepgmr" else ["hparams.iterations=2"]
    cfg = load_train_config(None, model, [*TINY, *extra])
    summary = train(cfg, tmp_path)
    assert summary["steps"] == 4
    for name in ("last.pt", "best.pt", "log.csv", "curves.png", "train_config.yaml"):
        assert (tmp_path / name).is_file(), name
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert [int(r["step"]) for r in rows] == [2, 4]
    _, data = load_model(tmp_path / "best.pt", model)
    assert data["train_config"]["model"] == model and "optimizer" not in data
    last = torch.load(tmp_path / "last.pt", weights_only=True)
    assert last["step"] == 4 and "optimizer" in last
    more = cfg.model_copy(update={"max_steps": 6})
    assert train(more, tmp_path, resume=True)["steps"] == 6
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert [int(r["step"]) for r in rows] == [2, 4, 6]


def test_unknown_key_is_a_config_error(tmp_path: Path) -> None:
    path = tmp_path / "t.yaml"
    path.write_text("model: rpmnet\nbatch_sise: 4\n")
    with pytest.raises(ConfigError, match="batch_sise"):
        load_train_config(path, "rpmnet")
    path.write_text("model: rpmnet\n")
    with pytest.raises(ConfigError, match="trains 'rpmnet'"):
        load_train_config(path, "deepgmr")


def test_committed_training_configs_validate() -> None:
    for model in ("deepgmr", "rpmnet"):
        cfg = load_train_config(REPO / "configs" / f"train_{model}.yaml", model)
        assert cfg.threads == 2 and cfg.time_budget_s <= 900


@pytest.mark.slow
def test_script_trains_and_resumes(tmp_path: Path) -> None:
    sets = [a for s in [*TINY, "hparams.components=4"] for a in ("--set", s)]
    cmd = [
        sys.executable,
        str(REPO / "scripts" / "train_learned.py"),
        "--model",
        "deepgmr",
        "--config",
        str(REPO / "configs" / "train_deepgmr.yaml"),
        "--out",
        str(tmp_path),
        "-q",
        *sets,
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert '"steps": 4' in proc.stdout
    proc = subprocess.run(
        [*cmd, "--resume", "--set", "max_steps=6"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert '"steps": 6' in proc.stdout
