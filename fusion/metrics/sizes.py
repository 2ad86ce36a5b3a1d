"""Object sizes: oriented bounding-box extents and named distances, against true sizes."""

from __future__ import annotations

from dataclasses import dataclass, replace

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
        sides: how each outer side was located, in the order +length, −length, +width, −width,
            top: ``"face"`` (a flat face seen by the points, its median), ``"cap"`` (a rounded
            side, e.g. a head's top: its fitted apex) or ``"edge"`` (no face seen there: the
            outermost surface points, e.g. a seat's edge).
    """

    mask: NDArray[np.bool_]
    floor_z: float
    box: OrientedBox
    sides: tuple[str, ...] = ()


@dataclass(frozen=True)
class FaceFit:
    """How an object's outer sides are located (lengths in metres).

    Attributes:
        k: neighbours of each point's local plane (its normal and its offset from it).
        max_offset: a point farther from its neighbours' plane than this share of its k-th
            neighbour distance is a stray (floating photo points); smooth surfaces, flat or
            curved, sparse or dense, stay well below it.
        window_m: depth of the outer slab searched for the edge (deeper than strays float).
        bin_m: bin of the depth histograms.
        edge_share: the edge is in the outermost bin of the slab holding at least this share of
            a typical bin's (the 75th percentile of the bins holding points) points (isolated
            strays and small attached blobs hold fewer) ...
        min_edge_points: ... and at least this many.
        nth: ... at its nth outermost point (one noisy point does not set it).
        face_depth_m: how far inside the edge a face, or a rounded cap, is looked for.
        cap_rms_m: a cap's points lie within this (rms) of their fitted quadratic surface.
        normal_cos: a face point's normal is within acos(normal_cos) of the axis.
        face_share: a face is the outermost bin of face points holding at least this share of
            the fullest such bin (so a few strays with aligned normals are not a face).
        min_face_points: fewer face points than this: no face.
        flat_m: a face's points (10th to 90th percentile of their depth) lie within this of
            the plane fitted to them, ...
        side_flat_m: ``flat_m`` of the four upright sides: a photo cloud's points on an
            upright face spread deeper (the matching windows near its top edge straddle the
            top and the face), and a fused face holds the scan's points and the photos' a
            millimetre or two apart; a top keeps ``flat_m``, which tells a rounded head from
            a flat top.
        max_lean: ... which leans at most this much (depth per metre across; a steeper fit
            is taken square); a rounded top (its points' normals also near the axis) lies on
            no plane and is a cap or an edge.
        max_gap_m: points beyond an empty stretch this deep outside the slab's fullest bin
            are strays, not the side.
    """

    k: int = 16
    max_offset: float = 0.2
    window_m: float = 0.1
    bin_m: float = 0.005
    edge_share: float = 0.1
    min_edge_points: int = 2
    nth: int = 3
    face_depth_m: float = 0.03
    cap_rms_m: float = 0.005
    normal_cos: float = 0.9
    face_share: float = 0.2
    min_face_points: int = 10
    flat_m: float = 0.008
    side_flat_m: float = 0.010
    max_lean: float = 0.25
    max_gap_m: float = 0.015


def local_planes(xyz: ArrayLike, k: int = 16) -> tuple[F64, F64]:
    """Each point's local plane from its ``k`` nearest neighbours (itself included).

    Returns:
        normals: (N, 3) unit normals (sign arbitrary).
        offset: (N,) the point's distance from the plane through its neighbours' centroid,
            divided by its k-th neighbour distance (0 on a smooth surface, large for a point
            floating off one).
    """
    from scipy.spatial import cKDTree

    p = np.asarray(xyz, dtype=np.float64)
    k = min(k, len(p))
    dist, nn = cKDTree(p).query(p, k)
    nb = p[nn]
    mu = nb.mean(axis=1)
    d = nb - mu[:, None]
    _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", d, d))
    normals = vecs[:, :, 0]
    off = np.abs(np.einsum("ni,ni->n", p - mu, normals))
    return normals, off / np.maximum(dist[:, -1], 1e-12)


def floor_height(
    z: ArrayLike, *, bin_m: float = 0.01, min_share: float = 0.02, min_points: int = 20
) -> float:
    """Height of the support plane under an object, from the heights ``z`` of the horizontal
    surface points of a clipped cloud (floor, object tops): the lowest ``bin_m`` layer that
    holds at least ``min_share`` of them (and ``min_points``), refined to the median height of
    the points within one bin of it. Unlike the densest layer, this is the floor even where a
    large flat top holds more points than the visible floor around it.

    Raises:
        ValueError: no layer holds enough points.
    """
    zz = np.asarray(z, dtype=np.float64)
    if len(zz) == 0:
        raise ValueError("no horizontal surface points: no floor")
    counts, edges = np.histogram(zz, bins=np.arange(zz.min(), zz.max() + 2 * bin_m, bin_m))
    full = np.flatnonzero(counts >= max(min_points, min_share * len(zz)))
    if len(full) == 0:
        raise ValueError(f"no horizontal layer holds {min_points} points: no floor")
    peak = 0.5 * (edges[full[0]] + edges[full[0] + 1])
    return float(np.median(zz[np.abs(zz - peak) <= bin_m]))


def _outer_bin(
    x: F64, lo: float, hi: float, bin_m: float, threshold: float
) -> tuple[float, float] | None:
    """The outermost bin of ``x`` in [lo, hi) holding at least ``threshold`` points."""
    counts, edges = np.histogram(x, bins=np.arange(lo, hi + bin_m, bin_m))
    full = np.flatnonzero(counts >= max(threshold, 1.0))
    return None if len(full) == 0 else (float(edges[full[-1]]), float(edges[full[-1] + 1]))


def _attached(x: F64, lo: float, hi: float, bin_m: float, max_gap_m: float) -> F64:
    """The values of ``x`` (an outer slab, in [lo, hi)) up to the first empty stretch of at
    least ``max_gap_m`` outwards of its fullest bin: points beyond such a gap float off the
    surface (a few strays centimetres outside a face), however many bins they fill."""
    counts, edges = np.histogram(x, bins=np.arange(lo, hi + bin_m, bin_m))
    if len(counts) == 0 or counts.max() == 0:
        return x
    gap_bins = max(1, round(max_gap_m / bin_m))
    run = 0
    for j in range(int(np.argmax(counts)) + 1, len(counts)):
        run = run + 1 if counts[j] == 0 else 0
        if run >= gap_bins:
            return x[x < edges[j - run + 1]]
    return x


def _flat(x: F64, lateral: F64, flat_m: float, max_lean: float) -> bool:
    """Whether face points at depths ``x`` ((M, 2) ``lateral`` coordinates) lie on a plane:
    within ``flat_m`` (10th to 90th percentile) of the plane fitted to them, which may lean
    at most ``max_lean`` (depth per metre across) from square to the axis. The lean takes up a
    yaw error of the box and a face's photo points that stand out toward its top edge (the
    matching windows there straddle the top and the face); a rounded top's points lie on no
    plane, whatever its lean."""
    if len(x) < 3:
        return False
    design = np.column_stack([np.ones_like(x), lateral - lateral.mean(axis=0)])
    coef, *_ = np.linalg.lstsq(design, x, rcond=None)
    if np.any(np.abs(coef[1:]) > max_lean):
        coef[1:] = 0.0
        coef[0] = np.mean(x)
    res = x - design @ coef
    return bool(np.percentile(res, 90) - np.percentile(res, 10) <= flat_m)


def _cap_apex(lateral: F64, x: F64, max_rms_m: float) -> float | None:
    """The outermost point of a rounded cap: the maximum of the quadratic surface
    x = f(lateral) fitted to the cap's points ((M, 2) lateral coordinates, (M,) depths), or
    None where the points are no smooth cap (a poor fit, not convex outwards, or the apex off
    the points' extent), e.g. the band of a flat surface running up to an unseen face."""
    if len(x) < 12:
        return None
    c0 = lateral.mean(axis=0)
    a, b = (lateral - c0).T
    design = np.column_stack([np.ones_like(a), a, b, a * a, a * b, b * b])
    coef, *_ = np.linalg.lstsq(design, x, rcond=None)
    if np.sqrt(np.mean((design @ coef - x) ** 2)) > max_rms_m:
        return None
    hessian = np.array([[2 * coef[3], coef[4]], [coef[4], 2 * coef[5]]])
    if np.linalg.eigvalsh(hessian).max() >= 0:
        return None
    grad = coef[1:3]
    at = np.linalg.solve(hessian, -grad)
    if np.any(at + c0 < lateral.min(axis=0)) or np.any(at + c0 > lateral.max(axis=0)):
        return None
    return float(coef[0] + grad @ at + 0.5 * at @ hessian @ at)


def outer_side(
    x: ArrayLike, along: ArrayLike, lateral: ArrayLike, fit: FaceFit | None = None
) -> tuple[float, str]:
    """Where an object's outer side lies along one axis, from its surface points.

    First the edge: the outermost bin of the outer slab holding a share of a typical bin's
    points (isolated strays and small attached blobs hold fewer), at its nth outermost point.
    Near that edge, a face: the outermost flat cluster of points whose normals run along the
    axis; its median is the side. Without one, a rounded side (a head's top) is the apex of
    the quadratic cap fitted to its outer points (the scan's rows seldom hit the very apex),
    and any other side (a face unseen) the edge itself.

    Args:
        x: (N,) the points' coordinates along the axis, positive outwards (strays removed).
        along: (N,) |normal · axis| of each point.
        lateral: (N, 2) their coordinates across the axis.
        fit: the parameters (defaults: :class:`FaceFit`).

    Returns:
        The side's coordinate and how it was found: ``"face"``, ``"cap"`` or ``"edge"``.
    """
    f = fit or FaceFit()
    xs = np.asarray(x, dtype=np.float64)
    nx = np.asarray(along, dtype=np.float64)
    top = float(np.sort(xs)[-min(f.nth, len(xs))])
    lo, hi = top - f.window_m, top + 2 * f.bin_m
    slab = _attached(xs[xs >= lo], lo, hi, f.bin_m, f.max_gap_m)
    counts, _ = np.histogram(slab, bins=np.arange(lo, hi + f.bin_m, f.bin_m))
    # A typical bin of the surface: among the bins that hold points (the empty ones between a
    # face and a few strays floating centimetres outside it would make 1–2 points typical).
    typical = float(np.percentile(counts[counts > 0], 75))
    b = _outer_bin(slab, lo, hi, f.bin_m, max(f.min_edge_points, f.edge_share * typical))
    inside = np.sort(slab[slab <= b[1]]) if b is not None else np.sort(slab)
    edge = float(inside[-min(f.nth, len(inside))])
    lo, hi = edge - f.face_depth_m, edge + 2 * f.bin_m
    lat = np.asarray(lateral, dtype=np.float64)
    on_face = (nx >= f.normal_cos) & (xs >= lo) & (xs <= hi)
    face = xs[on_face]
    if len(face) >= f.min_face_points:
        counts, _ = np.histogram(face, bins=np.arange(lo, hi + f.bin_m, f.bin_m))
        b = _outer_bin(face, lo, hi, f.bin_m, max(f.min_face_points, f.face_share * counts.max()))
        if b is not None:
            close = np.abs(face - 0.5 * (b[0] + b[1])) <= 2 * f.bin_m
            near = face[close]
            if _flat(near, lat[on_face][close], f.flat_m, f.max_lean):
                return float(np.median(near)), "face"
    cap = (xs >= edge - f.face_depth_m) & (xs <= edge)
    apex = _cap_apex(np.asarray(lateral, dtype=np.float64)[cap], xs[cap], f.cap_rms_m)
    if apex is not None and abs(apex - edge) <= f.face_depth_m:
        return apex, "cap"
    return edge, "edge"


def face_yaw(
    xyz: ArrayLike,
    normals: ArrayLike,
    yaw_deg: float,
    *,
    span_deg: float = 0.5,
    step_deg: float = 0.01,
    bin_m: float = 0.002,
    normal_cos: float = 0.9,
) -> float:
    """The yaw within ``span_deg`` of ``yaw_deg`` (whose first axis is the length) at which
    the object's long faces are thinnest: the points whose normals (N, 3) run along the width
    axis, histogrammed across their faces at ``bin_m``, hold the largest sum of squared bin
    counts. The long faces are the ones a yaw error blurs most (0.2° across 6 m: 2 cm), and
    the smallest footprint box, set by a few outermost points, leans toward them by that much
    on a 6 m plinth; the faces' thousands of points do not. Returns ``yaw_deg`` where the long
    faces hold fewer than 100 points."""
    p = np.asarray(xyz, dtype=np.float64)[:, :2]
    n = np.asarray(normals, dtype=np.float64)[:, :2]
    a0 = np.radians(yaw_deg)
    width_axis = np.array([-np.sin(a0), np.cos(a0)])
    face = p[np.abs(n @ width_axis) >= normal_cos]
    if len(face) < 100:
        return yaw_deg
    face = face - face.mean(axis=0)
    best, best_score = yaw_deg, -1.0
    for d in np.arange(-span_deg, span_deg + 1e-9, step_deg):
        a = a0 + np.radians(d)
        across = -face[:, 0] * np.sin(a) + face[:, 1] * np.cos(a)
        counts = np.bincount(np.floor((across - across.min()) / bin_m).astype(np.int64))
        score = float(np.sum(counts.astype(np.float64) ** 2))
        if score > best_score:
            best, best_score = float(yaw_deg + d), score
    return best % 180.0


def _largest_component(
    q: F64, cell_m: float, background: NDArray[np.bool_] | None = None
) -> NDArray[np.bool_]:
    """The points of ``q`` in the largest group of occupied ``cell_m`` cells connected through
    faces, edges or corners; groups holding a ``background`` point are passed over unless
    every group does."""
    from scipy import ndimage

    cells = np.floor((q - q.min(axis=0)) / cell_m).astype(np.int64)
    grid = np.zeros(tuple(cells.max(axis=0) + 1), dtype=bool)
    grid[tuple(cells.T)] = True
    labels, n = ndimage.label(grid, structure=np.ones((3, 3, 3), dtype=bool))
    point_label = labels[tuple(cells.T)]
    sizes = np.bincount(point_label, minlength=n + 1).astype(np.float64)
    sizes[0] = -1.0
    if background is not None and background.any():
        touched = np.unique(point_label[background])
        if len(touched) < n:
            sizes[touched] = -1.0
    return np.asarray(point_label == int(np.argmax(sizes)))


def standing_object(
    xyz: ArrayLike,
    *,
    floor_tol_m: float = 0.02,
    cell_m: float = 0.05,
    fit: FaceFit | None = None,
    background: ArrayLike | None = None,
) -> StandingObject:
    """Segment and measure the object of a clipped cloud (an object and some floor around it).

    The floor is the support plane (:func:`floor_height` of the horizontal surface points);
    the object is the largest group of points more than ``floor_tol_m`` above it connected
    through occupied cells of ``cell_m`` — but for groups holding a ``background`` point ((N,)
    bool, e.g. the points at the bounds of a crop around the object: a wall or a neighbour the
    crop cut, never the object wholly inside it) unless every group holds one; its yaw is
    that of its smallest footprint box, refined to where its side faces are thinnest
    (:func:`face_yaw`). Each of its four sides and its top is then located by
    :func:`outer_side` on the points that lie on a surface (strays floating off one removed,
    see :class:`FaceFit`): a face seen by the points gives its median, a rounded side its fitted
    apex, an unseen side its outermost well-populated points. The height runs from the floor
    plane, so the slab hidden in the floor tolerance is not lost.

    Raises:
        ValueError: no floor, or fewer than 3 points above it.
    """
    f = fit or FaceFit()
    p = np.asarray(xyz, dtype=np.float64)
    if len(p) < 3:
        raise ValueError(f"a standing object needs at least 3 points, got {len(p)}")
    normals, offset = local_planes(p, f.k)
    surface = offset <= f.max_offset
    floor_z = floor_height(p[surface & (np.abs(normals[:, 2]) >= f.normal_cos), 2])
    above = np.flatnonzero(p[:, 2] > floor_z + floor_tol_m)
    if len(above) < 3:
        raise ValueError("fewer than 3 points above the floor: no standing object")
    mask = np.zeros(len(p), dtype=bool)
    bg = None if background is None else np.asarray(background, dtype=bool)[above]
    mask[above[_largest_component(p[above], cell_m, bg)]] = True
    keep = mask & surface
    yaw_deg = face_yaw(p[keep], normals[keep], oriented_box(p[mask], trim=0.001).yaw_deg)
    q, n = p[keep], normals[keep]
    a = np.radians(yaw_deg)
    axes = np.array([[np.cos(a), np.sin(a), 0.0], [-np.sin(a), np.cos(a), 0.0], [0, 0, 1.0]])
    coords, along = q @ axes.T, np.abs(n @ axes.T)
    across = ((1, 2), (0, 2), (0, 1))
    upright = replace(f, flat_m=f.side_flat_m)
    found = [
        outer_side(sign * coords[:, i], along[:, i], coords[:, across[i]], upright)
        for i in (0, 1)
        for sign in (1.0, -1.0)
    ]
    top, top_kind = outer_side(coords[:, 2], along[:, 2], coords[:, :2], f)
    (u1, _), (u0, _), (v1, _), (v0, _) = found
    u0, v0 = -u0, -v0
    uc, vc = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
    centre = np.array([uc * axes[0, 0] + vc * axes[1, 0], uc * axes[0, 1] + vc * axes[1, 1], 0.0])
    centre[2] = 0.5 * (top + floor_z)
    extents = np.array([u1 - u0, v1 - v0, top - floor_z])
    sides = (*(kind for _, kind in found), top_kind)
    return StandingObject(mask, floor_z, OrientedBox(centre, yaw_deg, extents), sides)
