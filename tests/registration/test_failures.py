"""Pairs that cannot be registered fail loudly; bad inputs are InputErrors; bad configs are
ConfigErrors with key paths."""

from __future__ import annotations

import numpy as np
import pytest
from golden import T_TRUE, errors, make_pair

from fusion.errors import ConfigError, InputError, RegistrationFailed
from fusion.pipeline import plan_run
from fusion.registration import RegistrationConfig, build_registrator, register_clouds


def _plane(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), np.zeros(n)])


def _sphere(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_default_chain_registers_the_golden_pair() -> None:
    pair = make_pair(0.002, seed=3, n_target=30000, n_source=8000)
    out = register_clouds(pair.source, pair.target)
    dR, ds, dt = errors(out.result.T_target_source, T_TRUE)
    assert dR < 0.3 and ds < 0.003 and dt < 0.01, (dR, ds, dt)
    assert out.result.fitness > 0.8
    assert [s["step"] for s in out.steps][:2] == ["preprocess", "coarse:ransac_fpfh"]


def test_plane_against_sphere_fails_with_fitness_and_rmse() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(RegistrationFailed) as info:
        # one attempt: the message is tested here, the second search in test_attempts.py
        register_clouds(_plane(rng, 4000), _sphere(rng, 8000) * 3.0, RegistrationConfig(attempts=1))
    msg = str(info.value)
    assert "fitness" in msg and "RMSE" in msg
    assert info.value.exit_code == 4
    assert "problems" in info.value.diagnostics


def test_no_overlap_fails() -> None:
    rng = np.random.default_rng(1)
    pair = make_pair(0.0, seed=4, n_target=20000, n_source=6000)
    # Target: only the floor far from the boxes, source: only box points (no shared geometry).
    far = pair.target[(pair.target[:, 2] == 0) & (pair.target[:, 0] > 1.6)]
    boxes = pair.source[T_TRUE.apply(pair.source)[:, 2] > 0.05]
    del rng
    with pytest.raises(RegistrationFailed, match="fitness"):
        register_clouds(boxes, far, RegistrationConfig(attempts=1))


@pytest.mark.parametrize(
    "source",
    [np.empty((0, 3)), np.full((100, 3), np.nan), np.ones((100, 2))],
    ids=["empty", "nan", "wrong-shape"],
)
def test_bad_inputs_are_input_errors(source: np.ndarray) -> None:
    rng = np.random.default_rng(2)
    with pytest.raises(InputError):
        register_clouds(source, _sphere(rng, 500))


def test_one_nan_point_is_an_input_error() -> None:
    rng = np.random.default_rng(3)
    src = _sphere(rng, 500)
    src[17, 1] = np.nan
    with pytest.raises(InputError, match="1 of 500 points have NaN"):
        register_clouds(src, _sphere(rng, 500))


def _plan(register: dict) -> None:  # type: ignore[type-arg]
    plan_run(
        {
            "stages": {
                "register": {"inputs": {"photo_cloud": __file__, "lidar": __file__}, **register}
            }
        },
        source="demo.yaml",
    )


def test_config_errors_have_key_paths() -> None:
    with pytest.raises(ConfigError) as info:
        _plan({"fine": [{"type": "icp_point_to_point", "max_iterations": -3}]})
    assert str(info.value) == (
        "demo.yaml: stages.register.fine[0].max_iterations: expected a positive integer, got -3"
    )
    with pytest.raises(ConfigError, match=r"stages\.register\.coarse\.type: unknown registrator"):
        _plan({"coarse": {"type": "ransak"}})
    with pytest.raises(ConfigError, match="known types: .*gicp.*ransac_fpfh"):
        _plan({"fine": [{"type": "nope"}]})
    with pytest.raises(ConfigError, match=r"fine\[1\]\.maxiter: unknown key 'maxiter'; did you"):
        _plan({"fine": [{"type": "gicp"}, {"type": "gicp", "maxiter": 3}]})


def test_build_registrator_unknown_type_lists_known() -> None:
    with pytest.raises(ConfigError, match="known types: cpd, cpd_probreg"):
        build_registrator({"type": "icp"})


def test_resolved_config_keeps_registrator_options() -> None:
    cfg = RegistrationConfig.model_validate({"fine": [{"type": "cpd", "w": 0.2}]})
    dumped = cfg.model_dump()
    assert dumped["fine"][0]["w"] == 0.2 and "knn" in dumped["fine"][0]
    assert dumped["coarse"]["type"] == "ransac_fpfh" and "max_iterations" in dumped["coarse"]


def test_hints_pairs_give_the_initial_transform() -> None:
    from fusion.registration.run import initial_from_hints

    rng = np.random.default_rng(5)
    src = rng.normal(size=(5, 3))
    cfg = RegistrationConfig.model_validate(
        {"hints": {"source_points": src.tolist(), "target_points": T_TRUE.apply(src).tolist()}}
    )
    T = initial_from_hints(cfg.hints)
    assert np.allclose(T.matrix, T_TRUE.matrix, atol=1e-9)


def test_a_symmetric_object_is_refused_as_ambiguous() -> None:
    """A bare box (symmetric under half turns about its three axes) cannot be registered
    uniquely: a restart from a turned start fits as well, and the result is refused."""
    from golden import box_surface

    from fusion.geometry import random_rotation
    from fusion.types import Sim3

    rng = np.random.default_rng(5)
    box = box_surface(rng, (0.0, 0.0, 0.0), (1.0, 0.6, 0.35), 12000)
    T = Sim3(2.5, random_rotation(rng), np.array([3.0, -1.0, 0.5]))
    with pytest.raises(RegistrationFailed, match="ambiguous"):
        register_clouds(box[:6000] + rng.normal(0, 0.002, (6000, 3)), T.apply(box[6000:]))


def test_structure_weights_are_zero_on_planes_and_high_on_scatter() -> None:
    from fusion.registration.challenge import structure_weights

    rng = np.random.default_rng(6)
    w = structure_weights(np.vstack([_plane(rng, 2000), rng.normal(size=(500, 3)) + 5.0]))
    assert np.median(w[:2000]) < 1e-6
    assert np.median(w[2000:]) > 0.15
