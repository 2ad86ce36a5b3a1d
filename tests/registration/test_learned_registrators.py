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


@pytest.mark.parametrize("name, max_rot", [("deepgmr", 180.0), ("rpmnet", 30.0)])
def test_committed_model_registers_a_held_out_pair(name: str, max_rot: float) -> None:
    pair = _pair(max_rot, seed=SEEDS[name])
    alone = build_registrator({"type": name}).register(pair.source, pair.target, Sim3.identity())
    dR, ds, dt = _errors(alone.T_target_source, pair)
    lim = ALONE[name]
    assert dR < lim[0] and ds < lim[1] and dt < lim[2], (dR, ds, dt)
    refined = build_registrator({"type": name, "refine": ICP}).register(
        pair.source, pair.target, Sim3.identity()
    )
    dR, ds, dt = _errors(refined.T_target_source, pair)
    assert dR < 0.5 and ds < 0.01 and dt < 0.01, (dR, ds, dt)
    assert refined.fitness > 0.8 and refined.diagnostics["network_s"] > 0


SEEDS = {"deepgmr": 30003, "rpmnet": 30004}
"""Held-out pairs (seeds neither training nor validation draws)."""
ALONE = {"deepgmr": (25.0, 0.12, 0.06), "rpmnet": (3.0, 0.06, 0.03)}
"""Limits (rotation deg, scale share, translation share of the object size) of the network
alone: the errors measured on these pairs (deepgmr 17.4°, 7.7 %, 3.3 %; rpmnet 0.55°,
3.5 %, 1.1 %) with a margin: a coarse result that the refinement then has to fix."""
