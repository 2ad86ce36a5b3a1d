"""Static figures of the report, rendered with matplotlib (Agg) into PNG bytes."""

from __future__ import annotations

import base64
import io
from typing import Any

import numpy as np
from numpy.typing import NDArray


def _plt():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def png_data_uri(png: bytes) -> str:
    """``data:image/png;base64,...`` for embedding in HTML."""
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _save(fig: object) -> bytes:
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)  # type: ignore[attr-defined]
    plt.close(fig)
    return buf.getvalue()


def _colours(rgb: NDArray[np.uint8] | None, z: NDArray[np.float64]) -> NDArray[np.float64]:
    return rgb.astype(np.float64) / 255.0 if rgb is not None else z


def cloud_views(xyz: NDArray[np.float64], rgb: NDArray[np.uint8] | None, title: str) -> bytes:
    """Top (x–y) and side (x–z) views of (n, 3) points, coloured by rgb or by height."""
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.5))
    c = _colours(rgb, xyz[:, 2])
    a.scatter(xyz[:, 0], xyz[:, 1], c=c, s=0.3, linewidths=0, cmap="viridis")
    a.set_aspect("equal")
    a.set_title("top view")  # the figure's caption names the cloud
    a.set_xlabel("x")
    a.set_ylabel("y")
    order = np.argsort(xyz[:, 1])[::-1]  # draw far points first
    b.scatter(xyz[order, 0], xyz[order, 2], c=c[order], s=0.3, linewidths=0, cmap="viridis")
    b.set_aspect("equal")
    b.set_title("side view")
    b.set_xlabel("x")
    b.set_ylabel("z")
    fig.tight_layout()
    return _save(fig)


def histogram(values: NDArray[np.float64], title: str, xlabel: str, bins: int = 80) -> bytes:
    """A histogram of ``values`` with its mean and median marked."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.4))
    v = values[np.isfinite(values)]
    ax.hist(v, bins=bins, color="#4477aa")
    if len(v):
        ax.axvline(float(np.mean(v)), color="#cc3311", lw=1, label=f"mean {np.mean(v):.4g}")
        ax.axvline(
            float(np.median(v)), color="#ee7733", lw=1, ls="--", label=f"median {np.median(v):.4g}"
        )
        ax.legend(fontsize=8)
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("points")
    fig.tight_layout()
    return _save(fig)


def histogram_counts(edges: list[float], counts: list[int], title: str, xlabel: str) -> bytes:
    """A histogram drawn from precomputed ``counts`` over bin ``edges`` (len(counts) + 1)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.4))
    e = np.asarray(edges, dtype=np.float64)
    ax.bar(e[:-1], counts, width=np.diff(e), align="edge", color="#4477aa")
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("points")
    fig.tight_layout()
    return _save(fig)


SOURCE_NAMES = {1: "LiDAR only", 2: "photo only", 3: "LiDAR + photo"}
"""Codes of a fused cloud's ``source`` bit mask (bit 0 LiDAR, bit 1 photo)."""


def _two_views(
    xyz: NDArray[np.float64], draw: Any, title: str
) -> tuple[Any, Any, Any]:  # (fig, top axes, side axes)
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.5))
    order = np.argsort(xyz[:, 1])[::-1]  # side view: draw far points first
    draw(a, xyz[:, 0], xyz[:, 1], slice(None))
    draw(b, xyz[order, 0], xyz[order, 2], order)
    for ax, view, yl in ((a, "top", "y"), (b, "side", "z")):
        ax.set_aspect("equal")
        ax.set_title(f"{view} view")  # the figure's caption names the cloud
        ax.set_xlabel("x")
        ax.set_ylabel(yl)
    return fig, a, b


def cloud_views_by_source(
    xyz: NDArray[np.float64], source: NDArray[np.integer], title: str
) -> bytes:
    """Top and side views of (n, 3) points coloured by their (n,) fused ``source`` code."""
    colours = {1: "#4477aa", 2: "#ee7733", 3: "#228833"}

    def draw(ax: Any, x: NDArray[np.float64], y: NDArray[np.float64], order: Any) -> None:
        s = source[order]
        for code, colour in colours.items():
            m = s == code
            if m.any():
                label = f"{SOURCE_NAMES[code]} ({int(m.sum()):,})"
                ax.scatter(x[m], y[m], c=colour, s=0.3, linewidths=0, label=label)
        ax.legend(fontsize=7, markerscale=12, loc="upper right")

    fig, _, _ = _two_views(xyz, draw, title)
    fig.tight_layout()
    return _save(fig)


def cloud_views_by_value(
    xyz: NDArray[np.float64], value: NDArray[np.float64], title: str, label: str
) -> bytes:
    """Top and side views of (n, 3) points coloured by an (n,) value (clipped at its 99th
    percentile), with a colour bar."""
    top = float(np.percentile(value, 99)) if len(value) else 1.0
    v = np.minimum(value, top)
    mappable: list[Any] = []

    def draw(ax: Any, x: NDArray[np.float64], y: NDArray[np.float64], order: Any) -> None:
        mappable.append(
            ax.scatter(x, y, c=v[order], s=0.3, linewidths=0, cmap="viridis", vmin=0, vmax=top)
        )

    fig, a, b = _two_views(xyz, draw, title)
    fig.colorbar(mappable[0], ax=[a, b], label=label, shrink=0.8)
    return _save(fig)
