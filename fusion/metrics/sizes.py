"""Object sizes: oriented bounding-box extents and named distances, against true sizes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class OrientedBox:
    """A gravity-aligned oriented bounding box (z up, rotated about z).

    Attributes:
        centre: (3,) box centre.
        yaw_deg: rotation of the box's length axis from +x, degrees in [0, 180).
        extents: (3,) length ≥ width (horizontal) and height, cloud units.
    """

    centre: F64
    yaw_deg: float
    extents: F64


def oriented_box(xyz: ArrayLike, *, trim: float = 0.0, step_deg: float = 0.25) -> OrientedBox:
    """The smallest-area gravity-aligned box of the points' footprint (searching yaw by
    ``step_deg`` and refining), robust to outliers when ``trim`` > 0 (the share of points
    ignored at each end of every axis).

    Raises:
        ValueError: fewer than 3 points.
    """
    p = np.asarray(xyz, dtype=np.float64)
    if len(p) < 3:
        raise ValueError(f"an oriented box needs at least 3 points, got {len(p)}")
    lo_q, hi_q = 100 * trim, 100 * (1 - trim)

    def extent(angles: F64) -> tuple[F64, F64, F64]:
        c, s = np.cos(angles), np.sin(angles)
        u = p[:, 0:1] * c + p[:, 1:2] * s  # (n, a)
        v = -p[:, 0:1] * s + p[:, 1:2] * c
        ulo, uhi = np.percentile(u, [lo_q, hi_q], axis=0)
        vlo, vhi = np.percentile(v, [lo_q, hi_q], axis=0)
        return (uhi - ulo) * (vhi - vlo), np.stack([ulo, uhi]), np.stack([vlo, vhi])

    coarse = np.radians(np.arange(0.0, 90.0, max(step_deg, 1.0)))
    area, _, _ = extent(coarse)
    best = coarse[int(np.argmin(area))]
    fine = best + np.radians(np.arange(-1.0, 1.0 + 1e-9, step_deg / 5))
    area, _, _ = extent(fine)
    a = float(fine[int(np.argmin(area))])
    _, us, vs = extent(np.array([a]))
    if vs[1, 0] - vs[0, 0] > us[1, 0] - us[0, 0]:  # the first axis is the length
        a += np.pi / 2
        _, us, vs = extent(np.array([a]))
    zlo, zhi = np.percentile(p[:, 2], [lo_q, hi_q])
    c, s = np.cos(a), np.sin(a)
    uc, vc = (us[0, 0] + us[1, 0]) / 2, (vs[0, 0] + vs[1, 0]) / 2
    centre = np.array([uc * c - vc * s, uc * s + vc * c, (zlo + zhi) / 2])
    extents = np.array([us[1, 0] - us[0, 0], vs[1, 0] - vs[0, 0], zhi - zlo])
    return OrientedBox(centre=centre, yaw_deg=float(np.degrees(a) % 180.0), extents=extents)


def size_errors(measured: ArrayLike, true: ArrayLike) -> list[dict[str, float]]:
    """Per dimension: measured, true, absolute and percentage difference (the columns of the
    report's size table)."""
    m = np.asarray(measured, dtype=np.float64)
    t = np.asarray(true, dtype=np.float64)
    return [
        {
            "measured": float(a),
            "true": float(b),
            "abs_diff": float(a - b),
            "pct_diff": float(100.0 * (a - b) / b) if b else float("nan"),
        }
        for a, b in zip(m, t, strict=True)
    ]


@dataclass(frozen=True)
class StandingObject:
    """An object segmented from a clipped cloud that holds it and the floor it stands on.

    Attributes:
        mask: (N,) the object's points.
        floor_z: height of the floor plane, cloud units.
        box: its gravity-aligned box; the height runs from the floor to the object's top.
    """

    mask: NDArray[np.bool_]
    floor_z: float
    box: OrientedBox


def floor_height(z: ArrayLike, *, bin_m: float = 0.01) -> float:
    """Height of the floor in a clipped cloud: the densest horizontal slab among the lower
    half of the points, refined to the median height of the points within one bin of it."""
    zz = np.asarray(z, dtype=np.float64)
    low = zz[zz <= np.median(zz)]
    edges = np.arange(low.min(), low.max() + 2 * bin_m, bin_m)
    counts, edges = np.histogram(low, bins=edges)
    peak = 0.5 * (edges[int(np.argmax(counts))] + edges[int(np.argmax(counts)) + 1])
    near = zz[np.abs(zz - peak) <= bin_m]
    return float(np.median(near))


def face_extent(values: ArrayLike, band: float = 0.02) -> tuple[float, float]:
    """Where the two outer faces of points along one axis lie: the median of the outermost
    ``band`` share of the points at each end. Unlike a min/max or a percentile, noise across a
    flat face (a scan's range noise, photogrammetry's scatter) does not widen it."""
    v = np.asarray(values, dtype=np.float64)
    lo_q, hi_q = np.percentile(v, [100 * band, 100 * (1 - band)])
    return float(np.median(v[v <= lo_q])), float(np.median(v[v >= hi_q]))


def standing_object(
    xyz: ArrayLike,
    *,
    floor_tol_m: float = 0.02,
    cell_m: float = 0.05,
    trim: float = 0.001,
    face_band: float | None = 0.02,
) -> StandingObject:
    """Segment the object of a clipped cloud (an object and some floor around it): points
    more than ``floor_tol_m`` above the floor, the largest group of them connected through
    occupied cells of ``cell_m``; its box's height is measured from the floor plane (the
    object stands on it), so the slab hidden in the floor tolerance is not lost, up to the
    ``1 − trim`` height percentile. With ``face_band`` the horizontal extents are the
    distances between the outer faces (:func:`face_extent`) along the box's axes — right for
    objects with flat sides (plinths, crates, benches), short for rounded ones; None: the
    trimmed box.

    Raises:
        ValueError: fewer than 3 points above the floor.
    """
    from scipy import ndimage

    p = np.asarray(xyz, dtype=np.float64)
    floor_z = floor_height(p[:, 2])
    above = p[:, 2] > floor_z + floor_tol_m
    if above.sum() < 3:
        raise ValueError("fewer than 3 points above the floor: no standing object")
    q = p[above]
    cells = np.floor((q - q.min(axis=0)) / cell_m).astype(np.int64)
    grid = np.zeros(tuple(cells.max(axis=0) + 1), dtype=bool)
    grid[tuple(cells.T)] = True
    labels, n = ndimage.label(grid, structure=np.ones((3, 3, 3), dtype=bool))
    point_label = labels[tuple(cells.T)]
    largest = int(np.argmax(np.bincount(point_label)[1:])) + 1 if n else 0
    mask = np.zeros(len(p), dtype=bool)
    mask[np.flatnonzero(above)[point_label == largest]] = True
    box = oriented_box(p[mask], trim=trim)
    top = float(np.percentile(p[mask, 2], 100 * (1 - trim)))
    length, width = box.extents[0], box.extents[1]
    centre = np.array([box.centre[0], box.centre[1], 0.5 * (top + floor_z)])
    if face_band is not None:
        a = np.radians(box.yaw_deg)
        c, sn = np.cos(a), np.sin(a)
        u0, u1 = face_extent(p[mask, 0] * c + p[mask, 1] * sn, face_band)
        v0, v1 = face_extent(-p[mask, 0] * sn + p[mask, 1] * c, face_band)
        length, width = u1 - u0, v1 - v0
        uc, vc = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
        centre[:2] = [uc * c - vc * sn, uc * sn + vc * c]
    extents = np.array([length, width, top - floor_z])
    return StandingObject(mask, floor_z, OrientedBox(centre, box.yaw_deg, extents))
