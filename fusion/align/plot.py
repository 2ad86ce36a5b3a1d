"""The yaw histogram figure (``yaw_histogram.png``): the folded histogram and a zoom on its peak."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fusion.align.axes import YawEstimate
from fusion.atomic import atomic_path


def plot_yaw_histogram(est: YawEstimate, path: str | Path, title: str = "") -> Path:
    """Write a PNG with the full folded histogram (0.1° bins) and a ±2° zoom at full resolution."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = est.hist.astype(np.float64)
    nb = len(h)
    per = max(1, round(0.1 / est.bin_deg))
    coarse = h[: nb - nb % per].reshape(-1, per).sum(axis=1)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.8), gridspec_kw={"width_ratios": [2, 1]})
    edges = np.arange(len(coarse) + 1) * per * est.bin_deg
    ax1.stairs(coarse, edges, fill=True, color="#4477aa")
    ax1.axvline(est.yaw_deg, color="#cc3311", lw=1, label=f"peak {est.yaw_deg:.3f}°")
    if not math.isnan(est.peak.second_angle_deg) and est.peak.second_ratio >= 0.01:
        ax1.axvline(
            est.peak.second_angle_deg,
            color="#ee7733",
            lw=1,
            ls="--",
            label=f"second {est.peak.second_angle_deg:.2f}° ({est.peak.second_ratio:.0%})",
        )
    ax1.set_xlim(0, 90)
    ax1.set_xlabel("wall normal azimuth folded to [0°, 90°)")
    ax1.set_ylabel("weight (occupied 2 cm voxels)")
    ax1.legend(loc="upper right", fontsize=8)
    ax1.set_title(title or "yaw histogram of wall normals")
    centre = est.yaw_deg / est.bin_deg
    span = round(2.0 / est.bin_deg)
    idx = np.arange(int(centre) - span, int(centre) + span + 1)
    ax2.stairs(h[idx % nb], np.r_[idx, idx[-1] + 1] * est.bin_deg, fill=True, color="#4477aa")
    ax2.axvline(est.yaw_deg, color="#cc3311", lw=1)
    ax2.set_xlabel("azimuth (°), 0.01° bins")
    ax2.set_title(f"confidence {est.peak.confidence:.2f}, ±1° share {est.peak.share:.0%}")
    fig.tight_layout()
    out = Path(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return out
