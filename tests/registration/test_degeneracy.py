"""The covariance of a registration and its weak directions: a corridor is refused naming its
axis; a structured pair is accepted with the true error within 3σ per component."""

from __future__ import annotations

import numpy as np
import pytest
from golden import T_TRUE, make_pair

from fusion.errors import RegistrationFailed
from fusion.geometry import random_rotation
from fusion.registration import RegistrationConfig, register_clouds
from fusion.registration.degeneracy import pose_error
from fusion.synth.interiors import corridor
from fusion.types import Sim3


def _corridor_pair(seed: int) -> tuple[np.ndarray, np.ndarray, Sim3, np.ndarray]:
    """A bare corridor along a known horizontal axis: the target a 6 m crop, the source a
    3.5 m sub-crop moved by a similarity; returns source, target, truth, axis."""
    rng = np.random.default_rng(seed)
    yaw = Sim3.from_yaw(0.4)
    pts = yaw.apply(corridor(rng).sample(rng, 1200.0))
    centre = yaw.apply(np.array([10.0, 1.0, 1.2]))
    d = np.linalg.norm(pts - centre, axis=1)
    target = pts[d <= 3.0] + rng.normal(0, 0.002, (int((d <= 3.0).sum()), 3))
    src = pts[d <= 1.75] + rng.normal(0, 0.002, (int((d <= 1.75).sum()), 3))
    T = Sim3(0.4, random_rotation(rng), np.array([5.0, -3.0, 1.0]))  # T_target_source
    return T.inverse().apply(src), target, T, yaw.R[:, 0]


def test_a_corridor_is_refused_naming_its_axis() -> None:
    source, target, _, axis = _corridor_pair(1)
    with pytest.raises(RegistrationFailed) as info:
        register_clouds(source, target)
    degeneracy = info.value.diagnostics["diagnostics"]["degeneracy"]
    assert degeneracy["verdict"] == "degenerate"
    weak = [w for w in degeneracy["weak_directions"] if w["kind"] == "translation"]
    assert weak, degeneracy
    assert abs(float(np.dot(weak[0]["axis"], axis))) > 0.95, (weak[0]["axis"], axis)
    assert "translation along (" in str(info.value) and "not constrained" in str(info.value)
    assert info.value.exit_code == 4


def test_flag_accepts_a_corridor_and_says_so() -> None:
    source, target, T_true, axis = _corridor_pair(2)
    cfg = RegistrationConfig.model_validate(
        {
            "checks": {
                "degeneracy": {"action": "flag"},
                "flip_restarts": False,
                "slide_restarts": False,
            }
        }
    )
    out = register_clouds(source, target, cfg)
    deg = out.result.diagnostics["degeneracy"]
    assert deg["verdict"] == "accepted_flagged"
    assert out.covariance is not None and out.covariance.weak
    err = pose_error(out.result.T_target_source, T_true, out.covariance.pivot)
    # the error across the corridor is small; whatever slid, slid along the axis
    across = err[3:6] - np.dot(err[3:6], axis) * axis
    assert np.linalg.norm(across) < 2 * out.resolution, (err, out.resolution)


def test_a_structured_pair_is_accepted_with_the_error_within_3_sigma() -> None:
    pair = make_pair(0.003, seed=1, n_target=20000, n_source=6000)
    out = register_clouds(pair.source, pair.target)
    rep = out.result.diagnostics
    assert rep["degeneracy"]["verdict"] == "constrained"
    assert out.covariance is not None
    cov = np.asarray(rep["covariance"]["matrix"])
    assert cov.shape == (7, 7) and np.allclose(cov, cov.T)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    err = pose_error(out.result.T_target_source, T_TRUE, out.covariance.pivot)
    sd = np.sqrt(np.diag(cov))
    assert np.all(np.abs(err) <= 3 * sd), (err, sd)
    sigma = rep["sigma"]
    assert len(sigma["rotation_deg"]) == 3 and sigma["scale_pct"] is not None
    assert np.allclose(sigma["translation"], sd[3:6])
    # σ is honest, not vacuous: below a resolution in translation and 0.5° in rotation
    assert max(sigma["translation"]) < out.resolution and max(sigma["rotation_deg"]) < 0.5


def test_with_a_rigid_chain_from_a_hint_the_covariance_has_six_parameters() -> None:
    pair = make_pair(0.003, seed=2, n_target=20000, n_source=6000)
    hint = T_TRUE @ Sim3(1.0, np.eye(3), np.array([0.01, 0.0, 0.0]))
    cfg = RegistrationConfig.model_validate(
        {
            "coarse": None,
            "hints": {"initial_transform": hint.matrix.tolist()},
            "fine": [{"type": "icp_point_to_plane", "with_scale": False}],
        }
    )
    out = register_clouds(pair.source, pair.target, cfg)
    assert np.asarray(out.result.diagnostics["covariance"]["matrix"]).shape == (6, 6)
    assert out.result.diagnostics["sigma"]["scale_pct"] is None


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3, 4])
def test_a_row_of_identical_bays_is_refused_or_resolved_never_wrong(seed: int) -> None:
    from fusion.synth.interiors import make_interior_pair

    p = make_interior_pair(
        "bays",
        np.random.default_rng(seed),
        target_points=30000,
        source_points=8000,
        density_per_m2=1500.0,
    )
    try:
        out = register_clouds(p.source, p.target)
    except RegistrationFailed as exc:
        assert "ambiguous" in str(exc) or "not constrained" in str(exc), str(exc)
        return
    T = out.result.T_target_source
    c = p.source.mean(axis=0)
    moved = float(np.linalg.norm(T.apply(c) - p.T_target_source.apply(c)))
    assert (T.inverse() @ p.T_target_source).rotation_angle_deg() < 1.0
    assert moved < 0.05, moved  # not slid by a bay
