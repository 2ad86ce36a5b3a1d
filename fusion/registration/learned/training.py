"""The training loop of the learned models (torch): pairs generated on the fly, a fixed
held-out validation set, resumable checkpoints, a CSV log and a PNG of the curves."""

from __future__ import annotations

import csv
import functools
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from fusion.progress import progress_enabled
from fusion.registration.learned.checkpoint import load_model, read_checkpoint, save_checkpoint
from fusion.registration.learned.common import resolve_weights
from fusion.registration.learned.data import (
    ObjectPool,
    held_out_pairs,
    make_pair,
    network_batch,
)
from fusion.registration.learned.hparams import RpmNetHParams
from fusion.registration.learned.models import DeepGMR, RPMNet, build_model, count_parameters
from fusion.registration.learned.train_config import TrainConfig

log = logging.getLogger(__name__)

LOG_FIELDS = [
    "step",
    "elapsed_s",
    "lr",
    "train_loss",
    "val_loss",
    "val_rot_median_deg",
    "val_rot_lt5_share",
    "val_trans_median",
    "val_scale_median",
]
"""Columns of ``log.csv`` (translation error in normalised units: share of the unit radius)."""


RUNTIME_HPARAMS = {
    "points",
    "inference_points",
    "inference_sampling",
    "iterations",
    "train_iterations",
    "sinkhorn_iterations",
}
"""Hyper-parameters that do not shape the weights: a fine-tuning config may change them."""


def _tensors(batch: tuple[np.ndarray, ...], device: torch.device) -> list[torch.Tensor]:
    return [torch.as_tensor(a, device=device) for a in batch]


def _forward(
    model: torch.nn.Module,
    cfg: TrainConfig,
    xs: torch.Tensor,
    xt: torch.Tensor,
    T_gt: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    *,
    train: bool,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Loss and the final estimate (s, R, t) of one batch."""
    if isinstance(model, RPMNet) and isinstance(cfg.hparams, RpmNetHParams):
        n_it = cfg.hparams.train_iterations if train else cfg.hparams.iterations
        outs = model(xs, xt, n_it)
        loss = model.loss(outs, xs, T_gt)
        o = outs[-1]
        return loss, o["s"], o["R"], o["t"]
    assert isinstance(model, DeepGMR)
    out = model(xs, xt)
    return model.loss(out, xs, xt, T_gt), out["s"], out["R"], out["t"]


def evaluate(
    model: torch.nn.Module, cfg: TrainConfig, batches: list[list[torch.Tensor]]
) -> dict[str, float]:
    """Validation figures over the held-out batches: mean loss, median rotation error (deg),
    share under 5°, median translation error (normalised units), median scale error; each
    against the pair's equivalent truth nearest in rotation (its object's symmetries)."""
    model.eval()
    losses, rot, trans, scale = [], [], [], []
    with torch.no_grad():
        for xs, xt, s_gt, R_gt, t_gt in batches:
            loss, s, R, t = _forward(model, cfg, xs, xt, (s_gt, R_gt, t_gt), train=False)
            losses.append(loss.item())
            c = ((R[:, None].transpose(2, 3) @ R_gt).diagonal(dim1=2, dim2=3).sum(-1) - 1) / 2
            angle = torch.rad2deg(torch.arccos(c.clamp(-1, 1)))  # (B, K)
            k = angle.argmin(dim=1, keepdim=True)
            rot += angle.gather(1, k)[:, 0].tolist()
            t_k = t_gt.gather(1, k[..., None].expand(-1, -1, 3))[:, 0]
            trans += (t - t_k).norm(dim=-1).tolist()
            scale += (s / s_gt.gather(1, k)[:, 0] - 1).abs().tolist()
    model.train()
    return {
        "val_loss": float(np.mean(losses)),
        "val_rot_median_deg": float(np.median(rot)),
        "val_rot_lt5_share": float(np.mean(np.asarray(rot) < 5.0)),
        "val_trans_median": float(np.median(trans)),
        "val_scale_median": float(np.median(scale)),
    }


def plot_log(csv_path: Path, png_path: Path) -> None:
    """Loss and validation rotation error against the step, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(csv_path.open()))
    if not rows:
        return
    step = [int(r["step"]) for r in rows]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.plot(step, [float(r["train_loss"]) for r in rows], label="train")
    a.plot(step, [float(r["val_loss"]) for r in rows], label="validation")
    a.set_xlabel("step")
    a.set_ylabel("loss")
    a.set_yscale("log")
    a.legend()
    b.plot(step, [float(r["val_rot_median_deg"]) for r in rows], label="median rotation error")
    b.set_xlabel("step")
    b.set_ylabel("deg")
    b.set_yscale("log")
    b.legend()
    fig.tight_layout()
    tmp = png_path.with_name(png_path.name + ".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(png_path)


@dataclass
class _Run:
    """The state of a training run that the loop advances and the checkpoints save."""

    out: Path
    cfg: TrainConfig
    model: DeepGMR | RPMNet
    opt: torch.optim.Optimizer
    device: torch.device
    step: int = 0
    t0: float = 0.0
    best: float = math.inf
    losses: list[float] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)

    @property
    def elapsed_s(self) -> float:
        return time.perf_counter() - self.t0

    @property
    def done(self) -> bool:
        return self.step >= self.cfg.max_steps or self.elapsed_s >= self.cfg.time_budget_s


def _initial_model(cfg: TrainConfig, resuming: bool) -> tuple[DeepGMR | RPMNet, TrainConfig]:
    """A fresh network from ``cfg.hparams``, or the ``init_weights`` checkpoint's network with
    its hyper-parameters (and the config's runtime ones); the config is updated to match."""
    if cfg.init_weights is None:
        model = build_model(cfg.hparams)
        assert isinstance(model, DeepGMR | RPMNet)
        return model, cfg
    model, data = load_model(resolve_weights(cfg.init_weights, cfg.model), cfg.model)
    kept = {k: getattr(cfg.hparams, k) for k in cfg.hparams.model_fields_set & RUNTIME_HPARAMS}
    hp = type(cfg.hparams).model_validate({**data["hparams"], **kept})
    cfg = cfg.model_copy(update={"hparams": hp})
    assert isinstance(model, DeepGMR | RPMNet)
    model.hp = hp  # type: ignore[assignment]
    model.train()
    if not resuming:
        log.info("starting from the weights of %s (step %d)", cfg.init_weights, data["step"])
    return model, cfg


def _start(cfg: TrainConfig, out: Path, resume: bool) -> _Run:
    """Build the network and optimiser, restoring ``last.pt`` when resuming (else starting a
    new ``log.csv``), and write ``train_config.yaml``."""
    from fusion.registration.learned.registrator import select_device

    torch.set_num_threads(cfg.threads)
    device = select_device(cfg.device)
    torch.manual_seed(cfg.seed)
    resuming = resume and (out / "last.pt").is_file()
    # init_weights gives the network's shape, also when resuming (last.pt has it too)
    model, cfg = _initial_model(cfg, resuming)
    model = model.to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate, weight_decay=cfg.weight_decay)
    run = _Run(out, cfg, model, opt, device)
    elapsed0 = 0.0
    if resuming:
        data = read_checkpoint(out / "last.pt", cfg.model)
        model.load_state_dict(data["state_dict"])
        opt.load_state_dict(data["optimizer"])
        run.step, elapsed0 = int(data["step"]), float(data["elapsed_s"])
        run.best = float(data.get("best_val_loss", math.inf))
        log.info("resumed %s at step %d (%.0f s)", cfg.model, run.step, elapsed0)
    else:
        with (out / "log.csv").open("w", newline="") as f:
            csv.writer(f).writerow(LOG_FIELDS)
    (out / "train_config.yaml").write_text(
        yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)
    )
    run.t0 = time.perf_counter() - elapsed0
    return run


def _validation_batches(run: _Run) -> list[list[torch.Tensor]]:
    """The fixed held-out pairs (``val_seed``), as network batches on the run's device."""
    cfg = run.cfg
    val_rng = np.random.default_rng([cfg.val_seed, 1])
    val_pairs = held_out_pairs(cfg.val_pairs, cfg.data, cfg.val_seed)
    bs = cfg.batch_size
    return [
        _tensors(network_batch(val_pairs[i : i + bs], cfg.hparams.points, val_rng), run.device)
        for i in range(0, len(val_pairs), bs)
    ]


def _train_step(run: _Run, pool: ObjectPool | None) -> float:
    """One optimiser step on a batch of fresh pairs (cosine-decayed learning rate, clipped
    gradients; a non-finite loss is skipped). Returns the learning rate used."""
    cfg = run.cfg
    frac = max(run.step / cfg.max_steps, run.elapsed_s / cfg.time_budget_s)
    lr = cfg.learning_rate * (0.1 + 0.45 * (1 + math.cos(math.pi * min(frac, 1.0))))
    for g in run.opt.param_groups:
        g["lr"] = lr
    rng = np.random.default_rng([cfg.seed, run.step])
    objects = functools.partial(pool.draw, step=run.step) if pool else None
    pairs = [make_pair(rng, cfg.data, objects) for _ in range(cfg.batch_size)]
    xs, xt, s_gt, R_gt, t_gt = _tensors(network_batch(pairs, cfg.hparams.points, rng), run.device)
    loss, *_ = _forward(run.model, cfg, xs, xt, (s_gt, R_gt, t_gt), train=True)
    run.opt.zero_grad()
    if torch.isfinite(loss):
        loss.backward()
        torch.nn.utils.clip_grad_norm_(run.model.parameters(), cfg.grad_clip)
        run.opt.step()
        run.losses.append(loss.item())
    run.step += 1
    return lr


def _validate_and_save(run: _Run, val_batches: list[list[torch.Tensor]], lr: float) -> float:
    """Score the held-out set, append a row to ``log.csv``, save ``best.pt`` when the
    validation loss improved and ``last.pt`` always, and redraw ``curves.png``. Returns the
    mean training loss since the previous validation."""
    cfg, out = run.cfg, run.out
    cfg_dict = cfg.model_dump(mode="json")
    run.metrics = metrics = evaluate(run.model, cfg, val_batches)
    elapsed = run.elapsed_s
    row = {
        "step": run.step,
        "elapsed_s": round(elapsed, 1),
        "lr": lr,
        "train_loss": float(np.mean(run.losses)) if run.losses else float("nan"),
        **metrics,
    }
    run.losses = []
    with (out / "log.csv").open("a", newline="") as f:
        csv.writer(f).writerow([row[k] for k in LOG_FIELDS])
    saved: dict[str, Any] = {"train_config": cfg_dict, "step": run.step}
    if metrics["val_loss"] < run.best:
        run.best = metrics["val_loss"]
        metrics_at_best = {**metrics, "elapsed_s": elapsed}
        save_checkpoint(out / "best.pt", run.model, cfg.hparams, **saved, metrics=metrics_at_best)
    extra = {"optimizer": run.opt.state_dict(), "elapsed_s": elapsed, "best_val_loss": run.best}
    save_checkpoint(out / "last.pt", run.model, cfg.hparams, **saved, metrics=metrics, extra=extra)
    plot_log(out / "log.csv", out / "curves.png")
    return float(row["train_loss"])


def train(cfg: TrainConfig, out_dir: str | Path, *, resume: bool = False) -> dict[str, Any]:
    """Train ``cfg.model`` until ``max_steps`` or ``time_budget_s``; writes ``last.pt``,
    ``best.pt``, ``log.csv``, ``curves.png`` and ``train_config.yaml`` into ``out_dir``.

    Returns: a summary (steps, elapsed seconds, best validation figures, parameter count).

    Raises:
        InputError: ``resume`` with an unreadable or mismatched ``last.pt``.
    """
    from tqdm.auto import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run = _start(cfg, out, resume)
    cfg = run.cfg
    val_batches = _validation_batches(run)
    # objects are shared among pairs only to spread the cost of their symmetry search
    pool = ObjectPool(cfg.data, cfg.seed) if cfg.data.symmetry_points else None
    bar = tqdm(
        total=cfg.max_steps,
        initial=run.step,
        desc=f"train {cfg.model}",
        unit="step",
        disable=not progress_enabled(),
        dynamic_ncols=True,
    )
    run.model.train()
    while not run.done:
        lr = _train_step(run, pool)
        bar.update(1)
        if run.step % cfg.val_every == 0 or run.done:
            train_loss = _validate_and_save(run, val_batches, lr)
            val_rot = run.metrics["val_rot_median_deg"]
            bar.set_postfix(loss=f"{train_loss:.4f}", val_rot=f"{val_rot:.1f}")
    bar.close()
    best = out / "best.pt"
    best_metrics = read_checkpoint(best, cfg.model)["metrics"] if best.is_file() else run.metrics
    return {
        "model": cfg.model,
        "steps": run.step,
        "elapsed_s": run.elapsed_s,
        "parameters": count_parameters(run.model),
        "best": best_metrics,
        "last": run.metrics,
    }
