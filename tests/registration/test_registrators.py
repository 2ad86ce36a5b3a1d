"""Every registered registrator on the golden pair: tight without noise, looser with noise."""

from __future__ import annotations

import numpy as np
import pytest
from golden import T_TRUE, errors, perturbed

from fusion.registration import build_registrator, known_names, registry

# Fine registrators start from a perturbed truth; rigid ones keep the scale they are given.
SCALE_FREE = {"icp_point_to_point", "cpd", "cpd_probreg"}
COARSE = {"ransac_fpfh", "fgr_fpfh"}
# upright_fpfh searches yaw only: it needs z-up clouds (tests/registration/test_upright.py), and
# the golden pair is turned about a tilted axis.
NEEDS_LEVELLED = {"upright_fpfh"}
# Learned types (committed small models) run with their classical refinement: deepgmr from the
# identity like a coarse step, rpmnet from the perturbed truth like a fine one; with ICP after
# the network the fine tolerances apply.
LEARNED_COARSE = {"deepgmr"}
_REFINE = {"refine": {"type": "icp_point_to_point", "with_scale": True}}
OPTIONS = {
    "icp_point_to_plane": {"with_scale": True},
    "cpd_probreg": {"max_points": 1500, "max_iterations": 40},
    "cpd": {},
    "deepgmr": _REFINE,
    "rpmnet": _REFINE,
}
RESOLUTION = 0.03  # m: the golden target's spacing is about 2 cm


def test_every_builtin_is_registered() -> None:
    assert {
        "ransac_fpfh",
        "fgr_fpfh",
        "icp_point_to_point",
        "icp_point_to_plane",
        "gicp",
        "small_gicp",
        "cpd",
        "cpd_probreg",
        "deepgmr",
        "rpmnet",
    } <= set(known_names())


def _start(name: str):  # type: ignore[no-untyped-def]
    from fusion.types import Sim3

    if name in COARSE:  # no hint: the wide scale search
        return None
    if name in LEARNED_COARSE:
        return Sim3.identity()
    opts = OPTIONS.get(name, {})
    with_scale = opts.get("with_scale") or opts.get("refine", {}).get("with_scale")
    scale = 1.03 if name in SCALE_FREE or with_scale else 1.0
    return perturbed(T_TRUE, deg=4.0, scale=scale, shift=0.05)


@pytest.mark.parametrize("name", sorted(set(registry()) - NEEDS_LEVELLED))
def test_golden_pair_without_noise(name: str, golden_exact) -> None:  # type: ignore[no-untyped-def]
    reg = build_registrator({"type": name, **OPTIONS.get(name, {})})
    res = reg.register(
        golden_exact.source, golden_exact.target, _start(name), resolution=RESOLUTION
    )
    dR, ds, dt = errors(res.T_target_source, T_TRUE)
    if name in COARSE:  # coarse methods: within what a fine step captures
        assert dR < 5.0 and ds < 0.05 and dt < 0.1, (dR, ds, dt)
    elif name == "cpd_probreg":  # subsampled to 1500 points, so not exact
        assert dR < 0.5 and ds < 0.01 and dt < 0.01, (dR, ds, dt)
    elif name == "cpd":  # a mixture of 5k centroids over 12k points: close, not exact
        assert dR < 0.1 and ds < 5e-4 and dt < 2e-3, (dR, ds, dt)
    else:
        assert dR < 0.02 and ds < 2e-4 and dt < 1e-3, (dR, ds, dt)
    assert 0.0 <= res.fitness <= 1.0
    assert res.runtime_s >= 0


@pytest.mark.parametrize("name", sorted(set(registry()) - NEEDS_LEVELLED))
def test_golden_pair_with_noise(name: str, golden_noisy) -> None:  # type: ignore[no-untyped-def]
    reg = build_registrator({"type": name, **OPTIONS.get(name, {})})
    res = reg.register(
        golden_noisy.source, golden_noisy.target, _start(name), resolution=RESOLUTION
    )
    dR, ds, dt = errors(res.T_target_source, T_TRUE)
    if name in COARSE:
        assert dR < 6.0 and ds < 0.06 and dt < 0.15, (dR, ds, dt)
    else:
        assert dR < 0.5 and ds < 0.01 and dt < 0.01, (dR, ds, dt)
    assert np.isfinite(res.fitness) and res.fitness > 0.5
