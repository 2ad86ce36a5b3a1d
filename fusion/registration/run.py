"""The registration pipeline: prepare → coarse (scale search) → fine chain → challenge → check.

``register_clouds(source_xyz, target_xyz, config)`` returns a :class:`RegistrationOutcome`
whose ``result.T_target_source`` maps source (photo) coordinates into the target (LiDAR) frame,
or raises :class:`~fusion.errors.RegistrationFailed` with the diagnostics. Each step is a
function of its own (:func:`prepare`, :func:`coarse_step`, :func:`focus_target`,
:func:`fine_chain`, :func:`~fusion.registration.challenge.challenge`, :func:`finish`).
"""

from __future__ import annotations

import logging
import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fusion.errors import ConfigError, RegistrationFailed
from fusion.geometry import estimate_similarity
from fusion.registration.base import build_registrator
from fusion.registration.challenge import (
    Challenge,
    challenge,
    structure_weights,
    weighted_share,
)
from fusion.registration.checks import check_result
from fusion.registration.config import HintsConfig, RegistrationConfig, RoiConfig
from fusion.registration.degeneracy import PoseCovariance, degeneracy_report, pose_covariance
from fusion.registration.prepared import (
    _COUNT_SAMPLE,
    Prepared,
    PreparedCloud,
    fine_chain,
    fitness_of,
    inside_focus,
    near_mask,
    prepare_cloud,
    step_record,
)
from fusion.registration.preprocess import check_points, nn_distances, subsample
from fusion.registration.shadow import seen_share
from fusion.registration.template import BaseRegistrator, Job
from fusion.sfm.gravity import rotation_onto
from fusion.types import F64, RegistrationResult, Sim3

__all__ = ["PreparedCloud", "RegistrationOutcome", "register_clouds"]

log = logging.getLogger(__name__)


@dataclass
class RegistrationOutcome:
    """The accepted result plus what the outputs need.

    Attributes:
        result: the final RegistrationResult (``T_target_source``, fitness, RMSE, ...).
        steps: one dict per step (name, type, time, iterations, fitness, RMSE, scale).
        residuals: (K,) distance of each preprocessed source point to the target, target units
            (inf beyond the inlier distance × 4).
        resolution: the fine resolution in target units (distances in configs are multiples).
        preprocess: per-cloud preprocessing figures.
        covariance: the pose covariance and weak directions (target frame); None when the
            check is off.
    """

    result: RegistrationResult
    steps: list[dict[str, Any]] = field(default_factory=list)
    residuals: F64 = field(default_factory=lambda: np.empty(0))
    resolution: float = 0.0
    preprocess: dict[str, Any] = field(default_factory=dict)
    covariance: PoseCovariance | None = None


def crop_roi(xyz: F64, roi: RoiConfig) -> F64:
    """The (N, 3) points inside the box or sphere ``roi`` (target coordinates)."""
    if roi.centre is not None and roi.radius is not None:
        keep = np.linalg.norm(xyz - np.asarray(roi.centre), axis=1) <= roi.radius
    else:
        keep = np.all((xyz >= np.asarray(roi.min)) & (xyz <= np.asarray(roi.max)), axis=1)
    return xyz[keep]


def initial_from_hints(hints: HintsConfig) -> Sim3 | None:
    """T_target_source from the hints (pairs, then matrix, then known distance); None without
    one (an identity matrix given as a hint is a hint: the clouds are already in one frame)."""
    if hints.source_points is not None and hints.target_points is not None:
        try:
            return estimate_similarity(hints.source_points, hints.target_points)
        except ValueError as exc:
            raise ConfigError(f"point pairs: {exc}", key="hints.source_points") from exc
    if hints.initial_transform is not None:
        try:
            return Sim3.from_matrix(np.asarray(hints.initial_transform))
        except ValueError as exc:
            raise ConfigError(str(exc), key="hints.initial_transform") from exc
    if hints.known_distance is not None:
        kd = hints.known_distance
        d = float(np.linalg.norm(np.subtract(kd.source_a, kd.source_b)))
        if d <= 0:
            raise ConfigError("the two points coincide", key="hints.known_distance")
        return Sim3(kd.distance / d, np.eye(3), np.zeros(3))
    return None


def level_rotation(hints: HintsConfig) -> F64:
    """(3, 3) rotation taking the source's ``hints.source_up`` onto +z (the identity without
    one)."""
    if hints.source_up is None:
        return np.eye(3)
    return rotation_onto(np.asarray(hints.source_up, dtype=np.float64), np.array([0.0, 0.0, 1.0]))


def tilt_deg(T: Sim3) -> float:
    """Angle in degrees by which ``T`` (centred frames) turns the levelled source's +z away
    from the target's +z."""
    z = T.R[:, 2]
    return float(np.degrees(np.arccos(np.clip(z[2] / np.linalg.norm(z), -1.0, 1.0))))


def coverage(prep: Prepared, T: Sim3, cfg: RegistrationConfig, resolution: float) -> float:
    """Share of the prepared target's points inside the mapped source's extent (its 2–98 %
    box, shrunk by 5 % of its size on each side) with a source point within
    ``checks.coverage_distance`` resolutions: the fitness read the other way. A wrong place of
    the same shape (another room, with its walls scaled onto these) leaves much of the
    target's surface there unmatched; the right one covers it."""
    moved = T.apply(prep.ps.xyz)
    lo, hi = np.percentile(moved, [2.0, 98.0], axis=0)
    pad = 0.05 * (hi - lo)
    target = prep.pt.xyz
    inside = target[np.all((target >= lo + pad) & (target <= hi - pad), axis=1)]
    if len(inside) == 0:
        return 0.0
    from scipy.spatial import cKDTree

    d, _ = cKDTree(moved).query(
        inside, k=1, distance_upper_bound=cfg.checks.coverage_distance * resolution
    )
    return float(np.isfinite(d).mean())


def prepare(
    source_xyz: F64, target_xyz: F64, cfg: RegistrationConfig, seed: int, names: tuple[str, str]
) -> Prepared:
    """Check both clouds, crop the target to the ROI, centre both (large georeferenced
    coordinates lose no precision), preprocess them (two threads: the sorting, KD-tree and
    Open3D parts release the GIL) and map the hint into the centred frames."""
    source_name, target_name = names
    src = check_points(source_xyz, source_name)
    tgt = check_points(target_xyz, target_name)
    if cfg.hints.roi is not None:
        tgt = check_points(crop_roi(tgt, cfg.hints.roi), f"{target_name} (inside the ROI)")
    T_init = initial_from_hints(cfg.hints)
    # A median of 100k points is as good a reference as that of all of them; with a known
    # "up" the source's centred frame is also levelled (z-up, like the target).
    R_level = level_rotation(cfg.hints)
    centre_src = R_level @ np.median(subsample(src, _COUNT_SAMPLE, seed), axis=0)
    to_src = Sim3(1.0, R_level, -centre_src)
    to_tgt = Sim3(1.0, np.eye(3), -np.median(subsample(tgt, _COUNT_SAMPLE, seed), axis=0))
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=2) as pool:
        job = pool.submit(
            prepare_cloud, to_src.apply(src), cfg.preprocess, cfg.preprocess.max_source_points, seed
        )
        tgt_c = to_tgt.apply(tgt)
        pt = prepare_cloud(tgt_c, cfg.preprocess, cfg.preprocess.max_target_points, seed)
        ps = job.result()
    check_points(ps.xyz, f"{source_name} (after preprocessing)")
    check_points(pt.xyz, f"{target_name} (after preprocessing)")
    T_start = None if T_init is None else to_tgt @ T_init @ to_src.inverse()
    steps: list[dict[str, Any]] = [{"step": "preprocess", "time_s": time.perf_counter() - t0}]
    prep = Prepared(ps, pt, tgt_c, to_src, to_tgt, T_start, steps)
    if cfg.hints.source_focus is not None:
        centre = np.asarray(cfg.hints.source_focus.centre, dtype=np.float64)
        prep.source_focus = (to_src.apply(centre[None])[0], cfg.hints.source_focus.radius)
        prep.source_centred = to_src.apply(src)
    return prep


def coarse_step(
    prep: Prepared, cfg: RegistrationConfig, seed: int
) -> tuple[Sim3, RegistrationResult | None]:
    """The coarse registrator from the hint (None: it searches scales widely); without a
    coarse step, the hint itself (or the identity when there is none)."""
    if cfg.coarse is None:
        return (prep.T_start if prep.T_start is not None else Sim3.identity()), None
    if cfg.coarse.type == "upright_fpfh" and cfg.hints.source_up is None:
        raise ConfigError(
            "the upright_fpfh coarse step needs the source's up direction: give the register "
            "stage its `cameras` input (gravity from the cameras) or set hints.source_up",
            key="coarse.type",
        )
    reg = build_registrator(cfg.coarse)
    if isinstance(reg, BaseRegistrator):  # the scale range, when known, rides on the job
        job = Job(prep.ps.xyz, prep.pt.xyz, prep.T_start, seed=seed)
        job.scale_range = cfg.hints.source_scale_range
        job.source_focus = prep.source_focus
        res = reg.run(job)
    else:
        res = reg.register(prep.ps.xyz, prep.pt.xyz, prep.T_start, seed=seed)
    prep.steps.append(step_record(f"coarse:{cfg.coarse.type}", res))
    return res.T_target_source, res


def focus_target(
    prep: Prepared, T: Sim3, cfg: RegistrationConfig, seed: int, target_name: str
) -> None:
    """Prepare again, finer, the part of the target near the source mapped by ``T`` when that
    part is less than 70 % of the prepared whole target, or when it reaches outside the part
    prepared by an earlier call (the fine steps then see it at its own resolution)."""
    t0 = time.perf_counter()
    moved = T.apply(prep.ps.xyz)
    margin = _near_margin(moved)
    lo, hi = moved.min(axis=0) - margin, moved.max(axis=0) + margin
    if prep.focus is not None:
        if np.all(lo >= prep.focus[0]) and np.all(hi <= prep.focus[1]):
            return
    elif near_mask(prep.pt.xyz, moved, margin).sum() >= 0.7 * len(prep.pt.xyz):
        return
    prep.pt = prepare_near(prep, moved, cfg, seed, f"{target_name} (near the coarse alignment)")
    prep.focus = (lo, hi)
    prep.steps.append({"step": "target_near_source", "time_s": time.perf_counter() - t0})


def _near_margin(moved: F64) -> float:
    """Margin around the (N, 3) mapped source points within which the target is near them:
    15 % of their bounding box's diagonal."""
    return 0.15 * float(np.linalg.norm(moved.max(axis=0) - moved.min(axis=0)))


def prepare_near(
    prep: Prepared, moved: F64, cfg: RegistrationConfig, seed: int, name: str
) -> PreparedCloud:
    """The target points near the (N, 3) mapped source points ``moved`` (their box grown by
    :func:`_near_margin`), prepared at their own resolution; ``name`` for the error."""
    near = prep.target_centred[near_mask(prep.target_centred, moved, _near_margin(moved))]
    pt = prepare_cloud(near, cfg.preprocess, cfg.preprocess.max_target_points, seed)
    check_points(pt.xyz, name)
    return pt


def _object_points(prep: Prepared, cfg: RegistrationConfig) -> F64 | None:
    """The source points (centred) within ``object_reach`` focus radii of the photographed
    object, or None without a focus, with too few of them, or when they are nearly the whole
    cloud (nothing finer to fit)."""
    reach = cfg.object_reach
    if reach is None or prep.source_focus is None or prep.source_centred is None:
        return None
    centre, radius = prep.source_focus
    near = prep.source_centred[inside_focus(prep.source_centred, (centre, reach * radius))]
    if len(near) < 100 or len(near) > 0.9 * len(prep.source_centred):
        return None
    return near


def _object_cloud(
    prep: Prepared, cfg: RegistrationConfig, points: int, seed: int
) -> PreparedCloud | None:
    """The :func:`_object_points` prepared at up to ``points`` points (None where there are
    none to fit), prepared once per attempt."""
    if points not in prep.object_clouds:
        near = _object_points(prep, cfg)
        if near is None:
            return None
        prep.object_clouds[points] = prepare_cloud(near, cfg.preprocess, points, seed)
    return prep.object_clouds[points]


def object_fits(
    prep: Prepared, starts: list[Sim3], cfg: RegistrationConfig, seed: int, target_name: str
) -> list[tuple[float, Sim3]] | None:
    """Each of ``starts`` fitted on the photographed object at the object's own resolution and
    scored there: (score, fitted alignment) each, or None without a focus. The fine chain runs
    on the source within ``object_reach`` focus radii and the scan near it; the score, on the
    scan's own points within ``checks.rival_distance`` of the first start's resolution, is
    the fitness times the structure-weighted fitness, as the restarts are ranked (a twin that
    leaves a part of the object off the scan loses the fitness, and keeps the structure share
    where the part's faces are flat); 0 where the fit's scale ran from its start's by more
    than the fine chain may change it (a copy shrunk onto a patch of floor fits better than
    anything)."""
    ps_obj = _object_cloud(prep, cfg, cfg.preprocess.max_source_points, seed)
    if ps_obj is None:
        return None
    from scipy.spatial import cKDTree

    weights = structure_weights(ps_obj.xyz)
    name = f"{target_name} (near the photographed object)"
    out: list[tuple[float, Sim3]] = []
    inlier = None
    for t in starts:
        pt_obj = prepare_near(prep, t.apply(ps_obj.xyz), cfg, seed, name)
        t_obj, _ = fine_chain(ps_obj, pt_obj, t, cfg, seed)
        if inlier is None:  # every start scored at the first one's resolution
            inlier = cfg.checks.rival_distance * max(pt_obj.voxel, t_obj.scale * ps_obj.voxel)
        moved = t_obj.apply(ps_obj.xyz)
        scan = prep.target_centred[near_mask(prep.target_centred, moved, inlier)]
        ran_away = abs(np.log(t_obj.scale / t.scale)) > np.log(cfg.checks.max_fine_scale_change)
        if len(scan) == 0 or ran_away:
            out.append((0.0, t_obj))
            continue
        on_scan = nn_distances(moved, cKDTree(scan), inlier) <= inlier
        out.append((float(on_scan.mean()) * weighted_share(weights, on_scan), t_obj))
        log.debug(
            "object score %.3f (inlier %.3f, %d scan points, scale %.4f, %.1f deg from its start)",
            out[-1][0],
            inlier,
            len(scan),
            t_obj.scale,
            (t_obj.inverse() @ t).rotation_angle_deg(),
        )
    return out


def object_rival_share(
    prep: Prepared, T: Sim3, rival_T: Sim3, cfg: RegistrationConfig, seed: int, target_name: str
) -> float | None:
    """The rival's :func:`object_fits` score as a share of the winner's (None without a
    focus; infinite when only the rival fits). A statue's half-turned twin fits the statue
    and the floor at the whole clouds' resolution (17 cm on the hard scene: 95 % of the right
    alignment) but not its arm and book at 5 cm; a twin of a truly symmetric object fits
    there too."""
    fits = object_fits(prep, [T, rival_T], cfg, seed, target_name)
    if fits is None:
        return None
    (winner, _), (rival, _) = fits
    return rival / winner if winner > 0 else (math.inf if rival > 0 else 1.0)


def judge_rival_on_object(
    prep: Prepared, challenged: Challenge, cfg: RegistrationConfig, seed: int, target_name: str
) -> None:
    """A rival that reaches ``checks.max_rival_fitness`` of the winner on the whole clouds is
    judged on the photographed object (:func:`object_fits`): its share there is recorded in
    the restart record (``object_share``, which the ambiguity check reads), and a rival that
    the winner does not reach there within that share takes the winner's place (refined on
    the object), the winner becoming its rival. On the hard scene a room 10.9 m away, as
    good on the whole clouds (100 %), had won; fitted on the statue its scale ran away, and
    the rival, the right place, fitted it."""
    restart, rival_T = challenged.restart, challenged.rival_T
    if restart is None or rival_T is None or restart["share"] < cfg.checks.max_rival_fitness:
        return
    t0 = time.perf_counter()
    fits = object_fits(prep, [challenged.T, rival_T], cfg, seed, target_name)
    if fits is None:
        return
    (winner, _), (rival, rival_fit) = fits
    step: dict[str, Any] = {"step": "rival on the object", "scores": [winner, rival]}
    if rival * cfg.checks.max_rival_fitness > winner:
        log.info(
            "the rival fits the photographed object better (%.3f > %.3f); taking it", rival, winner
        )
        share = float(restart["share"])
        challenged.rival_T, challenged.T = (
            challenged.T,
            refine_on_object(prep, rival_fit, cfg, seed, target_name),
        )
        restart.update(
            fitness=float(restart["fitness"]) / max(share, 1e-12),
            share=1.0 / max(share, 1e-12),
            scale_ratio=1.0 / float(restart["scale_ratio"]),
            shift_along=[-float(v) for v in restart.get("shift_along", [])],
        )
        winner, rival = rival, winner
        step["swapped"] = True
    restart["object_share"] = rival / winner if winner > 0 else 1.0
    step["time_s"] = time.perf_counter() - t0
    prep.steps.append(step)


def object_refine(
    prep: Prepared, T: Sim3, cfg: RegistrationConfig, seed: int, target_name: str
) -> Sim3:
    """With the photographed object known (``prep.source_focus``), run the fine chain on the
    source points within ``object_reach`` focus radii of it and the target near them, both
    prepared at their own (finer) resolution, then on the whole clouds again from there.

    A photo cloud that holds a whole room spreads its prepared points over the room, and at
    that resolution the fine chain has more than one minimum: on the hard scene one 2.4 %
    off in scale (4.6 cm at the statue) passed every check. Fitted at its own resolution the
    object leaves that minimum (from the wrong and the right start alike it ended within
    0.25 % and 9 mm of the truth), and the whole clouds then settle in the right one."""
    t0 = time.perf_counter()
    ps_obj = _object_cloud(prep, cfg, cfg.preprocess.max_source_points, seed)
    if ps_obj is None:
        return T
    name = f"{target_name} (near the photographed object)"
    pt_obj = prepare_near(prep, T.apply(ps_obj.xyz), cfg, seed, name)
    T_obj, _ = fine_chain(ps_obj, pt_obj, T, cfg, seed)
    T_back, _ = fine_chain(prep.ps, prep.pt, T_obj, cfg, seed)
    polish = None
    if cfg.polish_points is not None:
        T_back, polish = _polish(prep, T_back, cfg, seed, name)
    # The object's fit may run away (the object is not there): the checks then judge T.
    kept = abs(np.log(T_back.scale / T.scale)) <= np.log(cfg.checks.max_fine_scale_change)
    c = prep.ps.xyz.mean(axis=0)
    prep.steps.append(
        {
            "step": "object_refine",
            "time_s": time.perf_counter() - t0,
            "resolution": max(pt_obj.voxel, T.scale * ps_obj.voxel),
            "polish_resolution": polish,
            "moved": float(np.linalg.norm(T_back.apply(c) - T.apply(c))),
            "scale_change": T_back.scale / T.scale,
            "kept": kept,
        }
    )
    return T_back if kept else T


def refine_on_object(
    prep: Prepared, T: Sim3, cfg: RegistrationConfig, seed: int, target_name: str
) -> Sim3:
    """:func:`object_refine` again from its own result while it moves the source by more
    than half the object's resolution, at most ``object_rounds`` times in all. From a start
    1.3 % off in scale on a fresh hard-scene cloud one round moved the statue 6.4 cm and
    stopped 27 mm and 0.28 % from the truth, all checks passed; a second round from there
    ended 2.0 mm and 0.03 % off, as it does from the true alignment."""
    for _ in range(cfg.object_rounds):
        before = len(prep.steps)
        T = object_refine(prep, T, cfg, seed, target_name)
        step = prep.steps[-1] if len(prep.steps) > before else None
        if step is None or not step["kept"] or step["moved"] <= 0.5 * step["resolution"]:
            break
    return T


def object_shift(
    prep: Prepared, T: Sim3, cfg: RegistrationConfig, seed: int, target_name: str
) -> Sim3:
    """``T`` moved by the translation that lays the source points within ``object_reach``
    focus radii of the photographed object onto the scan near them
    (:func:`~fusion.registration.shift.plane_shift` at the object's own resolution), its
    rotation and scale kept, prepared at up to ``polish_points``. On a 1.5 m bench whose
    photo cloud bends a little away from it toward the room's walls, the fits on the object
    and the room left it 11 mm off with every check passed (its width on the fused cloud
    -1.75 %); shifted, 1.1 mm. A shift beyond one resolution is not this step's to make: T
    is then kept."""
    if not cfg.object_shift:
        return T
    t0 = time.perf_counter()
    points = cfg.polish_points or cfg.preprocess.max_source_points
    ps_obj = _object_cloud(prep, cfg, points, seed)
    if ps_obj is None:
        return T
    from fusion.registration.shift import plane_shift

    moved = T.apply(ps_obj.xyz)
    pt_obj = prepare_near(prep, moved, cfg, seed, f"{target_name} (near the photographed object)")
    resolution = max(pt_obj.voxel, T.scale * ps_obj.voxel)
    fit = plane_shift(
        moved, pt_obj.xyz, pt_obj.normals(3.0 * resolution), resolution, tree=pt_obj.tree
    )
    kept = bool(np.linalg.norm(fit.shift) <= resolution)
    if not kept:
        log.warning(
            "the photographed object lies %.3g target units from where the room puts it, "
            "more than its resolution (%.3g): the result stays the room's",
            float(np.linalg.norm(fit.shift)),
            resolution,
        )
    prep.steps.append(
        {
            "step": "object_shift",
            "time_s": time.perf_counter() - t0,
            "resolution": resolution,
            "shift": fit.shift.tolist(),
            "constrained_directions": fit.constrained,
            "direction_points": fit.direction_points.tolist(),
            "directions": fit.directions.T.tolist(),
            "points": fit.points,
            "iterations": fit.iterations,
            "kept": kept,
        }
    )
    return Sim3(1.0, np.eye(3), fit.shift) @ T if kept else T


def _polish(
    prep: Prepared, T: Sim3, cfg: RegistrationConfig, seed: int, name: str
) -> tuple[Sim3, float | None]:
    """The fine chain once more on the source points within ``polish_reach`` focus radii of
    the object, prepared at up to ``polish_points``, and the target near them: the object and
    the room around it, sampled finer than the whole clouds (the whole photo cloud of a room
    at ``max_source_points`` leaves a 1.5 m bench a few centimetres off: 8.5 mm at one bench,
    2.1 mm after this). Returns T and the resolution, or T and None when there is no focus."""
    assert cfg.polish_points is not None
    if prep.source_focus is None or prep.source_centred is None:
        return T, None
    centre, radius = prep.source_focus
    wide = prep.source_centred[
        inside_focus(prep.source_centred, (centre, cfg.polish_reach * radius))
    ]
    if len(wide) < 100:
        return T, None
    ps = prepare_cloud(wide, cfg.preprocess, cfg.polish_points, seed)
    pt = prepare_near(prep, T.apply(ps.xyz), cfg, seed, name)
    T_fine, _ = fine_chain(ps, pt, T, cfg, seed)
    return T_fine, max(pt.voxel, T.scale * ps.voxel)


def scale_estimated(cfg: RegistrationConfig) -> bool:
    """Whether any step solves for the scale (a coarse step, a fine step with ``with_scale``
    or a CPD); otherwise the hint's scale is kept and the covariance has 6 parameters."""
    if cfg.coarse is not None:
        return True
    scale_free = {"cpd", "cpd_probreg"}
    return any(
        f.type in scale_free or bool(f.model_dump().get("with_scale", False)) for f in cfg.fine
    )


def covariance_of(
    prep: Prepared, T: Sim3, cfg: RegistrationConfig, resolution: float
) -> PoseCovariance | None:
    """The covariance of ``T`` (centred frames) from the point-to-plane cost of every prepared
    source point, with its pivot in the target frame; None when off or when too few points
    lie on the target."""
    deg = cfg.checks.degeneracy
    if deg.action == "off":
        return None
    normals = prep.pt.normals(deg.normal_radius * resolution)
    try:
        cov = pose_covariance(
            T.apply(prep.ps.xyz),
            prep.pt.xyz,
            normals,
            prep.pt.tree,
            resolution=resolution,
            inlier_distance=cfg.checks.inlier_distance * resolution,
            with_scale=scale_estimated(cfg),
            cfg=deg,
        )
    except ValueError:  # the fitness check refuses such a result
        return None
    cov.pivot = prep.to_target.inverse().apply(cov.pivot)
    return cov


def final_structure(
    ps: PreparedCloud,
    pt: PreparedCloud,
    T: Sim3,
    cfg: RegistrationConfig,
    residuals: F64,
    resolution: float,
) -> tuple[float, float]:
    """The structure-weighted fitness the checks judge (:func:`tight_fitness`'s, on every
    prepared source point) and the share of the structure weight left out of it as the scan's
    shadow (:mod:`fusion.registration.shadow`; only with a levelled source, whose target is
    z-up)."""
    weights = structure_weights(ps.xyz)
    matched = residuals <= cfg.checks.rival_distance * resolution
    height = cfg.checks.shadow_height_m
    if cfg.hints.source_up is None or height is None:
        return weighted_share(weights, matched), 0.0
    return seen_share(
        weights,
        matched,
        T.apply(ps.xyz),
        pt.tree,
        radius=cfg.checks.rival_distance * resolution,
        max_height=height,
        max_share=cfg.checks.max_shadow_share,
    )


def finish(
    prep: Prepared,
    T: Sim3,
    coarse: RegistrationResult | None,
    challenged: Challenge,
    cfg: RegistrationConfig,
    runtime_s: float,
) -> RegistrationOutcome:
    """Score the final ``T`` (centred frames) on every prepared source point, estimate its
    covariance, pack the result with its diagnostics, and check it (RegistrationFailed when a
    check fails)."""
    ps, pt, steps = prep.ps, prep.pt, prep.steps
    fitness, rmse, residuals, resolution = fitness_of(ps, pt, T, cfg)
    structure, shadow_share = final_structure(ps, pt, T, cfg, residuals, resolution)
    cov = covariance_of(prep, T, cfg, resolution)
    diagnostics: dict[str, Any] = {
        "steps": steps,
        "resolution": resolution,
        "inlier_distance": cfg.checks.inlier_distance * resolution,
        "structure_fitness": structure,
        "shadow_share": shadow_share,
        "coarse": None if coarse is None else coarse.diagnostics,
        "coarse_scale": challenged.start_scale,
        "restart": challenged.restart,
        "source_points_used": len(ps.xyz),
        "target_points_used": len(pt.xyz),
        **degeneracy_report(cov, cfg.checks.degeneracy),
        "tilt_deg": None if cfg.hints.source_up is None else tilt_deg(T),
        "coverage": coverage(prep, T, cfg, resolution),
    }
    result = RegistrationResult(
        T_target_source=prep.uncentred(T),
        converged=all(bool(st.get("converged", True)) for st in steps),
        iterations=sum(int(st.get("iterations", 0)) for st in steps),
        fitness=fitness,
        inlier_rmse=rmse,
        runtime_s=runtime_s,
        diagnostics=diagnostics,
    )
    check_result(result, cfg.checks, resolution=resolution, coarse=coarse)
    prep_figures = {
        name: {"points": c.points_in, "spacing": c.spacing, "voxel": c.voxel, "kept": len(c.xyz)}
        for name, c in (("source", ps), ("target", pt))
    }
    return RegistrationOutcome(result, steps, residuals, resolution, prep_figures, cov)


def register_clouds(
    source_xyz: F64,
    target_xyz: F64,
    config: RegistrationConfig | None = None,
    *,
    seed: int = 0,
    source_name: str = "source",
    target_name: str = "target",
) -> RegistrationOutcome:
    """Find T_target_source mapping (N, 3) source points onto (M, 3) target points.

    The search is random (RANSAC, subsets): when a result fails a check that says the place
    was not found (fitness, structure, coverage, scale; not a rival twin or a weak direction
    alone), it is run again with another seed, up to ``attempts`` times in all; the checks
    judge every attempt alike.

    Raises:
        InputError: empty, too small or non-finite inputs.
        RegistrationFailed: the result failed a check (message gives fitness and RMSE).
    """
    cfg = config or RegistrationConfig()
    attempts = cfg.attempts if cfg.coarse is not None else 1
    seeds = [seed + _ATTEMPT_SEED_STEP * k for k in range(attempts)]
    last: RegistrationFailed | None = None
    t0 = time.perf_counter()
    for k, s in enumerate(seeds):
        try:
            outcome = register_once(source_xyz, target_xyz, cfg, s, (source_name, target_name))
        except RegistrationFailed as exc:
            last = exc
            if not exc.diagnostics.get("misfit") or k + 1 == len(seeds):
                break
            log.info("attempt %d of %d (seed %d) refused; searching again", k + 1, attempts, s)
            continue
        outcome.result.diagnostics["attempt"] = {
            "number": k + 1,
            "of": attempts,
            "seed": s,
            "time_s_all": time.perf_counter() - t0,  # the refused attempts' time included
        }
        return outcome
    assert last is not None
    if k == 0:
        raise last
    tried = ", ".join(str(x) for x in seeds[: k + 1])
    raise RegistrationFailed(
        f"{last} (refused in each of {k + 1} attempts, seeds {tried})", last.diagnostics
    )


_ATTEMPT_SEED_STEP = 1009
"""Seed step between the attempts of :func:`register_clouds`."""


def register_once(
    source_xyz: F64, target_xyz: F64, cfg: RegistrationConfig, seed: int, names: tuple[str, str]
) -> RegistrationOutcome:
    """One attempt of :func:`register_clouds` with one seed."""
    source_name, target_name = names
    t0 = time.perf_counter()
    prep = prepare(source_xyz, target_xyz, cfg, seed, (source_name, target_name))
    T, coarse = coarse_step(prep, cfg, seed)
    start_scale = T.scale
    focus_target(prep, T, cfg, seed, target_name)
    T_coarse = T
    T, fine_steps = fine_chain(prep.ps, prep.pt, T, cfg, seed, first_points=cfg.fine_first_points)
    prep.steps.extend(fine_steps)
    if abs(np.log(T.scale / start_scale)) > np.log(cfg.checks.max_fine_scale_change):
        # The fine chain ran the scale away from a wrong start (a rectangular room half a turn
        # off shrinks onto its own floor): challenge the coarse alignment instead, whose turns
        # and runner-ups include the right one; the checks still judge whatever wins.
        T = T_coarse
    challenged = challenge(prep, T, coarse, start_scale, cfg, seed)
    if challenged.T is not T:  # a rival won (scored on the challenge's target): refine it here
        focus_target(prep, challenged.T, cfg, seed, target_name)
        challenged.T, steps = fine_chain(
            prep.ps, prep.pt, challenged.T, cfg, seed, first_points=cfg.fine_first_points
        )
        prep.steps.extend(steps)
    challenged.T = refine_on_object(prep, challenged.T, cfg, seed, target_name)
    judge_rival_on_object(prep, challenged, cfg, seed, target_name)
    challenged.T = object_shift(prep, challenged.T, cfg, seed, target_name)
    return finish(prep, challenged.T, coarse, challenged, cfg, time.perf_counter() - t0)
