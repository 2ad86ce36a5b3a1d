"""Failure detection: refuse a registration whose quality figures fail the configured checks."""

from __future__ import annotations

import math

from fusion.errors import RegistrationFailed
from fusion.registration.config import ChecksConfig
from fusion.types import RegistrationResult


def check_result(
    result: RegistrationResult,
    checks: ChecksConfig,
    *,
    resolution: float,
    coarse: RegistrationResult | None,
) -> None:
    """Raise :class:`RegistrationFailed` (with the diagnostics) when any check fails.

    Checks: fitness ≥ ``min_fitness``; the structure-weighted fitness
    (``diagnostics["structure_fitness"]``) ≥ ``min_structure_fitness``; inlier RMSE ≤
    ``max_rmse`` × ``resolution`` (target units); scale inside ``scale_range``; the coarse
    step (when there is one) converged; no rival alignment (``diagnostics["restart"]``: one
    that ends elsewhere, turned, scaled or slid) nearly as good (ambiguity); the fine chain
    did not change the scale it started from (the coarse step's, or the hint's) by more than
    ``max_fine_scale_change``; no weak direction (``diagnostics["degeneracy"]``).
    """
    T = result.T_target_source
    max_rmse = checks.max_rmse * resolution
    problems = []
    if result.fitness < checks.min_fitness:
        problems.append(
            f"the source was not found in the target: {result.fitness:.0%} of its points lie "
            f"on it (fitness {result.fitness:.3f} below {checks.min_fitness:.3f})"
        )
    structure = result.diagnostics.get("structure_fitness")
    if structure is not None and structure < checks.min_structure_fitness:
        problems.append(
            f"structure-weighted fitness {structure:.3f} below {checks.min_structure_fitness:.3f}"
            " (the surfaces lie on the target but its edges and corners do not)"
        )
    if not result.inlier_rmse <= max_rmse:
        problems.append(f"inlier RMSE {result.inlier_rmse:.4g} above {max_rmse:.4g}")
    lo, hi = checks.scale_range
    if not lo <= T.scale <= hi:
        problems.append(f"scale {T.scale:.4g} outside [{lo:g}, {hi:g}]")
    if coarse is not None and not coarse.converged:
        problems.append(
            "the coarse step did not converge (no consistent hypothesis, or a solve that "
            "did not settle)"
        )
    start_scale = result.diagnostics.get("coarse_scale", T.scale)
    change = math.exp(abs(math.log(T.scale / start_scale)))
    if change > checks.max_fine_scale_change:
        problems.append(f"fine steps changed the scale by ×{change:.3f}")
    cover = result.diagnostics.get("coverage")
    if cover is not None and cover < checks.min_coverage:
        problems.append(
            f"the source was not found in the target: only {cover:.0%} of the target's points "
            f"inside the registered source's extent lie near it (at least "
            f"{checks.min_coverage:.0%} needed)"
        )
    tilt = result.diagnostics.get("tilt_deg")
    if tilt is not None and tilt > checks.max_tilt_deg:
        problems.append(
            f"the result tilts the levelled source by {tilt:.1f}° (its up direction, from the "
            f"cameras' gravity, allows {checks.max_tilt_deg:g}°)"
        )
    # Every problem so far says the search did not end at a right fit; the ones below that
    # a right fit can have (a twin nearly as good, a direction the surfaces do not pin).
    misfit = bool(problems)
    problems += _ambiguity(result, checks)
    degeneracy = result.diagnostics.get("degeneracy")
    if degeneracy and degeneracy["verdict"] == "degenerate":
        problems += [w["words"] for w in degeneracy["weak_directions"]]
    if problems:
        raise RegistrationFailed(
            f"registration refused: {'; '.join(problems)} (fitness {result.fitness:.3f}, "
            f"inlier RMSE {result.inlier_rmse:.4g}, scale {T.scale:.4g})",
            diagnostics={**result.to_dict(), "problems": problems, "misfit": misfit},
        )


def _ambiguity(result: RegistrationResult, checks: ChecksConfig) -> list[str]:
    """The ambiguity problem (a rival alignment, ``diagnostics["restart"]``, nearly as good),
    if any."""
    restart = result.diagnostics.get("restart")
    if not restart or result.fitness <= 0:
        return []
    share = float(restart["share"])
    # A twin must also fit the photographed object at the object's own resolution.
    on_object = restart.get("object_share")
    if share < checks.max_rival_fitness or (
        on_object is not None and float(on_object) < checks.max_rival_fitness
    ):
        return []
    along = restart.get("shift_along")
    axis = "" if along is None else ", ".join(f"{v:.2f}" for v in along)
    where = f" along ({axis}) (a symmetric or repeated structure)" if axis else ""
    also = "" if on_object is None else f" ({float(on_object):.0%} on the photographed object)"
    return [
        f"ambiguous: a restart {restart['rotation_deg']:.1f}° / ×"
        f"{restart['scale_ratio']:.3f} / {restart.get('shift', 0.0):.3g} target units "
        f"away{where} reaches {share:.0%} of the best fitness{also}"
    ]
