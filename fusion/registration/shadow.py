"""Where the scan could not have seen: source points under the target's overhangs.

A photo cloud holds surfaces a terrestrial scanner misses: the floor under a bench's seat or
a table, the inside of a gap between legs. A photo point there has no scan point near it at
the right alignment, so it counts against the structure-weighted fitness although the scan
cannot refute it. :func:`shadowed` marks such points: no target point within the match
distance, but target points right above them (the target z-up, as after ``align_axes``) within
a short height. The check that uses it (``checks.shadow_height_m``) leaves them out of the
score only while they are a small share of it, so a wrong alignment cannot hide under a
ceiling.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from fusion.types import F64


def shadowed(points: F64, tree: cKDTree, radius: float, max_height: float) -> np.ndarray:
    """(N,) mask of the (N, 3) ``points`` (target frame, z up) with a point of ``tree`` above
    them: within ``radius`` of the vertical segment from ``radius`` to ``max_height`` over
    the point (the segment starts one radius up, so that the surface a point lies on or next
    to does not shade it)."""
    out = np.zeros(len(points), bool)
    if len(points) == 0 or max_height <= radius:
        return out
    steps = np.arange(radius, max_height + 0.5 * radius, radius)
    for dz in steps:
        todo = np.flatnonzero(~out)
        if len(todo) == 0:
            break
        probe = points[todo] + np.array([0.0, 0.0, dz])
        d, _ = tree.query(probe, k=1, distance_upper_bound=radius)
        out[todo[np.isfinite(d)]] = True
    return out


def seen_share(
    weights: F64,
    matched: np.ndarray,
    moved: F64,
    tree: cKDTree,
    radius: float,
    max_height: float,
    max_share: float,
) -> tuple[float, float]:
    """The share of the (N,) ``weights`` on the ``matched`` points among those the scan could
    have seen, and the share of the weight left out as :func:`shadowed` (``moved``: the
    (N, 3) points in the target frame). Nothing is left out when the shadowed weight exceeds
    ``max_share`` of the whole."""
    total = max(float(weights.sum()), 1e-300)
    shade = np.zeros(len(moved), bool)
    unmatched = np.flatnonzero(~matched)
    shade[unmatched] = shadowed(moved[unmatched], tree, radius, max_height)
    shaded = float(weights[shade].sum()) / total
    if shaded > max_share:
        shade[:], shaded = False, 0.0
    seen = ~shade
    fit = float(weights[matched & seen].sum()) / max(float(weights[seen].sum()), 1e-300)
    return fit, shaded
