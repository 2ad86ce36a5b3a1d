"""Registration outputs: registration.json, the source in the target frame, a residual plot."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from fusion.atomic import atomic_path, write_json_atomic
from fusion.registration.run import RegistrationOutcome
from fusion.types import Cloud

_SHARED = ("covariance", "sigma", "degeneracy")
"""Diagnostics that registration.json carries at its top level (the schema shared with the
report): the pose covariance, the per-component σ and the degeneracy verdict."""


def registration_report(
    outcome: RegistrationOutcome, *, source: str, target: str
) -> dict[str, Any]:
    """The JSON-ready report: T_target_source as a 4×4 and as scale/rotation/translation,
    fitness, inlier RMSE, per-step times and iterations, preprocessing figures, and (unless
    the degeneracy check is off) ``covariance``, ``sigma`` and ``degeneracy``."""
    res = outcome.result
    return {
        "source": source,
        "target": target,
        "T_target_source": res.T_target_source.to_dict(),
        "rotation_deg": res.T_target_source.rotation_angle_deg(),
        "fitness": res.fitness,
        "inlier_rmse": res.inlier_rmse,
        "inlier_distance": res.diagnostics.get("inlier_distance"),
        "resolution": outcome.resolution,
        "converged": res.converged,
        "iterations": res.iterations,
        "runtime_s": res.runtime_s,
        "steps": outcome.steps,
        "preprocess": outcome.preprocess,
        **{k: res.diagnostics[k] for k in _SHARED if k in res.diagnostics},
        "diagnostics": {k: v for k, v in res.diagnostics.items() if k not in ("steps", *_SHARED)},
    }


def write_outputs(
    outcome: RegistrationOutcome, source_cloud: Cloud, out_dir: Path, *, source: str, target: str
) -> dict[str, Path]:
    """Write registration.json, registered.ply (the source mapped into the target frame,
    colours kept) and residuals.png into ``out_dir`` (atomically); returns the paths."""
    from fusion.io import write_cloud

    out_dir.mkdir(parents=True, exist_ok=True)
    report = registration_report(outcome, source=source, target=target)
    paths = {
        "registration": write_json_atomic(out_dir / "registration.json", report),
        "registered": out_dir / "registered.ply",
        "residuals": out_dir / "residuals.png",
    }
    moved = source_cloud.transformed(outcome.result.T_target_source)
    with atomic_path(paths["registered"]) as tmp:
        write_cloud(tmp, Cloud(xyz=moved.xyz, rgb=moved.rgb, normals=moved.normals))
    residual_histogram(outcome, paths["residuals"])
    return paths


def residual_histogram(outcome: RegistrationOutcome, path: Path) -> Path:
    """A histogram of the source → target distances (target units) with the inlier limit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = outcome.residuals[np.isfinite(outcome.residuals)]
    inlier = float(outcome.result.diagnostics.get("inlier_distance") or 0.0)
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    ax.hist(d, bins=60, color="#3a7", alpha=0.85)
    if inlier > 0:
        ax.axvline(inlier, color="k", ls="--", lw=1, label=f"inlier distance {inlier:.4g}")
        ax.legend()
    ax.set_xlabel("distance to the target (target units)")
    ax.set_ylabel("source points")
    res = outcome.result
    ax.set_title(f"fitness {res.fitness:.3f}, inlier RMSE {res.inlier_rmse:.4g}")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    return path


def registration_uncertainty(path: Path) -> dict[str, Any] | None:
    """The ``sigma`` and the degeneracy verdict of a registration.json (what the fused LAS
    carries), or None when the file has none (a synthetic truth.json, an older file)."""
    import json

    data = json.loads(Path(path).read_text())
    if not isinstance(data, dict) or "sigma" not in data:
        return None
    verdict = (data.get("degeneracy") or {}).get("verdict")
    return {"sigma": data["sigma"], "verdict": verdict, "source": str(path)}
