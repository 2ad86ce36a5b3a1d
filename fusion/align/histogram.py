"""The folded yaw histogram of wall normals and its peak.

Wall normals' horizontal angles are folded into [0°, 90°) (walls of a building are mostly
orthogonal, so the four wall directions fall onto one angle) and counted in bins of
``bin_deg`` (0.01° → 9,000 bins). The histogram is circular: 89.99° is next to 0°.

Peak: the maximum of the histogram smoothed by a circular Gaussian, refined to sub-bin
precision by mean shift: the weighted circular mean of the raw counts within
``refine_window_deg`` of the current estimate, iterated to its fixed point (the mode).

Confidence: ``share × (1 − second_ratio)``, where ``share`` is the fraction of the wall weight
within ±1° of the peak and ``second_ratio`` the height of the strongest other peak (more than
``separation_deg`` away) relative to the main peak, both on the histogram smoothed at
``second_smooth_deg`` (wide enough that single-bin noise is not a peak). A Manhattan
building gives a share near 1 and a small second peak; a round or multi-orientation building
gives a low confidence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FOLD_DEG = 90.0


def n_bins(bin_deg: float) -> int:
    """Number of bins covering [0°, 90°)."""
    n = round(FOLD_DEG / bin_deg)
    if n <= 0 or abs(n * bin_deg - FOLD_DEG) > 1e-9:
        raise ValueError(f"bin_deg must divide 90°, got {bin_deg}")
    return int(n)


def fold_deg(normals: NDArray[np.float64]) -> NDArray[np.float64]:
    """Horizontal angles of (n, 3) normals folded into [0°, 90°)."""
    ang = np.degrees(np.arctan2(normals[:, 1], normals[:, 0]))
    return np.mod(ang, FOLD_DEG)


def accumulate(
    normals: NDArray[np.float64], weights: NDArray[np.float64], bin_deg: float
) -> NDArray[np.float64]:
    """The folded histogram (summed weight per bin) of weighted normals."""
    nb = n_bins(bin_deg)
    bins = np.minimum((fold_deg(normals) / bin_deg).astype(np.int64), nb - 1)
    return np.bincount(bins, weights=weights, minlength=nb).astype(np.float64)


@dataclass(frozen=True)
class Peak:
    """The histogram's main peak and how much to trust it.

    Attributes:
        angle_deg: refined peak angle in [0°, 90°).
        share: fraction of the weight within ±1° of the peak.
        second_angle_deg: angle of the strongest other peak.
        second_ratio: its smoothed height relative to the main peak (0..1).
        prominence: 1 − second_ratio.
        confidence: share × prominence.
        total_weight: total weight in the histogram.
    """

    angle_deg: float
    share: float
    second_angle_deg: float
    second_ratio: float
    prominence: float
    confidence: float
    total_weight: float


def _circular_smooth(hist: NDArray[np.float64], sigma_bins: float) -> NDArray[np.float64]:
    n = len(hist)
    freq = np.fft.rfftfreq(n)
    kernel = np.exp(-2.0 * (np.pi * freq * sigma_bins) ** 2)
    return np.fft.irfft(np.fft.rfft(hist) * kernel, n)


def _mean_shift(h: NDArray[np.float64], start: float, half_window: float) -> float:
    """Iterate the weighted mean of bin centres within ±half_window bins (circular) to a fixed
    point: the mode of a unimodal peak, unbiased for a symmetric one. Returns a bin position."""
    n = len(h)
    centre = start
    for _ in range(100):
        lo = int(np.floor(centre - half_window))
        idx = np.arange(lo, lo + int(2 * half_window) + 2)
        pos = idx + 0.5
        inside = np.abs(pos - centre) <= half_window
        weights = h[idx % n] * inside
        total = weights.sum()
        if total <= 0:
            return centre
        new = float(pos @ weights / total)
        if abs(new - centre) < 1e-6:
            return new
        centre = new
    return centre


def _circ_dist_bins(a: NDArray[np.int64] | int, b: int, n: int) -> NDArray[np.int64]:
    d = np.abs(np.asarray(a) - b) % n
    return np.minimum(d, n - d)


def find_peak(
    hist: NDArray[np.float64],
    bin_deg: float,
    *,
    smooth_deg: float = 0.2,
    second_smooth_deg: float = 0.5,
    refine_window_deg: float = 1.0,
    share_window_deg: float = 1.0,
    separation_deg: float = 5.0,
) -> Peak:
    """Locate and qualify the peak of a folded circular histogram.

    Raises:
        ValueError: the histogram is empty.
    """
    n = len(hist)
    total = float(hist.sum())
    if total <= 0:
        raise ValueError("the yaw histogram is empty (no wall normals)")
    h = hist.astype(np.float64)
    smooth = _circular_smooth(h, smooth_deg / bin_deg)
    p = int(np.argmax(smooth))
    centre = _mean_shift(h, p + 0.5, refine_window_deg / bin_deg)
    angle = (centre * bin_deg) % FOLD_DEG
    peak_bin = int(np.floor(centre)) % n
    w = max(1, round(refine_window_deg / bin_deg))
    all_bins = np.arange(n)
    near = _circ_dist_bins(all_bins, peak_bin, n) <= round(share_window_deg / bin_deg)
    share = float(h[near].sum() / total)
    wide = _circular_smooth(h, second_smooth_deg / bin_deg)
    far = _circ_dist_bins(all_bins, peak_bin, n) > round(separation_deg / bin_deg)
    top = float(wide[_circ_dist_bins(all_bins, peak_bin, n) <= w].max())
    if far.any() and top > 0:
        q = int(np.flatnonzero(far)[np.argmax(wide[far])])
        second_ratio = float(np.clip(wide[q] / top, 0.0, 1.0))
        second_angle = (q + 0.5) * bin_deg
    else:
        second_ratio, second_angle = 0.0, float("nan")
    prominence = 1.0 - second_ratio
    return Peak(
        angle_deg=float(angle),
        share=share,
        second_angle_deg=float(second_angle),
        second_ratio=second_ratio,
        prominence=prominence,
        confidence=share * prominence,
        total_weight=total,
    )
