"""The networks themselves: the symmetries each forward pass claims, and learning at all.

DeepGMR-style: rotation-invariant point features → mixtures → Procrustes, so rotating either
input rotates the output transform accordingly (exactly, up to float32). RPM-Net-style: its
features include the points' coordinates (as in the paper), so it is not rotation-equivariant;
what it claims is invariance to the order of the points and, through the registrator's
normalisation, equivariance to translation and scale of either cloud.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

import torch

from fusion.registration.base import build_registrator
from fusion.registration.learned.data import PairSpec, held_out_pairs, network_batch
from fusion.types import Sim3


def _rotation(seed: int) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.random(random_state=seed).as_matrix()


def _angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    c = (np.trace(A.T @ B) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def _batch(points: int, seed: int, n: int = 1, max_rotation_deg: float = 180.0):  # type: ignore[no-untyped-def]
    spec = PairSpec(
        sample_points=(1500, 2000),
        min_overlap=0.8,
        max_noise=0.003,
        max_rotation_deg=max_rotation_deg,
    )
    pairs = held_out_pairs(n, spec, seed)
    return network_batch(pairs, points, np.random.default_rng(seed))


@pytest.mark.parametrize("rotated", ["source", "target"])
def test_deepgmr_forward_is_rotation_equivariant(rotated: str) -> None:
    """Rotating the source by G gives R·Gᵀ (same t); rotating the target gives G·R, G·t."""
    reg = build_registrator({"type": "deepgmr"})
    model = reg.model  # type: ignore[attr-defined]
    xs, xt, *_ = _batch(384, seed=41001)
    G = _rotation(5)
    Gt = torch.as_tensor(G, dtype=torch.float32)
    a, b = torch.as_tensor(xs), torch.as_tensor(xt)
    with torch.no_grad():
        out = model(a, b)
        if rotated == "source":
            moved = model(a @ Gt.T, b)
            R_expected, t_expected = out["R"][0].numpy() @ G.T, out["t"][0].numpy()
        else:
            moved = model(a, b @ Gt.T)
            R_expected, t_expected = G @ out["R"][0].numpy(), G @ out["t"][0].numpy()
    assert _angle_deg(moved["R"][0].numpy(), R_expected) < 0.05
    assert np.allclose(moved["t"][0].numpy(), t_expected, atol=1e-3)
    assert abs(float(moved["s"][0]) - float(out["s"][0])) < 1e-4
    # The assignments themselves do not change (invariant features); in float32 a point whose
    # neighbours tie in distance may pick another one, so a few rows may move a little.
    row_change = (moved["gamma_s"] - out["gamma_s"]).abs().amax(dim=-1)
    assert float((row_change > 1e-3).float().mean()) < 0.01
    assert float(row_change.max()) < 0.1


def test_rpmnet_forward_ignores_point_order() -> None:
    reg = build_registrator({"type": "rpmnet"})
    model = reg.model  # type: ignore[attr-defined]
    xs, xt, *_ = _batch(256, seed=41002)
    a, b = torch.as_tensor(xs), torch.as_tensor(xt)
    perm_s = torch.randperm(a.shape[1], generator=torch.Generator().manual_seed(0))
    perm_t = torch.randperm(b.shape[1], generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        o1 = model(a, b, 3)[-1]
        o2 = model(a[:, perm_s], b[:, perm_t], 3)[-1]
    assert _angle_deg(o1["R"][0].numpy(), o2["R"][0].numpy()) < 0.05
    assert torch.allclose(o1["t"], o2["t"], atol=1e-3)
    assert torch.allclose(o1["s"], o2["s"], atol=1e-4)


@pytest.mark.parametrize("name", ["deepgmr", "rpmnet"])
def test_registrator_is_equivariant_to_a_similarity_of_the_target(name: str) -> None:
    """Map the target by G (scale 7.3, a shift; deepgmr: and any turn): the result is G·T."""
    pair = held_out_pairs(1, PairSpec(max_rotation_deg=30.0, min_overlap=0.8), 41003)[0]
    turn = _rotation(9) if name == "deepgmr" else np.eye(3)
    G = Sim3(7.3, turn, np.array([120.0, -40.0, 3.5]))
    reg = build_registrator({"type": name})
    T = reg.register(pair.source, pair.target, Sim3.identity(), seed=3).T_target_source
    T_g = reg.register(pair.source, G.apply(pair.target), Sim3.identity(), seed=3).T_target_source
    expected = G @ T
    assert (T_g.inverse() @ expected).rotation_angle_deg() < 0.05
    assert abs(T_g.scale / expected.scale - 1) < 1e-4
    c = pair.source.mean(axis=0)
    size = float(np.linalg.norm(np.ptp(pair.target, axis=0))) * G.scale
    assert np.linalg.norm(T_g.apply(c) - expected.apply(c)) < 1e-4 * size


@pytest.mark.parametrize("name", ["deepgmr", "rpmnet"])
def test_a_few_steps_reduce_the_loss_on_a_fixed_batch(name: str) -> None:
    from fusion.registration.learned.hparams import DeepGmrHParams, RpmNetHParams
    from fusion.registration.learned.models import build_model

    torch.manual_seed(0)
    hp = (
        DeepGmrHParams(components=8, neighbours=8, width=16, points=128)
        if name == "deepgmr"
        else RpmNetHParams(neighbours=8, width=16, points=128, train_iterations=2)
    )
    model = build_model(hp)
    rotations = 180.0 if name == "deepgmr" else 45.0  # each model's training regime
    xs, xt, s, R, t = (torch.as_tensor(a) for a in _batch(128, 41004, 4, rotations))

    def loss() -> torch.Tensor:
        if name == "deepgmr":
            return model.loss(model(xs, xt), xs, xt, (s, R, t))
        return model.loss(model(xs, xt, 2), xs, (s, R, t))

    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    first = loss().item()
    for _ in range(60):
        opt.zero_grad()
        value = loss()
        value.backward()
        opt.step()
    with torch.no_grad():
        last = loss().item()
    assert np.isfinite(first) and last < 0.8 * first, (first, last)


@pytest.mark.parametrize("spread", [3.0, 300.0, 60000.0])
def test_fast_sinkhorn_matches_the_log_space_one(spread: float) -> None:
    """Inference runs Sinkhorn as a scaling of the linear kernel; trained networks reach
    affinities of 10⁴ and more (β·α), where an unshifted kernel overflows."""
    from fusion.registration.learned.models import sinkhorn

    torch.manual_seed(0)
    log_a = (torch.rand(2, 300, 280) - 0.3) * spread
    with torch.enable_grad():
        slow = sinkhorn(log_a.clone().requires_grad_(), 5).detach()
    with torch.no_grad():
        fast = sinkhorn(log_a.clone(), 5)
    assert torch.isfinite(fast).all()
    assert torch.allclose(fast, slow, atol=1e-4), (fast - slow).abs().max()
