"""Self-symmetries of objects and the errors against the nearest equivalent truth."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.geometry import random_rotation
from fusion.metrics.registration_error import transform_error
from fusion.metrics.symmetry import self_symmetries, symmetric_transform_error
from fusion.registration.learned.data import sample_surface
from fusion.synth.meshes import _SHAPES, _merge, box_mesh
from fusion.types import Sim3


def _shape(kind: str, size: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    return _merge([m for _, _, ms in _SHAPES[kind](np.asarray(size)) for m in ms])


def _moved(points: np.ndarray, seed: int) -> tuple[np.ndarray, Sim3]:
    """``points`` in a random rigid frame, and that frame's transform."""
    rng = np.random.default_rng(seed)
    T = Sim3(1.0, random_rotation(rng), rng.uniform(-3, 3, 3))
    return T.apply(points), T


def _half_turn_about(axis: np.ndarray, centre: np.ndarray) -> Sim3:
    a = axis / np.linalg.norm(axis)
    R = 2 * np.outer(a, a) - np.eye(3)
    return Sim3(1.0, R, centre - R @ centre)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_bench_has_a_half_turn_about_its_vertical_axis_in_any_frame(seed: int) -> None:
    bench = sample_surface(_shape("bench", (1.8, 0.5, 0.45)), 4000, np.random.default_rng(seed))
    xyz, T = _moved(bench, seed)
    sym = self_symmetries(xyz)
    assert len(sym) == 2
    assert sym[0].rotation_angle_deg() == 0.0
    # the true one: the bench's own z axis through its centre, in the moved frame
    centre = T.apply(np.array([0.0, 0.0, 0.45 / 2]))
    expected = _half_turn_about(T.R @ np.array([0.0, 0.0, 1.0]), centre)
    assert (sym[1].inverse() @ expected).rotation_angle_deg() < 1.0
    probe = xyz[::97]
    assert np.abs(sym[1].apply(probe) - expected.apply(probe)).max() < 0.02


def test_an_open_box_on_a_square_base_has_quarter_turns() -> None:
    """Bottom face removed (as the generator does): four turns about the vertical only."""
    v, t = box_mesh((-0.5, -0.5, 0.0), (0.5, 0.5, 0.7))
    keep = v[t][:, :, 2].max(axis=1) > 1e-6
    xyz = sample_surface((v, t[keep]), 4000, np.random.default_rng(3))
    angles = sorted(round(S.rotation_angle_deg()) for S in self_symmetries(xyz))
    assert angles == [0, 90, 90, 180]


def test_the_statue_has_no_symmetry() -> None:
    statue = sample_surface(_shape("statue", (0.8, 0.6, 1.8)), 4000, np.random.default_rng(0))
    assert len(self_symmetries(_moved(statue, 4)[0])) == 1


def test_a_slightly_broken_symmetry_is_not_one() -> None:
    """A bench with a post at one end (3 % of its length): no longer the same after a half
    turn, at the default tolerance (0.5 % of the size)."""
    v, t = _shape("bench", (1.8, 0.5, 0.45))
    post = box_mesh((0.8, -0.05, 0.45), (0.9, 0.05, 0.75))
    xyz = sample_surface(_merge([(v, t), post]), 4000, np.random.default_rng(1))
    assert len(self_symmetries(xyz)) == 1


def test_error_is_measured_against_the_nearest_equivalent_truth() -> None:
    rng = np.random.default_rng(5)
    T_true = Sim3(2.0, random_rotation(rng), rng.normal(size=3))
    S = _half_turn_about(np.array([0.0, 0.0, 1.0]), np.array([1.0, 2.0, 0.0]))
    small = Sim3(1.0, random_rotation(np.random.default_rng(1)), np.zeros(3))
    T_est = S @ T_true  # the twin, exactly
    e, k = symmetric_transform_error(T_est, T_true, [Sim3.identity(), S])
    assert k == 1 and e.rotation_deg < 1e-6 and e.translation < 1e-9 and e.scale_rel < 1e-12
    assert transform_error(T_est, T_true).rotation_deg > 179.0
    # without the symmetry it is the plain error
    e1, k1 = symmetric_transform_error(T_est, T_true, [Sim3.identity()])
    assert k1 == 0 and e1 == transform_error(T_est, T_true)
    # a wrong estimate is wrong against every twin
    e2, _ = symmetric_transform_error(small @ T_true, T_true, [Sim3.identity(), S])
    assert e2.rotation_deg == pytest.approx(
        min(
            transform_error(small @ T_true, T_true).rotation_deg,
            transform_error(small @ T_true, S @ T_true).rotation_deg,
        )
    )
    with pytest.raises(ValueError, match="identity"):
        symmetric_transform_error(T_est, T_true, [])
