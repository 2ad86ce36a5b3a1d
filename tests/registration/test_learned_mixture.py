"""DeepGMR's maximum-likelihood solve (numpy, no torch): fusion.registration.learned.mixture."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from fusion.metrics.registration_error import transform_error
from fusion.registration.learned.mixture import (
    Mixture,
    log_likelihood,
    ml_similarity,
    refine_mixture,
)
from fusion.types import Sim3


def _mixture() -> Mixture:
    """Four flat, elongated components (like the patches of a surface), unit-sized cloud."""
    rng = np.random.default_rng(5)
    means = np.array([[0.6, 0.0, 0.0], [-0.4, 0.5, 0.1], [0.0, -0.6, 0.3], [0.1, 0.2, -0.7]])
    covs = []
    for _ in means:
        R = Rotation.random(random_state=rng).as_matrix()
        covs.append(R @ np.diag([0.04, 0.01, 0.0004]) @ R.T)
    return Mixture(np.array([0.3, 0.3, 0.2, 0.2]), means, np.array(covs))


def _sample(mix: Mixture, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    j = rng.choice(len(mix.weights), n, p=mix.weights)
    z = rng.normal(size=(n, 3))
    L = np.linalg.cholesky(mix.covs)
    return mix.means[j] + np.einsum("nik,nk->ni", L[j], z)


T_TRUE = Sim3(
    1.3,
    Rotation.from_euler("xyz", [20.0, -35.0, 60.0], degrees=True).as_matrix(),
    np.array([0.2, -0.1, 0.3]),
)


def _perturbed(T: Sim3, angle_deg: float, scale: float) -> Sim3:
    dR = Rotation.from_rotvec(np.radians(angle_deg) * np.array([0.6, 0.0, 0.8])).as_matrix()
    return Sim3(T.scale * scale, dR @ T.R, T.t + np.array([0.05, 0.0, -0.05]))


def test_ml_recovers_a_known_similarity_from_a_rough_start() -> None:
    """Source points drawn from the mixture and moved by T⁻¹: from 15° and 8 % off, the
    pose comes back within 0.5°, 0.5 % of scale and 0.01 (units of the unit-sized cloud)."""
    mix = _mixture()
    source = T_TRUE.inverse().apply(_sample(mix, 3000, 1))
    r = ml_similarity(source, mix, _perturbed(T_TRUE, 15.0, 1.08))
    e = transform_error(r.T, T_TRUE)
    assert r.converged and r.iterations < 60
    assert e.rotation_deg < 0.5 and e.scale_rel < 0.005 and e.translation < 0.01, e


def test_ml_scale_is_not_drawn_toward_the_means() -> None:
    """Started at the truth, the scale stays within 0.5 %: the volume term of the change of
    variables balances the pull of every point toward its component's mean (without it the
    optimum shrinks the cloud)."""
    mix = _mixture()
    source = T_TRUE.inverse().apply(_sample(mix, 3000, 2))
    r = ml_similarity(source, mix, T_TRUE)
    assert abs(r.T.scale / T_TRUE.scale - 1.0) < 0.005, r.T.scale


def test_ml_without_scale_keeps_the_start_scale_and_says_when_it_did_not_settle() -> None:
    mix = _mixture()
    source = T_TRUE.inverse().apply(_sample(mix, 2000, 3))
    start = _perturbed(T_TRUE, 10.0, 1.0)
    r = ml_similarity(source, mix, start, with_scale=False)
    assert r.T.scale == start.scale
    assert transform_error(r.T, T_TRUE).rotation_deg < 0.5
    short = ml_similarity(source, mix, start, iterations=5, anneal_iterations=5)
    assert not short.converged and short.iterations == 5


def test_the_pose_is_more_likely_after_the_solve() -> None:
    mix = _mixture()
    source = T_TRUE.inverse().apply(_sample(mix, 2000, 4))
    start = _perturbed(T_TRUE, 12.0, 0.95)
    r = ml_similarity(source, mix, start)
    assert r.log_likelihood > log_likelihood(start.apply(source), mix, 0.02) + 0.5
    assert np.isclose(r.log_likelihood, log_likelihood(r.T.apply(source), mix, 0.02))


def test_refine_mixture_sharpens_a_broad_start_onto_the_points() -> None:
    """The network's soft assignments give broad, shifted components: EM on the points
    brings means and covariances back to the density they were drawn from."""
    mix = _mixture()
    points = _sample(mix, 4000, 6)
    broad = Mixture(np.full(4, 0.25), mix.means + 0.08, mix.covs + 0.03 * np.eye(3))
    refined = refine_mixture(points, broad, 30, floor_radii=0.01)
    assert log_likelihood(points, refined, 0.01) > log_likelihood(points, broad, 0.01) + 0.5
    assert np.abs(refined.means - mix.means).max() < 0.03
    assert np.abs(refined.weights - mix.weights).max() < 0.03
    assert np.isclose(refined.weights.sum(), 1.0)


def test_refine_mixture_keeps_a_component_no_point_reaches() -> None:
    mix = _mixture()
    far = Mixture(
        np.r_[mix.weights * 0.9, 0.1],
        np.r_[mix.means, [[50.0, 50.0, 50.0]]],
        np.r_[mix.covs, [np.eye(3) * 0.01]],
    )
    refined = refine_mixture(_sample(mix, 2000, 7), far, 5, floor_radii=0.01)
    assert np.array_equal(refined.means[4], far.means[4])
    assert np.all(np.isfinite(refined.covs)) and np.isclose(refined.weights.sum(), 1.0)
