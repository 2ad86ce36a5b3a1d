"""Regression tests of bugs found in reading the registration code: an identity hint taken as
no hint, checks skipped without a coarse step, probreg's CPD always reporting convergence."""

from __future__ import annotations

import numpy as np
import pytest
from golden import T_TRUE, box_surface, make_pair, perturbed

from fusion.errors import RegistrationFailed
from fusion.geometry import random_rotation
from fusion.registration import RegistrationConfig, build_registrator, register_clouds
from fusion.registration.run import initial_from_hints
from fusion.types import Sim3


def test_an_identity_initial_transform_is_a_hint() -> None:
    """Clouds already in one frame: the identity hint narrows the coarse scale search to the
    hint's scale ×/÷ hint_scale_tolerance instead of the wide search of no hint."""
    pair = make_pair(0.002, seed=3, n_target=20000, n_source=6000)
    source_in_target = T_TRUE.apply(pair.source)
    cfg = RegistrationConfig.model_validate({"hints": {"initial_transform": np.eye(4).tolist()}})
    assert initial_from_hints(cfg.hints) is not None
    assert initial_from_hints(RegistrationConfig().hints) is None
    out = register_clouds(source_in_target, pair.target, cfg)
    assert out.result.diagnostics["coarse"] is not None
    tried = [h["scale"] for h in out.result.diagnostics["coarse"]["hypotheses"]]
    tol = cfg.coarse.model_dump()["hint_scale_tolerance"]  # type: ignore[union-attr]
    assert all(1 / tol - 1e-9 <= s <= tol + 1e-9 for s in tried), tried
    T = out.result.T_target_source
    assert T.rotation_angle_deg() < 0.3 and abs(T.scale - 1) < 0.003


def test_without_a_coarse_step_the_ambiguity_check_still_runs() -> None:
    """A bare box from the true transform with `coarse: null`: a turned restart fits as well,
    so the result is refused as ambiguous (the check used to be skipped)."""
    rng = np.random.default_rng(5)
    box = box_surface(rng, (0.0, 0.0, 0.0), (1.0, 0.6, 0.35), 12000)
    T = Sim3(2.5, random_rotation(rng), np.array([3.0, -1.0, 0.5]))
    cfg = RegistrationConfig.model_validate(
        {"coarse": None, "hints": {"initial_transform": T.matrix.tolist()}}
    )
    with pytest.raises(RegistrationFailed, match="ambiguous"):
        register_clouds(box[:6000] + rng.normal(0, 0.002, (6000, 3)), T.apply(box[6000:]), cfg)


def test_without_a_coarse_step_the_scale_change_check_still_runs() -> None:
    """A hint whose scale is 1.8× off with `coarse: null`: whatever the fine chain does, the
    result is not accepted silently (refused for the scale change or the fit)."""
    pair = make_pair(0.002, seed=3, n_target=20000, n_source=6000)
    hint = Sim3(1.8, np.eye(3), np.zeros(3)) @ T_TRUE
    cfg = RegistrationConfig.model_validate(
        {"coarse": None, "hints": {"initial_transform": hint.matrix.tolist()}}
    )
    try:
        out = register_clouds(pair.source, pair.target, cfg)
    except RegistrationFailed as exc:
        assert exc.exit_code == 4
    else:  # accepted: then only because the chain found the truth without a big scale jump
        ratio = out.result.T_target_source.scale / hint.scale
        assert 1 / 1.5 <= ratio <= 1.5, ratio


def test_probreg_cpd_reports_its_iterations_and_convergence(golden_noisy) -> None:  # type: ignore[no-untyped-def]
    start = perturbed(T_TRUE, deg=4.0, scale=1.03, shift=0.05)
    opts = {"type": "cpd_probreg", "max_points": 500}
    short = build_registrator({**opts, "max_iterations": 2}).register(
        golden_noisy.source, golden_noisy.target, start, resolution=0.03
    )
    assert short.iterations == 2 and not short.converged
    full = build_registrator({**opts, "max_iterations": 200, "tolerance": 1e-3}).register(
        golden_noisy.source, golden_noisy.target, start, resolution=0.03
    )
    assert full.converged and 2 < full.iterations < 200, full.iterations
