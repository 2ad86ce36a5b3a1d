"""The learned registrator (torch): normalise → network → fold back → optional classical
refinement. Imported only when a ``deepgmr`` or ``rpmnet`` registrator is built."""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import torch

from fusion.errors import ConfigError
from fusion.registration.base import build_registrator
from fusion.registration.learned.checkpoint import load_model
from fusion.registration.learned.common import fold_back, normalise, pick_points, resolve_weights
from fusion.registration.learned.config import DeepGmrConfig, RpmNetConfig, _LearnedConfig
from fusion.registration.learned.mixture import Mixture, ml_similarity, refine_mixture
from fusion.registration.preprocess import check_points, median_spacing
from fusion.registration.template import BaseRegistrator, Estimate, Job
from fusion.types import Sim3

log = logging.getLogger(__name__)


def select_device(device: str) -> torch.device:
    """``auto``: CUDA when available, else the CPU; ``cuda`` without CUDA is a ConfigError."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("CUDA is not available (use device: auto or cpu)", key="device")
    return torch.device(device)


def to_sim3(s: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> Sim3:
    """The first batch element of scale (B,), R (B, 3, 3), t (B, 3) as a float64 Sim3."""
    R64 = R[0].detach().cpu().double().numpy()
    u, _, vt = np.linalg.svd(R64)  # re-orthonormalise the float32 rotation
    R64 = u @ np.diag([1.0, 1.0, float(np.linalg.det(u @ vt))]) @ vt
    return Sim3(float(s[0]), R64, t[0].detach().cpu().double().numpy())


class LearnedRegistrator(BaseRegistrator[_LearnedConfig]):
    """A ``deepgmr`` or ``rpmnet`` registrator with its weights loaded (on ``cfg.device``)."""

    def __init__(self, cfg: _LearnedConfig) -> None:
        super().__init__(cfg)
        self.weights = resolve_weights(cfg.weights, cfg.type)
        self.device = select_device(cfg.device)
        model, data = load_model(self.weights, cfg.type)
        self.model = model.to(self.device)
        self.hparams: dict[str, Any] = dict(data["hparams"])
        self.points = int(
            cfg.points or self.hparams.get("inference_points") or self.hparams["points"]
        )
        self.sampling = str(cfg.sampling or self.hparams.get("inference_sampling", "random"))
        self.refine = build_registrator(cfg.refine) if cfg.refine is not None else None

    def estimate(
        self, xs: np.ndarray, xt: np.ndarray
    ) -> tuple[Sim3, dict[str, Any], Mixture | None]:
        """The network's similarity normalised source (N, 3) → normalised target (M, 3),
        its diagnostics, and (DeepGMR: its closed form) the target's mixture."""
        a = torch.as_tensor(xs, dtype=torch.float32, device=self.device)[None]
        b = torch.as_tensor(xt, dtype=torch.float32, device=self.device)[None]
        with torch.no_grad():
            if isinstance(self.cfg, RpmNetConfig):
                n_it = self.cfg.iterations or int(self.hparams["iterations"])
                outs = self.model(a, b, n_it)
                o = outs[-1]
                diag = {
                    "beta": [float(x["beta"][0]) for x in outs],
                    "alpha": [float(x["alpha"][0]) for x in outs],
                    "matched_mass": float(o["perm"][0].sum() / len(xs)),
                }
                return to_sim3(o["s"], o["R"], o["t"]), diag, None
            assert isinstance(self.cfg, DeepGmrConfig)
            out = self.model(a, b, with_scale=self.cfg.network_scale)
            mix = Mixture(*(out[k][0].cpu().double().numpy() for k in ("pi_t", "mu_t", "cov_t")))
            weights = out["w"][0].cpu().numpy().round(4).tolist()
            return to_sim3(out["s"], out["R"], out["t"]), {"component_weights": weights}, mix

    def solve(self, job: Job) -> Estimate:
        """Register (N, 3) source onto (M, 3) target from ``T_target_source_init`` (applied to
        the source first); the network runs on ``points`` points of each cloud (picked by
        ``sampling``), DeepGMR's ``ml`` solve on ``ml_points`` random ones.
        ``resolution`` is not used (see the ``resolution`` option)."""
        source = check_points(job.source, "source")
        target = check_points(job.target, "target")
        seed, T_target_source_init = job.seed, job.start
        rng = np.random.default_rng(seed)
        moved = T_target_source_init.apply(source)
        xs, T_ns = normalise(pick_points(moved, self.points, rng, self.sampling))
        xt, T_nt = normalise(pick_points(target, self.points, rng, self.sampling))
        t_net = time.perf_counter()
        T_net, diag, mix = self.estimate(xs, xt)
        net_s = time.perf_counter() - t_net
        iterations = len(diag.get("beta", [])) or 1
        converged = True
        if isinstance(self.cfg, DeepGmrConfig) and self.cfg.solve == "ml" and mix is not None:
            # DeepGMR's maximum-likelihood pose from its closed form (normalised frames): the
            # target's mixture refined on its points, then the source's pose under it
            t_ml, n = time.perf_counter(), self.cfg.ml_points
            source_n = T_ns.apply(pick_points(moved, n, rng))
            target_n = T_nt.apply(pick_points(target, n, rng))
            mix = refine_mixture(target_n, mix, self.cfg.mixture_iterations)
            ml = ml_similarity(source_n, mix, T_net, iterations=self.cfg.ml_iterations)
            closed = fold_back(T_net, T_ns, T_nt) @ T_target_source_init
            diag.update(
                solve="ml",
                ml_iterations=ml.iterations,
                ml_converged=ml.converged,
                ml_log_likelihood=ml.log_likelihood,
                ml_s=time.perf_counter() - t_ml,
                closed_form_matrix=closed.matrix.tolist(),
            )
            T_net, converged, iterations = ml.T, ml.converged, iterations + ml.iterations
        T = fold_back(T_net, T_ns, T_nt) @ T_target_source_init
        res = self.cfg.resolution or 1.5 * median_spacing(target, seed=seed)
        diagnostics: dict[str, Any] = {
            "network_s": net_s,
            "weights": str(self.weights),
            "device": str(self.device),
            "resolution": res,
            "network_scale": T.scale,
            "points": self.points,
            "sampling": self.sampling,
            **diag,
        }
        if self.refine is not None:
            r = self.refine.register(source, target, T, resolution=res, seed=seed)
            diagnostics["network_matrix"] = T.matrix.tolist()
            diagnostics["refine"] = {"iterations": r.iterations, "converged": r.converged}
            T, converged, iterations = r.T_target_source, r.converged, iterations + r.iterations
        return Estimate(T, converged, iterations, diagnostics, resolution=res)
