"""The training loop of the learned models (torch): pairs generated on the fly, a fixed
held-out validation set, resumable checkpoints, a CSV log and a PNG of the curves."""

from __future__ import annotations

import csv
import functools
import logging
import math
import time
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


def train(cfg: TrainConfig, out_dir: str | Path, *, resume: bool = False) -> dict[str, Any]:
    """Train ``cfg.model`` until ``max_steps`` or ``time_budget_s``; writes ``last.pt``,
    ``best.pt``, ``log.csv``, ``curves.png`` and ``train_config.yaml`` into ``out_dir``.

    Returns: a summary (steps, elapsed seconds, best validation figures, parameter count).

    Raises:
        InputError: ``resume`` with an unreadable or mismatched ``last.pt``.
    """
    from fusion.registration.learned.registrator import select_device

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.threads)
    device = select_device(cfg.device)
    torch.manual_seed(cfg.seed)
    resuming = resume and (out / "last.pt").is_file()
    if cfg.init_weights is not None:  # its shape, also when resuming (last.pt has it too)
        model, data = load_model(resolve_weights(cfg.init_weights, cfg.model), cfg.model)
        kept = {k: getattr(cfg.hparams, k) for k in cfg.hparams.model_fields_set & RUNTIME_HPARAMS}
        hp = type(cfg.hparams).model_validate({**data["hparams"], **kept})
        cfg = cfg.model_copy(update={"hparams": hp})
        assert isinstance(model, DeepGMR | RPMNet)
        model.hp = hp  # type: ignore[assignment]
        model.train()
        if not resuming:
            log.info("starting from the weights of %s (step %d)", cfg.init_weights, data["step"])
    else:
        model = build_model(cfg.hparams)
    model = model.to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate, weight_decay=cfg.weight_decay)
    step, elapsed0, best = 0, 0.0, math.inf
    cfg_dict = cfg.model_dump(mode="json")
    csv_path = out / "log.csv"
    if resuming:
        data = read_checkpoint(out / "last.pt", cfg.model)
        model.load_state_dict(data["state_dict"])
        opt.load_state_dict(data["optimizer"])
        step, elapsed0 = int(data["step"]), float(data["elapsed_s"])
        best = float(data.get("best_val_loss", math.inf))
        log.info("resumed %s at step %d (%.0f s)", cfg.model, step, elapsed0)
    else:
        with csv_path.open("w", newline="") as f:
            csv.writer(f).writerow(LOG_FIELDS)
    (out / "train_config.yaml").write_text(yaml.safe_dump(cfg_dict, sort_keys=False))
    val_rng = np.random.default_rng([cfg.val_seed, 1])
    val_pairs = held_out_pairs(cfg.val_pairs, cfg.data, cfg.val_seed)
    bs = cfg.batch_size
    val_batches = [
        _tensors(network_batch(val_pairs[i : i + bs], cfg.hparams.points, val_rng), device)
        for i in range(0, len(val_pairs), bs)
    ]
    # objects are shared among pairs only to spread the cost of their symmetry search
    pool = ObjectPool(cfg.data, cfg.seed) if cfg.data.symmetry_points else None
    t0 = time.perf_counter() - elapsed0
    losses: list[float] = []
    metrics: dict[str, float] = {}
    from tqdm.auto import tqdm

    bar = tqdm(
        total=cfg.max_steps,
        initial=step,
        desc=f"train {cfg.model}",
        unit="step",
        disable=not progress_enabled(),
        dynamic_ncols=True,
    )
    model.train()
    while step < cfg.max_steps and time.perf_counter() - t0 < cfg.time_budget_s:
        frac = max(step / cfg.max_steps, (time.perf_counter() - t0) / cfg.time_budget_s)
        lr = cfg.learning_rate * (0.1 + 0.45 * (1 + math.cos(math.pi * min(frac, 1.0))))
        for g in opt.param_groups:
            g["lr"] = lr
        rng = np.random.default_rng([cfg.seed, step])
        objects = functools.partial(pool.draw, step=step) if pool else None
        pairs = [make_pair(rng, cfg.data, objects) for _ in range(bs)]
        xs, xt, s_gt, R_gt, t_gt = _tensors(network_batch(pairs, cfg.hparams.points, rng), device)
        loss, *_ = _forward(model, cfg, xs, xt, (s_gt, R_gt, t_gt), train=True)
        opt.zero_grad()
        if torch.isfinite(loss):
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            losses.append(loss.item())
        step += 1
        bar.update(1)
        done = step >= cfg.max_steps or time.perf_counter() - t0 >= cfg.time_budget_s
        if step % cfg.val_every == 0 or done:
            metrics = evaluate(model, cfg, val_batches)
            elapsed = time.perf_counter() - t0
            row = {
                "step": step,
                "elapsed_s": round(elapsed, 1),
                "lr": lr,
                "train_loss": float(np.mean(losses)) if losses else float("nan"),
                **metrics,
            }
            losses = []
            with csv_path.open("a", newline="") as f:
                csv.writer(f).writerow([row[k] for k in LOG_FIELDS])
            bar.set_postfix(
                loss=f"{row['train_loss']:.4f}", val_rot=f"{metrics['val_rot_median_deg']:.1f}"
            )
            if metrics["val_loss"] < best:
                best = metrics["val_loss"]
                save_checkpoint(
                    out / "best.pt",
                    model,
                    cfg.hparams,
                    train_config=cfg_dict,
                    step=step,
                    metrics={**metrics, "elapsed_s": elapsed},
                )
            save_checkpoint(
                out / "last.pt",
                model,
                cfg.hparams,
                train_config=cfg_dict,
                step=step,
                metrics=metrics,
                extra={"optimizer": opt.state_dict(), "elapsed_s": elapsed, "best_val_loss": best},
            )
            plot_log(csv_path, out / "curves.png")
    bar.close()
    best_metrics = (
        read_checkpoint(out / "best.pt", cfg.model)["metrics"]
        if (out / "best.pt").is_file()
        else metrics
    )
    return {
        "model": cfg.model,
        "steps": step,
        "elapsed_s": time.perf_counter() - t0,
        "parameters": count_parameters(model),
        "best": best_metrics,
        "last": metrics,
    }
