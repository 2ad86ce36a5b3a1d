"""A refusal that says the place was not found is searched again with another seed; one
that says the fit is ambiguous or degenerate is not."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.errors import RegistrationFailed
from fusion.registration import run
from fusion.registration.checks import check_result
from fusion.registration.config import ChecksConfig, RegistrationConfig
from fusion.synth.interiors import room
from fusion.types import RegistrationResult, Sim3


def _result(fitness: float, share: float) -> RegistrationResult:
    restart = {"share": share, "rotation_deg": 180.0, "scale_ratio": 1.0, "shift": 0.0}
    return RegistrationResult(
        T_target_source=Sim3(1.0, np.eye(3), np.zeros(3)),
        converged=True,
        iterations=1,
        fitness=fitness,
        inlier_rmse=0.001,
        runtime_s=0.0,
        diagnostics={"structure_fitness": 0.99, "restart": restart, "coverage": 1.0},
    )


def test_the_refusal_says_whether_the_place_was_not_found() -> None:
    checks = ChecksConfig()
    with pytest.raises(RegistrationFailed) as not_found:
        check_result(_result(0.3, 0.5), checks, resolution=0.01, coarse=None)
    assert not_found.value.diagnostics["misfit"] is True
    with pytest.raises(RegistrationFailed) as twin:
        check_result(_result(0.98, 0.99), checks, resolution=0.01, coarse=None)
    assert twin.value.diagnostics["misfit"] is False
    assert "ambiguous" in str(twin.value)
    check_result(_result(0.98, 0.5), checks, resolution=0.01, coarse=None)  # passes


def test_a_twin_must_also_fit_the_photographed_object() -> None:
    checks = ChecksConfig()
    off_object = _result(0.98, 0.99)
    off_object.diagnostics["restart"]["object_share"] = 0.6  # it leaves the object's detail off
    check_result(off_object, checks, resolution=0.01, coarse=None)  # passes
    on_object = _result(0.98, 0.99)
    on_object.diagnostics["restart"]["object_share"] = 0.97
    with pytest.raises(RegistrationFailed, match="97% on the photographed object"):
        check_result(on_object, checks, resolution=0.01, coarse=None)


def _pair() -> tuple[np.ndarray, np.ndarray, Sim3]:
    rng = np.random.default_rng(1)
    scan = room(rng).sample(rng, 60.0)
    T_photo_scan = Sim3(0.4, np.eye(3), np.array([1.0, 2.0, 0.5]))
    return T_photo_scan.apply(scan), scan, T_photo_scan.inverse()


def test_a_search_refused_as_not_found_runs_again_with_another_seed(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    source, target, T_true = _pair()
    real, seeds = run.register_once, []

    def first_misses(*args: object) -> run.RegistrationOutcome:
        seeds.append(args[3])
        if len(seeds) == 1:  # as when the random search missed the place
            raise RegistrationFailed("registration refused: not found", {"misfit": True})
        return real(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(run, "register_once", first_misses)
    out = run.register_clouds(source, target, RegistrationConfig(), seed=5)
    assert seeds == [5, 5 + 1009]
    attempt = out.result.diagnostics["attempt"]
    assert {k: attempt[k] for k in ("number", "of", "seed")} == {"number": 2, "of": 5, "seed": 1014}
    assert attempt["time_s_all"] >= out.result.runtime_s
    T = out.result.T_target_source
    assert (T_true.inverse() @ T).rotation_angle_deg() < 0.5
    assert T.scale / T_true.scale == pytest.approx(1.0, abs=0.005)


@pytest.mark.parametrize(("misfit", "calls"), [(True, 5), (False, 1)])
def test_refusals_end_after_the_attempts_or_at_once_for_a_twin(
    monkeypatch: pytest.MonkeyPatch, misfit: bool, calls: int
) -> None:
    seeds: list[object] = []

    def refused(*args: object) -> run.RegistrationOutcome:
        seeds.append(args[3])
        raise RegistrationFailed("registration refused: why", {"misfit": misfit})

    monkeypatch.setattr(run, "register_once", refused)
    with pytest.raises(RegistrationFailed) as exc:
        run.register_clouds(np.zeros((5, 3)), np.zeros((5, 3)), RegistrationConfig(), seed=0)
    assert len(seeds) == calls
    assert ("refused in each of 5 attempts" in str(exc.value)) is misfit
    # Without a coarse step the result does not depend on a seed: one attempt.
    seeds.clear()
    with pytest.raises(RegistrationFailed):
        run.register_clouds(
            np.zeros((5, 3)), np.zeros((5, 3)), RegistrationConfig(coarse=None), seed=0
        )
    assert len(seeds) == 1
