"""The quality check: one row per stage with pass / warn / fail, the figures it was judged on
and the thresholds (as surveyors' photogrammetry reports open with).

Each stage type has a checker reading its artefacts (falling back to its manifest metrics);
a failed stage gets a fail row quoting its error; a stage that did not run is listed as such.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from fusion.report import fmt
from fusion.report.options import AtLeast, AtMost, QualityThresholds
from fusion.report.run import RunView, StageView

STATUS_ORDER = {"info": -1, "pass": 0, "warn": 1, "fail": 2}
"""Worse statuses are larger; ``info`` marks a figure shown but not judged."""


@dataclass(frozen=True)
class Check:
    """One judged figure: what it is, its value in words, the threshold and the status."""

    label: str
    figure: str
    threshold: str
    status: str


@dataclass
class StageCheck:
    """The quality-check row of one stage: its checks and the worst of their statuses
    (``not run`` for a stage that did not run)."""

    stage: str
    type: str
    checks: list[Check] = field(default_factory=list)
    status: str = "pass"


def band_words(band: AtLeast | AtMost, show: Callable[[float], str]) -> str:
    """``pass ≥ 90.0 %, warn ≥ 50.0 %`` for a band, values drawn by ``show``."""
    if isinstance(band, AtLeast):
        return f"pass ≥ {show(band.pass_min)}, warn ≥ {show(band.warn_min)}"
    return f"pass ≤ {show(band.pass_max)}, warn ≤ {show(band.warn_max)}"


def judged(
    label: str,
    value: float | None,
    band: AtLeast | AtMost,
    show: Callable[[float], str],
    figure: str | None = None,
) -> Check:
    """A check of ``value`` against ``band``; a missing or NaN value fails."""
    words = band_words(band, show)
    if value is None or not math.isfinite(value):
        return Check(label, "not available", words, "fail")
    return Check(label, figure or show(value), words, band.judge(value))


def completed(label: str, figure: str) -> Check:
    """A stage with nothing to judge but its completion."""
    return Check(label, figure, "finished", "pass")


def _num(d: dict[str, Any] | None, *keys: str) -> float | None:
    """The first of ``keys`` in ``d`` that holds a number."""
    for k in keys:
        v = (d or {}).get(k)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return float(v)
    return None


# --------------------------------------------------------------------------- per stage type


def _synth(s: StageView, run: RunView, th: QualityThresholds) -> list[Check]:
    m = s.metrics
    points = _num(m, "lidar_points", "points")
    photos = _num(m, "photos")
    parts = [f"{fmt.count(points)} LiDAR points" if points is not None else None]
    parts.append(f"{fmt.count(photos)} photos" if photos is not None else None)
    words = ", ".join(p for p in parts if p) or "scene written"
    return [completed("synthetic scene with known truth", words)]


def _frames(s: StageView, run: RunView, th: QualityThresholds) -> list[Check]:
    kept = _num(s.metrics, "frames_written", "frames_kept")
    if kept is None:
        return [completed("frames of the video", "written")]
    return [judged("sharp frames kept", kept, th.frames_kept, fmt.count)]


def _sfm(s: StageView, run: RunView, th: QualityThresholds) -> list[Check]:
    d = s.json("sfm_summary") or s.metrics
    given = _num(d, "images_given")
    registered = _num(d, "images_registered")
    share = registered / given if given and registered is not None else None
    figure = _of(registered, given) if given and registered is not None else None
    return [
        judged("images registered", share, th.sfm_registered_share, fmt.share, figure),
        judged(
            "mean reprojection error",
            _num(d, "mean_reprojection_error_px"),
            th.sfm_reprojection_px,
            lambda v: f"{v:.2f} px",
        ),
    ]


def _dense(s: StageView, run: RunView, th: QualityThresholds) -> list[Check]:
    d = s.json("dense_summary") or s.metrics
    checks = [judged("dense points", _num(d, "points"), th.dense_points, fmt.count)]
    label = "share of the object covered"
    covered = _num(d, "covered_share", "coverage", "object_coverage")
    if covered is not None:
        checks.append(judged(label, covered, th.dense_covered_share, fmt.share))
        return checks
    registered = run.of_type("register")
    reg = (registered[-1].json("registration") or {}) if registered else {}
    cover = _num(reg.get("diagnostics") or {}, "coverage")
    if cover is not None:
        # The registration's coverage: the scan's surface inside the photographed extent that
        # the dense cloud covers (a voxel count would compare a 1 cm LiDAR grid with a
        # sparser photo cloud).
        figure = f"{fmt.share(cover)} of the scan's points inside the photographed extent"
        figure += " have photo points near them"
        checks.append(judged(label, cover, th.dense_covered_share, fmt.share, figure))
        return checks
    fused = run.of_type("fuse")
    per = _voxels(fused[-1]) if fused else None
    if per is None:
        checks.append(Check(label, "not measured (no fusion ran)", "–", "info"))
        return checks
    voxels, _, photo = per
    figure = f"{_of(photo, voxels)} of the fused object's voxels have photo points"
    checks.append(judged(label, photo / voxels, th.dense_covered_share, fmt.share, figure))
    return checks


def _align(s: StageView, run: RunView, th: QualityThresholds) -> list[Check]:
    d = s.json("yaw") or s.metrics
    second = _num(d, "second_peak_ratio")
    angle = _num(d, "second_peak_deg")
    checks = [judged("axis confidence", _num(d, "confidence"), th.align_confidence, fmt.ratio)]
    if second is None and angle is None:
        checks.append(
            Check("second peak", "none", band_words(th.align_second_peak, fmt.share), "info")
        )
    else:
        where = f" at {fmt.deg(angle, 2)}" if angle is not None else ""
        figure = f"{fmt.share(second, 0)} of the main peak{where}"
        checks.append(judged("second peak", second, th.align_second_peak, fmt.share, figure))
    return checks


def _register(s: StageView, run: RunView, th: QualityThresholds) -> list[Check]:
    d = s.json("registration") or {}
    fitness = _num(d, "fitness") if d else _num(s.metrics, "fitness")
    rmse = _num(d, "inlier_rmse") if d else _num(s.metrics, "inlier_rmse")
    resolution = _num(d, "resolution")
    checks = [judged("fitness", fitness, th.registration_fitness, fmt.ratio)]
    if rmse is not None and resolution:
        checks.append(
            judged(
                "inlier RMSE",
                rmse / resolution,
                th.registration_rmse_resolutions,
                lambda v: f"{v:.2f} × resolution",
                f"{fmt.length_m(rmse)} ({rmse / resolution:.2f} × the "
                f"{fmt.length_m(resolution)} resolution)",
            )
        )
    elif rmse is not None:
        checks.append(Check("inlier RMSE", fmt.length_m(rmse), "no resolution to judge by", "info"))
    checks.extend(sigma_checks(d, th))
    checks.append(_ambiguity(d, th))
    return checks


def sigma_checks(reg: dict[str, Any], th: QualityThresholds) -> list[Check]:
    """Checks of a registration.json's ``sigma`` (per axis) and ``degeneracy`` verdict."""
    checks: list[Check] = []
    sigma = reg.get("sigma")
    if isinstance(sigma, dict):
        t = [float(v) for v in sigma.get("translation") or []]
        r = [float(v) for v in sigma.get("rotation_deg") or []]
        if t:
            checks.append(
                judged(
                    "σ translation",
                    max(t),
                    th.registration_sigma_translation_m,
                    fmt.length_m,
                    fmt.vector(t),
                )
            )
        if r:
            checks.append(
                judged(
                    "σ rotation",
                    max(r),
                    th.registration_sigma_rotation_deg,
                    fmt.deg,
                    fmt.vector(r, fmt.deg),
                )
            )
        sc = sigma.get("scale_pct")
        if isinstance(sc, (int, float)):
            checks.append(
                judged(
                    "σ scale", float(sc), th.registration_sigma_scale_pct, lambda v: fmt.pct(v, 3)
                )
            )
    deg = reg.get("degeneracy")
    if isinstance(deg, dict) and deg.get("verdict"):
        checks.append(_degeneracy(deg))
    return checks


def _degeneracy(deg: dict[str, Any]) -> Check:
    verdict = str(deg["verdict"])
    status = {"constrained": "pass", "accepted_flagged": "warn"}.get(verdict, "fail")
    weak = [w for w in deg.get("weak_directions") or [] if isinstance(w, dict)]
    words = "; ".join(
        str(w.get("words") or f"{w.get('kind', '?')} along {w.get('axis')}") for w in weak
    )
    label = verdict.replace("_", " ")
    return Check(
        "constrained in every direction",
        f"{label}: {words}" if words else label,
        "pass: constrained, warn: accepted but flagged",
        status,
    )


def _ambiguity(reg: dict[str, Any], th: QualityThresholds) -> Check:
    words = band_words(th.registration_ambiguity_margin, fmt.share)
    restart = (reg.get("diagnostics") or {}).get("restart")
    if not isinstance(restart, dict) or not isinstance(restart.get("share"), (int, float)):
        return Check("ambiguity margin", "no rival pose tried", words, "pass")
    rot = float(restart.get("rotation_deg", 0.0))
    scale = float(restart.get("scale_ratio", 1.0))
    if rot <= 2.0 and abs(math.log(scale)) <= 0.02:
        return Check("ambiguity margin", "every rival ends at the same pose", words, "pass")
    margin = 1.0 - float(restart["share"])
    figure = (
        f"{fmt.share(margin)} (the best rival, {rot:.1f}° away, reaches {fmt.share(1 - margin)})"
    )
    return judged("ambiguity margin", margin, th.registration_ambiguity_margin, fmt.share, figure)


def _kept(s: StageView, which: str) -> tuple[float, float] | None:
    """(kept, total) points of the clip stage's ``cloud`` or ``reference``: its manifest
    metrics, else its clip.json."""
    part = (s.json("clip_report") or {}).get(which)
    part = part if isinstance(part, dict) else {}
    kept = _num(s.metrics, f"{which}_kept")
    removed = _num(s.metrics, f"{which}_removed")
    kept = _num(part, "kept") if kept is None else kept
    removed = _num(part, "removed") if removed is None else removed
    return None if kept is None or removed is None else (kept, kept + removed)


def _of(kept: float, total: float) -> str:
    return f"{fmt.count(kept)} of {fmt.count(total)} ({fmt.share(kept / total if total else None)})"


def _clip(s: StageView, run: RunView, th: QualityThresholds) -> list[Check]:
    checks = []
    cloud = _kept(s, "cloud")
    if cloud is not None:
        status = "pass" if cloud[0] > 0 else "fail"
        checks.append(Check("cloud points kept", _of(*cloud), "more than none", status))
    ref = _kept(s, "reference")
    if ref is not None:
        share = ref[0] / ref[1] if ref[1] else None
        band = th.clip_reference_kept_share
        checks.append(judged("reference points kept", share, band, fmt.share, _of(*ref)))
    return checks or [completed("clipped", "written")]


def _voxels(s: StageView) -> tuple[float, float, float] | None:
    """(voxels, with LiDAR points, with photo points) of a fuse stage's fuse.json."""
    d = s.json("fuse_report") or s.metrics
    per = d.get("voxels_with") if isinstance(d.get("voxels_with"), dict) else {}
    voxels, lidar, photo = _num(d, "voxels"), _num(per, "lidar"), _num(per, "photo")
    if not voxels or lidar is None or photo is None:
        return None
    return voxels, lidar, photo


def _fuse(s: StageView, run: RunView, th: QualityThresholds) -> list[Check]:
    per = _voxels(s)
    if per is None:
        return [Check("voxels seen by both sources", "not available", "–", "fail")]
    voxels, lidar, photo = per
    both = max(lidar + photo - voxels, 0.0)  # every voxel has at least one source
    figure = _of(both, voxels).replace(" (", " voxels (", 1)
    band = th.fuse_both_share
    return [judged("voxels seen by both sources", both / voxels, band, fmt.share, figure)]


def _metrics(s: StageView, run: RunView, th: QualityThresholds) -> list[Check]:
    d = s.json("metrics") or {}
    checks: list[Check] = []
    reg = d.get("registration")
    if isinstance(reg, dict):
        checks += [
            judged(
                "rotation error vs truth", _num(reg, "rotation_deg"), th.truth_rotation_deg, fmt.deg
            ),
            judged(
                "translation error vs truth",
                _num(reg, "translation_rel"),
                th.truth_translation_share,
                lambda v: fmt.share(v, 2),
                f"{fmt.length_m(_num(reg, 'translation'))} "
                f"({fmt.share(_num(reg, 'translation_rel'), 2)} of the object)",
            ),
            judged(
                "scale error vs truth", _scale_pct(reg), th.truth_scale_pct, lambda v: fmt.pct(v, 3)
            ),
        ]
    for obj in d.get("objects") or []:
        worst = max((abs(float(r["pct_diff"])) for r in obj.get("sizes", [])), default=None)
        checks.append(
            judged(
                f"size of {obj.get('name', 'object')} vs truth",
                worst,
                th.truth_size_pct,
                lambda v: fmt.pct(v, 2),
                f"worst dimension {fmt.pct(worst, 2)}",
            )
        )
    c2c = d.get("c2c")
    if isinstance(c2c, dict):
        checks.append(
            judged(
                f"F-score at τ = {fmt.length_m(_num(c2c, 'tau'))}",
                _num(c2c, "fscore"),
                th.c2c_fscore,
                fmt.ratio,
            )
        )
    if not checks:
        knn = _num(d.get("knn"), "mean")
        checks.append(
            completed(
                "no truth or reference to judge against", f"mean kNN distance {fmt.length_m(knn)}"
            )
        )
    return checks


def _scale_pct(reg: dict[str, Any]) -> float | None:
    v = _num(reg, "scale_rel")
    return None if v is None else 100.0 * abs(v)


CHECKERS: dict[str, Callable[[StageView, RunView, QualityThresholds], list[Check]]] = {
    "synth": _synth,
    "frames": _frames,
    "sfm": _sfm,
    "dense": _dense,
    "align_axes": _align,
    "register": _register,
    "clip": _clip,
    "fuse": _fuse,
    "metrics": _metrics,
}
"""Stage type → its checker. Other types get a row saying they finished."""


def quality_check(
    run: RunView, th: QualityThresholds, writer: str | None = None
) -> list[StageCheck]:
    """One row per configured stage (``writer``, the report stage writing the report, left
    out): its checks and its status, the worst of them."""
    rows = []
    for s in run.stages:
        if s.name == writer or s.type == "report":
            continue
        row = StageCheck(stage=s.name, type=s.type)
        if s.status == "failed":
            row.checks = [Check("stage failed", s.error or "failed", "must finish", "fail")]
        elif not s.finished:
            row.checks = [
                Check("not run", "an earlier stage failed or the run stopped", "–", "not run")
            ]
            row.status = "not run"
            rows.append(row)
            continue
        else:
            checker = CHECKERS.get(s.type)
            row.checks = (
                checker(s, run, th)
                if checker
                else [completed(f"{s.type} stage", f"finished in {fmt.seconds(s.wall_s)}")]
            )
        worst = max((c.status for c in row.checks), key=lambda x: STATUS_ORDER.get(x, 0))
        row.status = "pass" if worst == "info" else worst
        rows.append(row)
    return rows


def verdict(rows: list[StageCheck]) -> str:
    """The run's overall status: the worst row's (``not run`` rows count as fail)."""
    worst = 0
    for r in rows:
        worst = max(worst, STATUS_ORDER.get(r.status, 2))
    return ("pass", "warn", "fail")[worst]
