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
        assert path.is_file() and path.parent.name == "models"
        assert path.stat().st_size < 5_000_000
        reg = build_registrator({"type": name})
        assert Path(reg.weights) == path  # type: ignore[attr-defined]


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
    """12 pairs of any rotation (one is too few: the network alone is coarse, with a median of
    22° on the benchmark). Measured: 6 of 12 within 25° alone, 6 of 12 registered (< 0.5°,
    1 %, 1 %) once point-to-plane ICP refines; an untrained network of the same shape: 3 and
    4."""
    from fusion.registration.learned.data import PairSpec, held_out_pairs

    spec = PairSpec(min_overlap=0.8, max_noise=0.003, sample_points=(4000, 6000))
    alone = build_registrator({"type": "deepgmr"})
    refined = build_registrator({"type": "deepgmr", "refine": ICP})
    close = registered = 0
    for pair in held_out_pairs(12, spec, 30003):
        T = alone.register(pair.source, pair.target, Sim3.identity()).T_target_source
        close += _errors(T, pair)[0] < 25.0
        r = refined.register(pair.source, pair.target, Sim3.identity())
        dR, ds, dt = _errors(r.T_target_source, pair)
        registered += dR < 0.5 and ds < 0.01 and dt < 0.01
        assert r.diagnostics["network_s"] > 0
    assert close >= 5 and registered >= 5, (close, registered)
