"""The learned registrators with the committed weights, torch-free registration, device."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fusion.errors import InputError
from fusion.registration import build_registrator, known_names
from fusion.types import Sim3

pytest.importorskip("torch")

ICP = {"type": "icp_point_to_plane", "with_scale": True}
"""Refinement of the tests (point-to-plane: unbiased by the independent samplings)."""


def _run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False
    )


def test_registry_and_config_validation_import_no_torch() -> None:
    proc = _run(
        "import sys, fusion, fusion.registration\n"
        "names = fusion.registration.known_names()\n"
        "from fusion.registration.base import validate_registrator_config as v\n"
        "v({'type': 'deepgmr', 'refine': {'type': 'icp_point_to_point'}})\n"
        "v({'type': 'rpmnet', 'iterations': 3})\n"
        "assert {'deepgmr', 'rpmnet'} <= set(names), names\n"
        "assert 'torch' not in sys.modules\n"
    )
    assert proc.returncode == 0, proc.stderr


def test_without_torch_building_names_the_extra() -> None:
    proc = _run(
        "import sys\n"
        "sys.modules['torch'] = None  # import torch now raises ImportError\n"
        "from fusion.errors import MissingDependency\n"
        "from fusion.registration import build_registrator\n"
        "build_registrator({'type': 'ransac_fpfh'})  # classical paths still work\n"
        "for name in ('deepgmr', 'rpmnet'):\n"
        "    try:\n"
        "        build_registrator({'type': name})\n"
        "    except MissingDependency as exc:\n"
        "        assert \"pip install 'fusion[learned]'\" in str(exc), exc\n"
        "        assert name in str(exc)\n"
        "    else:\n"
        "        raise AssertionError('no error')\n"
    )
    assert proc.returncode == 0, proc.stderr


def test_types_are_registered() -> None:
    assert {"deepgmr", "rpmnet"} <= set(known_names())


def test_default_weights_are_the_committed_models() -> None:
    from fusion.registration.learned.common import default_weights

    for name in ("deepgmr", "rpmnet"):
        path = default_weights(name)
        assert path.is_file() and path.parent.name == "weights"
        assert path.stat().st_size < 5_000_000
        reg = build_registrator({"type": name})
        assert Path(reg.weights) == path  # type: ignore[attr-defined]


def test_the_committed_models_say_how_they_run() -> None:
    """rpmnet picks 1,024 spatially even points by default (its checkpoint says so), deepgmr
    its 384 training points at random; the config overrides both."""
    rpm = build_registrator({"type": "rpmnet"})
    assert (rpm.points, rpm.sampling) == (1024, "even")  # type: ignore[attr-defined]
    dgm = build_registrator({"type": "deepgmr"})
    assert (dgm.points, dgm.sampling) == (384, "random")  # type: ignore[attr-defined]
    mine = build_registrator({"type": "rpmnet", "points": 300, "sampling": "random"})
    assert (mine.points, mine.sampling) == (300, "random")  # type: ignore[attr-defined]


def _turn() -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", [30.0, -50.0, 110.0], degrees=True).as_matrix()


def test_even_sampling_leaves_no_holes_where_random_does() -> None:
    """A cloud far denser on one half: a random subset leaves the sparse half with holes, the
    even one covers it (the largest distance from any input point to the subset is smaller)."""
    from scipy.spatial import cKDTree

    from fusion.registration.learned.common import pick_points

    rng = np.random.default_rng(0)
    dense = np.c_[rng.uniform(0, 1, (20_000, 2)), np.zeros(20_000)]
    sparse = np.c_[rng.uniform(1, 2, (1_000, 2)), np.zeros(1_000)]
    xyz = np.vstack([dense, sparse])
    hole = {}
    for sampling in ("random", "even", "even_principal"):
        pick = pick_points(xyz, 500, np.random.default_rng(1), sampling)
        assert pick.shape == (500, 3) and len(np.unique(pick, axis=0)) == 500
        hole[sampling] = cKDTree(pick).query(xyz)[0].max()
        again = pick_points(xyz, 500, np.random.default_rng(1), sampling)
        assert np.array_equal(pick, again)  # the seed decides
    assert max(hole["even"], hole["even_principal"]) < 0.6 * hole["random"], hole
    # even: the same points after a shift and a scale, not after a turn; even_principal:
    # after a turn too (the grid turns with the cloud)
    skewed = xyz + np.c_[np.zeros((len(xyz), 2)), 0.1 * xyz[:, 0] ** 2]  # not flat: 3 axes
    for sampling, turn, same in [
        ("even", np.eye(3), True),
        ("even", _turn(), False),
        ("even_principal", _turn(), True),
    ]:
        G = Sim3(3.0, turn, np.array([5.0, -2.0, 1.0]))
        moved = pick_points(G.apply(skewed), 500, np.random.default_rng(1), sampling)
        first = G.apply(pick_points(skewed, 500, np.random.default_rng(1), sampling))
        assert np.allclose(moved, first) == same, sampling
    assert pick_points(skewed, 500, np.random.default_rng(1), "even_principal").shape == (500, 3)
    # fewer points than asked: all of them, with repeats, either way
    assert pick_points(sparse[:10], 16, rng, "even").shape == (16, 3)


def test_missing_weights_file_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="nowhere.pt.*checkpoint not found"):
        build_registrator({"type": "deepgmr", "weights": str(tmp_path / "nowhere.pt")})


def test_device_auto_picks_cpu_here() -> None:
    import torch

    from fusion.registration.learned.registrator import select_device

    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert select_device("auto").type == expected
    reg = build_registrator({"type": "rpmnet", "device": "auto"})
    assert reg.device.type == expected  # type: ignore[attr-defined]
    if not torch.cuda.is_available():
        from fusion.errors import ConfigError

        with pytest.raises(ConfigError, match="CUDA"):
            select_device("cuda")


def _pair(max_rotation_deg: float, seed: int):  # type: ignore[no-untyped-def]
    from fusion.registration.learned.data import PairSpec, held_out_pairs

    spec = PairSpec(
        max_rotation_deg=max_rotation_deg,
        min_overlap=0.8,
        max_noise=0.003,
        sample_points=(4000, 6000),
    )
    return held_out_pairs(1, spec, seed)[0]


def _errors(T: Sim3, pair) -> tuple[float, float, float]:  # type: ignore[no-untyped-def]
    dR = (T.inverse() @ pair.T_target_source).rotation_angle_deg()
    c = pair.source.mean(axis=0)
    dt = float(np.linalg.norm(T.apply(c) - pair.T_target_source.apply(c))) / pair.object_size
    return dR, abs(T.scale / pair.T_target_source.scale - 1), dt


def test_committed_rpmnet_registers_a_held_out_pair() -> None:
    pair = _pair(30.0, seed=30004)
    alone = build_registrator({"type": "rpmnet"}).register(
        pair.source, pair.target, Sim3.identity()
    )
    dR, ds, dt = _errors(alone.T_target_source, pair)
    assert dR < 3.0 and ds < 0.06 and dt < 0.03, (dR, ds, dt)
    refined = build_registrator({"type": "rpmnet", "refine": ICP}).register(
        pair.source, pair.target, Sim3.identity()
    )
    dR, ds, dt = _errors(refined.T_target_source, pair)
    assert dR < 0.5 and ds < 0.01 and dt < 0.01, (dR, ds, dt)
    assert refined.fitness > 0.8 and refined.diagnostics["network_s"] > 0


def test_committed_deepgmr_registers_held_out_pairs() -> None:
    """12 pairs of any rotation. Measured with the default maximum-likelihood solve: 8 of 12
    within 3° alone (the closed form alone: none, its best 3.4°), 9 of 12 registered (< 0.5°,
    1 %, 1 %) once point-to-plane ICP refines (from the closed form: 6)."""
    from fusion.registration.learned.data import PairSpec, held_out_pairs

    spec = PairSpec(min_overlap=0.8, max_noise=0.003, sample_points=(4000, 6000))
    close, registered = {}, {}
    for solve in ("ml", "closed_form"):
        alone = build_registrator({"type": "deepgmr", "solve": solve})
        refined = build_registrator({"type": "deepgmr", "solve": solve, "refine": ICP})
        close[solve] = registered[solve] = 0
        for pair in held_out_pairs(12, spec, 30003):
            r = alone.register(pair.source, pair.target, Sim3.identity())
            close[solve] += _errors(r.T_target_source, pair)[0] < 3.0
            if solve == "ml":
                d = r.diagnostics
                assert d["solve"] == "ml" and d["ml_iterations"] == r.iterations - 1
                assert r.converged == d["ml_converged"] and d["ml_s"] > 0
            else:
                assert "solve" not in r.diagnostics and r.iterations == 1
            r = refined.register(pair.source, pair.target, Sim3.identity())
            dR, ds, dt = _errors(r.T_target_source, pair)
            registered[solve] += dR < 0.5 and ds < 0.01 and dt < 0.01
            assert r.diagnostics["network_s"] > 0
    assert close["ml"] >= 7 and close["ml"] >= close["closed_form"] + 5, close
    assert registered["ml"] >= 8 and registered["ml"] > registered["closed_form"], registered


def test_deepgmr_ml_starts_from_the_closed_form_and_lands_closer() -> None:
    """The `ml` solve reports where it started (the closed form's answer, in the clouds'
    frames, the same as `solve: closed_form` gives) and ends nearer the truth, with more
    of the source on the target."""
    pair = _pair(180.0, seed=30011)
    ml = build_registrator({"type": "deepgmr"}).register(
        pair.source, pair.target, Sim3.identity(), seed=2
    )
    closed = build_registrator({"type": "deepgmr", "solve": "closed_form"}).register(
        pair.source, pair.target, Sim3.identity(), seed=2
    )
    start = np.array(ml.diagnostics["closed_form_matrix"])
    assert np.allclose(start, closed.T_target_source.matrix, atol=1e-9)
    assert _errors(ml.T_target_source, pair)[0] < min(3.0, _errors(closed.T_target_source, pair)[0])
    assert ml.fitness > closed.fitness
