"""The challenge step: the fine chain's result against rival alignments.

Rivals are the coarse step's runner-ups, turns of the winner about the source's principal
axes and about the target's wall and floor normals (the alignments a near-symmetric object or
a room confuses with the right one; each turn also slid onto the target's surfaces) and slides
of the winner by the periods of repeated structure (rooms or bays in a row). All are scored on
the target around them (:func:`challenge_target`), refined quickly on a subset and ranked by
:func:`rival_score`; a rival that fits better takes over (and has its own rivals tried), and
the best rival that ends elsewhere is refined fully and compared by the structure-weighted
fitness. What it finds goes into the ``restart`` record that the checks judge (an ambiguous
alignment is refused).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fusion.registration.base import build_registrator
from fusion.registration.classical.icp import IcpPointToPoint
from fusion.registration.config import RegistrationConfig
from fusion.registration.prepared import (
    Prepared,
    PreparedCloud,
    box_mask,
    fine_chain,
    fitness_of,
    focused_subset,
    inside_focus,
    prepare_cloud,
)
from fusion.registration.preprocess import nn_distances, subsample
from fusion.types import F64, RegistrationResult, Sim3

log = logging.getLogger(__name__)


@dataclass
class Challenge:
    """What the challenge decided.

    Attributes:
        T: the winning alignment (centred frames).
        start_scale: the scale the winner's fine chain started from (the scale check compares
            with it).
        restart: the best distinct rival (fitness, share of the winner's, rotation and scale
            away), or None.
        rival_T: that rival's alignment (centred frames), or None.
        steps: its step records.
    """

    T: Sim3
    start_scale: float
    restart: dict[str, Any] | None = None
    rival_T: Sim3 | None = None
    steps: list[dict[str, Any]] = field(default_factory=list)


@dataclass(frozen=True)
class Try:
    """One alignment tried: its quick fitness, the transform, the scale it started from."""

    fitness: float
    T: Sim3
    start_scale: float


def structure_weights(xyz: F64, neighbours: int = 16) -> F64:
    """(N,) weight of each of the (N, 3) points: the surface variation λ₃ / (λ₁ + λ₂ + λ₃) of
    its ``neighbours`` nearest points (0 on a plane, 1/3 for isotropic scatter).

    Planes (floors, walls) fit equally well under many wrong alignments; corners, edges and
    curved detail do not, so scores weighted by this tell an alignment from its twins."""
    from fusion.metrics.covariance import eigen_features

    k = max(3, min(neighbours, len(xyz)))
    return np.nan_to_num(eigen_features(xyz, k)["surface_variation"], nan=0.0)


_MIN_FOCUS_POINTS = 50
"""Source points the focus must hold for :func:`rival_weights` to use it."""


def rival_weights(xyz: F64, focus: tuple[F64, float] | None) -> F64:
    """(N, K) weights rivals are compared by, one column per score (:func:`weighted_share`
    takes the lowest): :func:`structure_weights`, and with a ``focus`` (centre, radius) of
    the photographed object (centred source frame) the same inside it only. A room's
    half-turned twin fits the room's walls and corners as well as the right alignment does
    but not the object the cameras looked at; a turned, rescaled twin of the object fits the
    object but not the room. The right alignment fits both."""
    weights = structure_weights(xyz)[:, None]
    if focus is None:
        return weights
    inside = inside_focus(xyz, focus)
    if inside.sum() < _MIN_FOCUS_POINTS:
        return weights
    return np.concatenate([weights, weights * inside[:, None]], axis=1)


def weighted_share(weights: F64, inside: np.ndarray) -> float:
    """The lowest, over the columns of (N,) or (N, K) ``weights``, of the share of the weight
    on the points ``inside``."""
    w = weights.reshape(len(weights), -1)
    shares = np.sum(w * inside[:, None], axis=0) / np.maximum(np.sum(w, axis=0), 1e-300)
    return float(np.min(shares))


def tight_fitness(
    ps: PreparedCloud, pt: PreparedCloud, T: Sim3, cfg: RegistrationConfig, weights: F64
) -> float:
    """Share of the source's structure (``weights``) within ``checks.rival_distance``
    resolutions of the target: a stricter score that separates an alignment from its
    near-symmetric twin."""
    _, _, residuals, resolution = fitness_of(ps, pt, T, cfg)
    return weighted_share(weights, residuals <= cfg.checks.rival_distance * resolution)


def rival_score(
    ps: PreparedCloud, pt: PreparedCloud, T: Sim3, cfg: RegistrationConfig, weights: F64
) -> float:
    """The score a restart is ranked by: its fitness × its structure-weighted fitness
    (:func:`tight_fitness`). Either alone prefers some wrong alignment: the fitness one that
    puts the floor on the ceiling, the structure-weighted one that fits the edges and leaves
    a wall off the target; the right one has both."""
    fitness, _, residuals, resolution = fitness_of(ps, pt, T, cfg)
    return fitness * weighted_share(weights, residuals <= cfg.checks.rival_distance * resolution)


def flips(
    source_in_target: F64, T: Sim3, angles_deg: list[float], axes: F64 | None = None
) -> list[Sim3]:
    """``T`` followed by a turn by each of ``angles_deg`` about each of the (3, 3) ``axes``
    (columns; default: the principal axes of the mapped source) through the mapped source's
    centroid: the alignments a near-symmetric object confuses with the right one."""
    from scipy.spatial.transform import Rotation

    c = source_in_target.mean(axis=0)
    V = np.linalg.eigh(np.cov((source_in_target - c).T))[1] if axes is None else axes
    out = []
    for i in range(3):
        for angle in angles_deg:
            R = Rotation.from_rotvec(np.radians(angle) * V[:, i]).as_matrix()
            out.append(Sim3(1.0, R, c - R @ c) @ T)
    return out


def distinct(a: Sim3, b: Sim3, min_shift: float = np.inf) -> bool:
    """Whether two alignments (centred frames) differ by more than 2°, 2 % in scale, or
    ``min_shift`` (target units) at the source's centre."""
    return (
        (a.inverse() @ b).rotation_angle_deg() > 2.0
        or abs(np.log(a.scale / b.scale)) > 0.02
        or float(np.linalg.norm(a.t - b.t)) > min_shift
    )


def structure_axes(pt: PreparedCloud, radius: float) -> F64:
    """(3, 3) the target's dominant surface-normal directions as columns (eigenvectors of the
    normals' scatter, strongest first): the axes of a building's walls and floors."""
    n = pt.normals(radius)
    lam, V = np.linalg.eigh(n.T @ n)
    return np.asarray(V[:, np.argsort(-lam)])


def lag_distances(moved: F64, pt: PreparedCloud, axis: F64, lags: F64, reach: float) -> F64:
    """(K, N) distance to the target of each of the N mapped source points ``moved`` slid by
    each of the K ``lags`` (target units) along ``axis`` (inf beyond ``reach``)."""
    shifted = (moved[None, :, :] + lags[:, None, None] * axis[None, None, :]).reshape(-1, 3)
    return nn_distances(shifted, pt.tree, reach).reshape(len(lags), -1)


def slide_profile(moved: F64, pt: PreparedCloud, axis: F64, lags: F64, reach: float) -> F64:
    """(K,) share of the mapped source points ``moved`` within ``reach`` of the target when
    slid by each of ``lags`` (target units) along ``axis``."""
    return np.asarray(np.isfinite(lag_distances(moved, pt, axis, lags, reach)).mean(axis=1))


_LAG_BLOCK = 8
"""Consecutive lags bounded together by :func:`bounded_profile`."""


def bounded_profile(
    moved: F64,
    pt: PreparedCloud,
    axis: F64,
    lags: F64,
    reach: float,
    least: Callable[[F64], float],
) -> F64:
    """(K,) :func:`slide_profile` at the ``lags`` (ascending) where it may reach ``least``,
    -inf where it cannot.

    A point's distance to the target changes by at most the slide, so its distance ``d`` at
    the centre of a block of ``_LAG_BLOCK`` lags decides it at every lag of the block that
    lies closer to the centre than ``|d - reach|`` (within reach, or not), and the share
    within ``reach`` + the block's half-span at the centre bounds the profile over the
    block. The blocks of the highest bound and of the lag nearest zero are evaluated first;
    ``least`` of that partial profile (-inf elsewhere) is the value of interest, and only
    the blocks whose bound reaches it are evaluated too, each querying only the points its
    centre left undecided. The maximum and every value at or above ``least`` (so the peaks
    there) are those of the whole profile, at a fraction of its queries."""
    first = np.arange(0, len(lags), _LAG_BLOCK)
    last = np.minimum(first + _LAG_BLOCK, len(lags)) - 1
    centres = 0.5 * (lags[first] + lags[last])
    half_span = float(np.max(lags[last] - lags[first])) / 2.0
    d_centre = lag_distances(moved, pt, axis, centres, (reach + half_span) * (1.0 + 1e-9))
    bound = np.isfinite(d_centre).mean(axis=1)
    prof = np.full(len(lags), -np.inf)

    def fill(blocks: np.ndarray) -> None:
        for b in blocks:
            idx = np.arange(int(first[b]), int(last[b]) + 1)
            prof[idx] = decided_profile(moved, pt, axis, lags[idx], reach, centres[b], d_centre[b])

    seen = np.unique([int(np.argmax(bound)), int(np.argmin(np.abs(lags))) // _LAG_BLOCK])
    fill(seen)
    fill(np.setdiff1d(np.flatnonzero(bound >= least(prof)), seen))
    return prof


def decided_profile(
    moved: F64, pt: PreparedCloud, axis: F64, lags: F64, reach: float, centre: float, d: F64
) -> F64:
    """:func:`slide_profile` at ``lags`` near the lag ``centre``, where the (N,) distances
    ``d`` of the points were measured (inf: beyond any of ``lags``' reach): only the points
    the slide from the centre leaves undecided are queried (a margin keeps round-off out)."""
    step = np.abs(lags - centre)[:, None]
    margin = 1e-9 * reach
    near = d[None, :] + step < reach - margin
    unsure = ~near & (d[None, :] - step <= reach + margin)
    k, i = np.nonzero(unsure)
    shifted = moved[i] + lags[k, None] * axis[None, :]
    near[k, i] = np.isfinite(nn_distances(shifted, pt.tree, reach))
    return np.asarray(near.mean(axis=1))


def slides(
    ps_sub: PreparedCloud, pt: PreparedCloud, T: Sim3, cfg: RegistrationConfig, resolution: float
) -> list[Sim3]:
    """``T`` slid along each structure axis of the target by the periods of its repeated
    structure: the peaks of the overlap profile (:func:`slide_profile`) at least
    ``checks.slide_share`` as high as at the winner and at least ``checks.rival_shift``
    resolutions away (the two highest per axis)."""
    moved = T.apply(subsample(ps_sub.xyz, 300, 0))
    extent = float(np.max(np.ptp(moved, axis=0)))
    step = resolution
    lags = np.arange(-extent, extent + step, step)
    reach = cfg.checks.inlier_distance * resolution
    zero = int(np.argmin(np.abs(lags)))
    out = []
    for axis in structure_axes(pt, 3.0 * resolution).T:
        prof = bounded_profile(
            moved, pt, axis, lags, reach, lambda p: cfg.checks.slide_share * float(p[zero])
        )
        at_zero = float(prof[zero])
        peak = (prof >= np.roll(prof, 1)) & (prof >= np.roll(prof, -1))
        peak &= (prof >= cfg.checks.slide_share * at_zero) & (
            np.abs(lags) >= cfg.checks.rival_shift * resolution
        )
        for k in np.flatnonzero(peak)[np.argsort(-prof[peak])][:2]:
            out.append(Sim3(1.0, np.eye(3), lags[k] * axis) @ T)
    return out


def settled(
    ps_sub: PreparedCloud, pt: PreparedCloud, T: Sim3, cfg: RegistrationConfig, resolution: float
) -> Sim3:
    """``T`` slid along each structure axis of the target in turn to the peak of the overlap
    profile (:func:`slide_profile`): a turned start whose surfaces lie parallel to the
    target's but a storey or a wall away (a room turned upside down about the wrong centre
    puts its floor a metre from the floor) is brought onto them before it is refined."""
    moved = T.apply(subsample(ps_sub.xyz, 300, 0))
    extent = float(np.max(np.ptp(moved, axis=0)))
    lags = np.arange(-extent, extent + resolution, resolution)
    reach = cfg.checks.inlier_distance * resolution
    offset = np.zeros(3)
    for axis in structure_axes(pt, 3.0 * resolution).T:
        prof = bounded_profile(moved + offset, pt, axis, lags, reach, np.max)
        offset = offset + lags[int(np.argmax(prof))] * axis
    return Sim3(1.0, np.eye(3), offset) @ T


def rival_starts(
    ps: PreparedCloud,
    pt: PreparedCloud,
    T_best: Sim3,
    coarse: RegistrationResult | None,
    cfg: RegistrationConfig,
) -> list[Sim3]:
    """The coarse step's distinct runner-ups (up to ``checks.restarts``), the turns of the
    winner about the source's principal axes (``checks.flip_restarts``) as they are and
    :func:`settled` onto the target's surfaces, its turns about the target's structure axes
    settled, and its slides by the periods of repeated
    structure (``checks.slide_restarts``)."""
    starts: list[Sim3] = []
    if cfg.checks.slide_restarts:
        starts += slides(ps, pt, T_best, cfg, max(pt.voxel, T_best.scale * ps.voxel))
    if coarse is not None:
        for alt in coarse.diagnostics.get("alternatives", [])[: cfg.checks.restarts]:
            starts.append(Sim3.from_matrix(np.asarray(alt["matrix"])))
    if cfg.checks.flip_restarts:
        resolution = max(pt.voxel, T_best.scale * ps.voxel)
        moved, angles = T_best.apply(ps.xyz), cfg.checks.flip_angles_deg
        turned = flips(moved, T_best, angles)
        # turns about the walls' and floor's normals, settled onto the surfaces: a room
        # upside down, its floor on the ceiling
        walls = flips(moved, T_best, angles, structure_axes(pt, 3.0 * resolution))
        # On two threads: each start's profiles are small KD-tree queries (one thread each),
        # which release the GIL.
        with ThreadPoolExecutor(max_workers=2) as pool:
            starts += turned + list(
                pool.map(lambda T: settled(ps, pt, T, cfg, resolution), turned + walls)
            )
    if cfg.hints.source_up is not None:
        # The source is levelled by its cameras' gravity: only starts that keep it upright
        # are alignments it may have (a room on its side or upside down is not a rival).
        most = np.radians(cfg.checks.max_tilt_deg)
        starts = [T for T in starts if T.R[2, 2] / T.scale >= np.cos(most)]
    return starts


def quick_config(cfg: RegistrationConfig) -> RegistrationConfig:
    """The chain of a quick restart: its first fine step, at most ``restart_iterations``."""
    first = cfg.fine[:1]
    if first and "max_iterations" in type(first[0]).model_fields:
        limit = min(int(first[0].model_dump()["max_iterations"]), cfg.checks.restart_iterations)
        first = [first[0].model_copy(update={"max_iterations": limit})]
    return cfg.model_copy(update={"fine": first})


def screen(
    ps_sub: PreparedCloud,
    pt: PreparedCloud,
    T_best: Sim3,
    starts: list[Sim3],
    reach: float,
    least_share: float,
) -> list[tuple[int, Sim3]]:
    """The starts (index, T) whose share of ``ps_sub`` within ``reach`` of the target is at
    least ``least_share`` × the winner's (the others cannot end better than it)."""
    moved = np.concatenate([T.apply(ps_sub.xyz) for T in [T_best, *starts]])  # one query
    near = np.isfinite(nn_distances(moved, pt.tree, reach)).reshape(len(starts) + 1, -1)
    overlaps = near.mean(axis=1)
    least = least_share * overlaps[0]
    return [(k, T0) for k, T0 in enumerate(starts) if overlaps[k + 1] >= least]


def restarts(
    ps_sub: PreparedCloud,
    pt: PreparedCloud,
    T_best: Sim3,
    starts: list[Sim3],
    cfg: RegistrationConfig,
    seed: int,
    weights: F64,
) -> list[Try]:
    """The quick chain (:func:`quick_config`) from each of ``starts`` that passes the
    :func:`screen`, on the source subset ``ps_sub``, each scored by its ``weights``-weighted
    fitness × fitness (:func:`rival_score`)."""
    reach = 4.0 * cfg.checks.inlier_distance * max(pt.voxel, T_best.scale * ps_sub.voxel)
    kept = screen(ps_sub, pt, T_best, starts, reach, cfg.checks.restart_screen)
    if not kept:
        return []
    sub = quick_config(cfg)
    reg = build_registrator(sub.fine[0]) if sub.fine else None
    if isinstance(reg, IcpPointToPoint):
        # All starts at once (one KD-tree query per iteration for all of them).
        jobs = [(T0, max(pt.voxel, T0.scale * ps_sub.voxel)) for _, T0 in kept]
        ends = reg.refine_many(ps_sub.xyz, pt.xyz, pt.tree, jobs)
        refined = [(T0, r.T_target_source) for (_, T0), r in zip(kept, ends, strict=True)]
    else:

        def refine(job: tuple[int, Sim3]) -> tuple[Sim3, Sim3]:
            k, T0 = job
            return T0, fine_chain(ps_sub, pt, T0, sub, seed + 100 + k)[0]

        # Independent restarts on two threads (the KD-tree queries release the GIL).
        with ThreadPoolExecutor(max_workers=2) as pool:
            refined = list(pool.map(refine, kept))
    # A restart whose scale ran away (a cloud shrunk to a point lies on any surface) is no
    # rival: the scale check would refuse it.
    limit = np.log(cfg.checks.max_fine_scale_change)
    return [
        Try(rival_score(ps_sub, pt, T_r, cfg, weights), T_r, T0.scale)
        for T0, T_r in refined
        if abs(np.log(T_r.scale / T0.scale)) <= limit
    ]


def refine_rival(
    ps: PreparedCloud,
    ps_sub: PreparedCloud,
    pt: PreparedCloud,
    winner: Try,
    rival: Try,
    cfg: RegistrationConfig,
    seed: int,
    weights: F64,
) -> tuple[Try, Try]:
    """The whole chain from ``rival`` on the subset, then winner and rival compared by
    :func:`rival_score`; a rival that wins is finished on every source point ``ps``.
    Returns (winner, loser), their fitness the structure-weighted one (the ambiguity check
    compares those: a loser that fits the edges as well is a twin, whatever its planes)."""
    T_r, _ = fine_chain(ps_sub, pt, rival.T, cfg, seed + 200)
    best = Try(tight_fitness(ps_sub, pt, winner.T, cfg, weights), winner.T, winner.start_scale)
    other = Try(tight_fitness(ps_sub, pt, T_r, cfg, weights), T_r, rival.start_scale)
    if abs(np.log(T_r.scale / rival.T.scale)) > np.log(cfg.checks.max_fine_scale_change):
        return best, Try(0.0, T_r, rival.start_scale)  # its scale ran away: no rival
    if not scale_kept(other, cfg, winner.T.scale) or rival_score(
        ps_sub, pt, T_r, cfg, weights
    ) <= rival_score(ps_sub, pt, winner.T, cfg, weights):
        return best, other
    log.info("the refined rival fits better (%.3f > %.3f); taking it", other.fitness, best.fitness)
    T_all, _ = fine_chain(ps, pt, T_r, cfg, seed + 300, first_points=cfg.fine_first_points)
    return Try(other.fitness, T_all, other.start_scale), best


def challenge_target(
    prep: Prepared,
    T: Sim3,
    coarse: RegistrationResult | None,
    ps_sub: PreparedCloud,
    cfg: RegistrationConfig,
    seed: int,
) -> PreparedCloud:
    """The prepared target the winner ``T`` and its rivals are scored on.

    A rival scored on a target prepared only near the winner (:func:`focus_target`) loses
    the points that it maps outside that crop, and a slide by one bay then looks worse than
    it is. So when the target was focused and the rivals' region (the winner's box grown by
    the source's extent, where slides go, and the boxes of the coarse runner-ups) reaches
    outside the focus box, the target inside that region is prepared again (at most twice
    ``max_target_points``)."""
    if prep.focus is None:
        return prep.pt
    boxes = [T.apply(ps_sub.xyz)]
    if coarse is not None:
        for alt in coarse.diagnostics.get("alternatives", [])[: cfg.checks.restarts]:
            boxes.append(Sim3.from_matrix(np.asarray(alt["matrix"])).apply(ps_sub.xyz))
    extent = float(np.max(np.ptp(boxes[0], axis=0)))
    margin = 0.15 * float(np.linalg.norm(np.ptp(boxes[0], axis=0)))
    lo = np.min([b.min(axis=0) for b in boxes], axis=0) - margin
    hi = np.max([b.max(axis=0) for b in boxes], axis=0) + margin
    lo = np.minimum(lo, boxes[0].min(axis=0) - extent - margin)
    hi = np.maximum(hi, boxes[0].max(axis=0) + extent + margin)
    if np.all(lo >= prep.focus[0]) and np.all(hi <= prep.focus[1]):
        return prep.pt
    near = prep.target_centred[box_mask(prep.target_centred, lo, hi)]
    return prepare_cloud(near, cfg.preprocess, 2 * cfg.preprocess.max_target_points, seed)


def scale_kept(t: Try, cfg: RegistrationConfig, winner_scale: float) -> bool:
    """Whether ``t``'s scale is within ``checks.max_fine_scale_change`` of its start's and of
    ``winner_scale``."""
    most = np.log(cfg.checks.max_fine_scale_change)
    return bool(
        abs(np.log(t.T.scale / t.start_scale)) <= most
        and abs(np.log(t.T.scale / winner_scale)) <= most
    )


def kept_scale(tries: list[Try], cfg: RegistrationConfig, winner_scale: float) -> list[Try]:
    """The ``tries`` that kept their scale (:func:`scale_kept`)."""
    return [t for t in tries if scale_kept(t, cfg, winner_scale)]


def challenge(
    prep: Prepared,
    T: Sim3,
    coarse: RegistrationResult | None,
    start_scale: float,
    cfg: RegistrationConfig,
    seed: int,
) -> Challenge:
    """Challenge the fine chain's ``T`` (centred frames) by the rivals; see the module."""
    t0 = time.perf_counter()
    ps_sub = focused_subset(prep.ps, cfg.checks.restart_points, seed, prep.source_focus)
    pt = challenge_target(prep, T, coarse, ps_sub, cfg, seed)
    weights = rival_weights(ps_sub.xyz, prep.source_focus)
    mine = Try(rival_score(ps_sub, pt, T, cfg, weights), T, start_scale)
    # Tries are compared at one inlier distance in target units, where a smaller copy of the
    # source always fits better (shrunk far enough, it lies on one patch of floor); so a
    # restart whose scale left its start's or the winner's by more than the fine chain may
    # change it is no rival (on its own it would be refused).
    tries = [
        mine,
        *kept_scale(
            restarts(ps_sub, pt, T, rival_starts(prep.ps, pt, T, coarse, cfg), cfg, seed, weights),
            cfg,
            T.scale,
        ),
    ]
    out = Challenge(T, start_scale)
    if len(tries) == 1:
        return out
    best = max(tries, key=lambda x: x.fitness)
    shift = cfg.checks.rival_shift * max(prep.pt.voxel, T.scale * prep.ps.voxel)
    if best is not mine and distinct(best.T, T, shift):
        # A restart won elsewhere: finish it with the rest of the chain. (One that ends where
        # the chain did only scores higher by the quick step's own criterion.)
        log.info("a restart fits better (%.3f > %.3f); taking it", best.fitness, mine.fitness)
        rest = cfg.model_copy(update={"fine": cfg.fine[1:]})
        T_rest, _ = fine_chain(prep.ps, pt, best.T, rest, seed)
        if abs(np.log(T_rest.scale / best.T.scale)) <= np.log(cfg.checks.max_fine_scale_change):
            out.T, out.start_scale = T_rest, best.start_scale
        else:  # its scale ran away on every point: it is no rival
            tries.remove(best)
            best = max(tries, key=lambda x: x.fitness)
        if out.T is not T:
            # The new winner has its own rivals (its slides by a bay, its turns): try them.
            starts = rival_starts(prep.ps, pt, out.T, None, cfg)
            fresh = restarts(ps_sub, pt, out.T, starts, cfg, seed + 50, weights)
            tries += kept_scale(fresh, cfg, out.T.scale)
            best = max(tries, key=lambda x: x.fitness)
    others = sorted((t for t in tries if distinct(t.T, out.T, shift)), key=lambda x: -x.fitness)
    prep.steps.append({"step": f"restarts ({len(tries) - 1})", "time_s": time.perf_counter() - t0})
    # Rivals are quick restarts (the first fine step, a few iterations), which from a right but
    # distant start (a room turned by half a turn about a point off its centre) rarely reach
    # the finished chain's score: the best few that come within `rival_refine_share` of it
    # are refined by the whole chain before they are compared.
    least = cfg.checks.rival_refine_share * best.fitness
    contenders = [t for t in others if t.fitness >= least][: cfg.checks.rival_refines]
    if not contenders:
        return out
    t0 = time.perf_counter()
    winner = Try(best.fitness, out.T, out.start_scale)
    losers = []
    for rival in contenders:
        winner, loser = refine_rival(prep.ps, ps_sub, pt, winner, rival, cfg, seed, weights)
        losers.append(loser)
    out.T, out.start_scale = winner.T, winner.start_scale
    prep.steps.append(
        {"step": f"rivals refined ({len(contenders)})", "time_s": time.perf_counter() - t0}
    )
    rivals = [t for t in losers if distinct(t.T, winner.T, shift)]
    if rivals:
        loser = max(rivals, key=lambda t: t.fitness)
        c = ps_sub.xyz.mean(axis=0)
        moved = loser.T.apply(c) - winner.T.apply(c)
        out.rival_T = loser.T
        out.restart = {
            "shift": float(np.linalg.norm(loser.T.t - winner.T.t)),
            "shift_along": [float(v) for v in moved / max(float(np.linalg.norm(moved)), 1e-300)],
            "fitness": loser.fitness,
            "share": loser.fitness / max(winner.fitness, 1e-12),
            "rotation_deg": (loser.T.inverse() @ winner.T).rotation_angle_deg(),
            "scale_ratio": loser.T.scale / winner.T.scale,
        }
    return out
