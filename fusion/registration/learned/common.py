"""Torch-free helpers of the learned registrators: normalisation, default weights, fitness.

The networks see both clouds centred on their centroid and scaled to unit robust radius; the
transform they return (normalised source → normalised target) is folded back into the
similarity between the original frames here.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fusion.errors import InputError
from fusion.registration.preprocess import robust_radius
from fusion.types import F64, Sim3

F32 = NDArray[np.float32]

MODELS_PACKAGE = "fusion.registration.learned"
"""The package whose ``weights/`` folder holds the committed models (package data)."""


def models_dir() -> Path:
    """The folder of the committed models, found through ``importlib.resources`` (so it works
    from an installed wheel as well as from the source tree)."""
    folder = importlib.resources.files(MODELS_PACKAGE) / "weights"
    if not isinstance(folder, Path):  # a zipped install: the files have no path of their own
        raise InputError(
            str(folder),
            "the committed models are not files on disk",
            expected="fusion installed as a regular (unzipped) package",
        )
    return folder


def default_weights(model: str) -> Path:
    """The committed checkpoint of ``model`` (``deepgmr`` or ``rpmnet``): an absolute path."""
    return models_dir() / f"{model}.pt"


def resolve_weights(weights: str | None, model: str) -> Path:
    """The checkpoint file to load: ``weights`` (relative paths are tried against the working
    directory, then the folder of the committed models) or the committed default.

    Raises:
        InputError: the file does not exist (names the paths tried).
    """
    if weights is None:
        path = default_weights(model)
        if not path.is_file():
            raise InputError(
                path,
                "the committed model is missing",
                expected=f"{model}.pt in the package's registration/learned/weights "
                "(or set `weights:` to a checkpoint from scripts/train_learned.py)",
            )
        return path
    p = Path(weights).expanduser()
    candidates = [p] if p.is_absolute() else [Path.cwd() / p, models_dir() / p]
    for c in candidates:
        if c.is_file():
            return c
    raise InputError(
        p,
        "checkpoint not found"
        + (f" (tried {', '.join(map(str, candidates))})" if len(candidates) > 1 else ""),
        expected=f"a {model} checkpoint saved by scripts/train_learned.py",
    )


def normalise(xyz: F64) -> tuple[F32, Sim3]:
    """Centre (N, 3) points on their centroid and scale them to unit robust radius.

    Returns:
        The (N, 3) float32 normalised points and ``T_norm_orig`` mapping the input frame onto
        the normalised one (so ``T_norm_orig.inverse()`` maps network output back).
    """
    c = xyz.mean(axis=0)
    r = robust_radius(xyz, c)
    T = Sim3(1.0 / r, np.eye(3), -c / r)
    return T.apply(xyz).astype(np.float32), T


SAMPLINGS = ("random", "even", "even_principal")
"""How :func:`pick_points` can pick a cloud's points."""


def pick_points(xyz: F64, n: int, rng: np.random.Generator, sampling: str = "random") -> F64:
    """Exactly ``n`` of the (N, 3) points, with repeats when N < n.

    ``sampling``:
        - ``random``: a random subset.
        - ``even``: spatially even: one random point of each occupied cell of a grid as coarse
          as still gives at least ``n`` cells, then ``n`` of those at random (no clumps where
          the scan was dense, no holes the random draw left). The grid has the input frame's
          axes: for a fine step, whose source and target are already near each other, both
          clouds get the same grid orientation. Moving or scaling the cloud gives the same
          points; turning it does not.
        - ``even_principal``: the same grid in the cloud's own principal frame (axes signed
          by their skew): a turned cloud gives the same points too, as a rotation-invariant
          global step needs.
    """
    if len(xyz) <= n or sampling == "random":
        return xyz[rng.choice(len(xyz), n, replace=len(xyz) < n)]
    if sampling not in SAMPLINGS:
        raise ValueError(f"sampling must be one of {', '.join(SAMPLINGS)}, got {sampling!r}")
    order = rng.permutation(len(xyz))
    local = (_principal_frame(xyz) if sampling == "even_principal" else xyz)[order]
    lo = local.min(axis=0)
    cell = float(np.linalg.norm(local.max(axis=0) - lo)) / np.sqrt(n)  # a surface's n cells
    for _ in range(40):
        ijk = np.floor((local - lo) / cell).astype(np.int64)
        key = (ijk[:, 0] * 2_097_152 + ijk[:, 1]) * 2_097_152 + ijk[:, 2]
        _, first = np.unique(key, return_index=True)
        if len(first) >= n:
            return xyz[order[rng.choice(first, n, replace=False)]]
        cell *= 0.8
    return xyz[order[:n]]  # (only for degenerate clouds: all points within a tiny cell)


def _principal_frame(xyz: F64) -> F64:
    """(N, 3) coordinates of the points along their principal axes about the centroid, each
    axis signed so that the points' skew along it is positive (a frame that turns with the
    cloud)."""
    c = xyz - xyz.mean(axis=0)
    _, V = np.linalg.eigh(c.T @ c)
    local = c @ V
    skew = (local**3).sum(axis=0)
    return local * np.where(skew < 0, -1.0, 1.0)


def fold_back(T_net: Sim3, T_norm_source: Sim3, T_norm_target: Sim3) -> Sim3:
    """``T_target_source`` from the network's normalised-frame similarity ``T_net``."""
    return T_norm_target.inverse() @ T_net @ T_norm_source
