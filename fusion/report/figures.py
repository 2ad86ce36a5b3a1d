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
    cmap = "viridis" if rgb is None else None
    a.scatter(xyz[:, 0], xyz[:, 1], c=c, s=0.3, linewidths=0, cmap=cmap)
    a.set_aspect("equal")
    a.set_title("top view")  # the figure's caption names the cloud
    a.set_xlabel("x")
    a.set_ylabel("y")
    order = np.argsort(xyz[:, 1])[::-1]  # draw far points first
    b.scatter(xyz[order, 0], xyz[order, 2], c=c[order], s=0.3, linewidths=0, cmap=cmap)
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


def cloud_picture(
    xyz: NDArray[np.float64],
    rgb: NDArray[np.uint8] | None,
    *,
    width_px: int = 1000,
    height_px: int = 600,
    azimuth_deg: float = -35.0,
    elevation_deg: float = 30.0,
) -> bytes:
    """An oblique picture of (n, 3) points (orthographic, seen from ``azimuth_deg`` about z and
    ``elevation_deg`` above the horizon), each point a small square, the nearest point winning
    each pixel, farther points slightly darker; coloured by rgb, else by height; a room's
    ceiling left out (:func:`below_ceiling`). PNG bytes."""
    from PIL import Image

    img = np.full((height_px, width_px, 3), 255, dtype=np.uint8)
    keep = below_ceiling(xyz)
    xyz, rgb = xyz[keep], None if rgb is None else rgb[keep]
    if len(xyz):
        a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
        c, s = np.cos(a), np.sin(a)
        x = c * xyz[:, 0] - s * xyz[:, 1]
        y = s * xyz[:, 0] + c * xyz[:, 1]
        v = xyz[:, 2] * np.cos(e) + y * np.sin(e)  # screen up
        depth = y * np.cos(e) - xyz[:, 2] * np.sin(e)  # larger: farther from the viewer
        # Framed on the 0.5–99.5 percentiles: a few far outliers must not shrink the object.
        (u0, u1), (v0, v1) = np.percentile(x, [0.5, 99.5]), np.percentile(v, [0.5, 99.5])
        u, v = x - u0, v - v0
        scale = 0.94 * min(width_px / max(u1 - u0, 1e-9), height_px / max(v1 - v0, 1e-9))
        col = (0.03 * width_px + u * scale).astype(np.int64)
        row = (height_px - 1 - 0.03 * height_px - v * scale).astype(np.int64)
        colours = _picture_colours(rgb, xyz[:, 2], depth)
        area_px = (u1 - u0) * (v1 - v0) * scale**2  # the object's frame on the picture
        _splat(img, row, col, depth, colours, area_px / max(len(xyz), 1))
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def below_ceiling(xyz: NDArray[np.float64]) -> NDArray[np.bool_]:
    """(n,) mask of the points below a room's ceiling, so that a picture from above shows the
    room's inside (a cutaway): all points when the top tenth of the height range holds no
    dense, flat layer (an object on its floor keeps its head)."""
    keep = np.ones(len(xyz), dtype=bool)
    if len(xyz) < 100:
        return keep
    z = xyz[:, 2]
    lo, hi = (float(v) for v in np.percentile(z, [0.5, 99.5]))
    height = hi - lo
    top = z >= hi - 0.1 * height
    if height <= 0 or top.mean() < 0.08:
        return keep
    q10, q90 = np.percentile(z[top], [10.0, 90.0])
    if q90 - q10 > 0.03 * height:  # not flat: the top of an object, not a ceiling
        return keep
    return np.asarray(z < q10 - 0.02 * height, dtype=bool)


def _picture_colours(
    rgb: NDArray[np.uint8] | None, z: NDArray[np.float64], depth: NDArray[np.float64]
) -> NDArray[np.float64]:
    if rgb is not None:
        base = rgb.astype(np.float64)
    else:
        plt = _plt()
        t = (z - z.min()) / max(float(np.ptp(z)), 1e-9)
        base = plt.get_cmap("viridis")(t)[:, :3] * 255.0
    shade = (depth - depth.min()) / max(float(np.ptp(depth)), 1e-9)
    return base * (1.0 - 0.35 * shade)[:, None]


def _splat(
    img: NDArray[np.uint8],
    row: NDArray[np.int64],
    col: NDArray[np.int64],
    depth: NDArray[np.float64],
    colours: NDArray[np.float64],
    px_per_point: float,
) -> None:
    """Draw each point as a square of about the picture area per point (1 to 4 pixels a
    side, so that surfaces close up); the nearest point wins each pixel."""
    h, w = img.shape[:2]
    side = int(np.clip(round(np.sqrt(px_per_point)), 1, 4))
    n = len(row)
    offsets = [(dr, dc) for dr in range(side) for dc in range(side)]
    rr = np.concatenate([row + dr for dr, _ in offsets])
    cc = np.concatenate([col + dc for _, dc in offsets])
    which = np.tile(np.arange(n), len(offsets))
    inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
    pix = rr[inside] * w + cc[inside]
    which = which[inside]
    order = np.lexsort((depth[which], pix))
    pix, which = pix[order], which[order]
    first = np.ones(len(pix), dtype=bool)
    first[1:] = pix[1:] != pix[:-1]
    flat = img.reshape(-1, 3)
    flat[pix[first]] = np.clip(colours[which[first]], 0, 255).astype(np.uint8)
