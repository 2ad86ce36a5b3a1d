from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.geometry import estimate_similarity, random_rotation
from fusion.types import CameraView, Cloud, RegistrationResult, Sim3


def _random_sim3(seed: int) -> Sim3:
    rng = np.random.default_rng(seed)
    return Sim3(float(np.exp(rng.uniform(-3, 3))), random_rotation(rng), rng.normal(0, 100, 3))


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, 2**31 - 1))
def test_sim3_composition_and_inverse_round_trip(seed_a: int, seed_b: int) -> None:
    T_a_b, T_b_c = _random_sim3(seed_a), _random_sim3(seed_b)
    x_c = np.random.default_rng(seed_a ^ seed_b).normal(0, 10, (20, 3))
    composed = (T_a_b @ T_b_c).apply(x_c)
    np.testing.assert_allclose(composed, T_a_b.apply(T_b_c.apply(x_c)), rtol=1e-9, atol=1e-6)
    identity = T_a_b.inverse() @ T_a_b
    np.testing.assert_allclose(identity.matrix, np.eye(4), atol=1e-9)
    np.testing.assert_allclose(T_a_b.inverse().apply(T_a_b.apply(x_c)), x_c, atol=1e-6)
    np.testing.assert_allclose(
        (T_a_b @ T_b_c).matrix, T_a_b.matrix @ T_b_c.matrix, rtol=1e-9, atol=1e-6
    )


def test_sim3_matrix_and_dict_round_trip() -> None:
    T = _random_sim3(7)
    back = Sim3.from_matrix(T.matrix)
    assert back.scale == pytest.approx(T.scale, rel=1e-12)
    np.testing.assert_allclose(back.R, T.R, atol=1e-12)
    np.testing.assert_allclose(back.t, T.t, atol=1e-9)
    again = Sim3.from_dict(T.to_dict())
    np.testing.assert_allclose(again.matrix, T.matrix, atol=1e-12)


def test_sim3_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="positive"):
        Sim3(0.0, np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="det"):
        Sim3.from_matrix(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="scaled rotation"):
        Sim3.from_matrix(np.diag([1.0, 2.0, 3.0, 1.0]))


def test_from_yaw_rotates_about_pivot() -> None:
    pivot = np.array([10.0, 20.0, 5.0])
    T = Sim3.from_yaw(np.pi / 2, pivot)
    np.testing.assert_allclose(T.apply(pivot), pivot, atol=1e-12)
    np.testing.assert_allclose(T.apply(pivot + [1, 0, 0]), pivot + [0, 1, 0], atol=1e-12)
    assert T.rotation_angle_deg() == pytest.approx(90.0)


@pytest.mark.parametrize("with_scale", [True, False])
def test_umeyama_recovers_exact_similarity(with_scale: bool) -> None:
    rng = np.random.default_rng(3)
    truth = _random_sim3(11) if with_scale else Sim3(1.0, random_rotation(rng), rng.normal(size=3))
    src = rng.normal(0, 5, (200, 3))
    est = estimate_similarity(src, truth.apply(src), with_scale=with_scale)
    np.testing.assert_allclose(est.matrix, truth.matrix, rtol=1e-9, atol=1e-7)


def test_umeyama_with_noise_is_close() -> None:
    rng = np.random.default_rng(5)
    truth = _random_sim3(12)
    src = rng.normal(0, 5, (2000, 3))
    dst = truth.apply(src) + rng.normal(0, 0.01 * truth.scale, src.shape)
    est = estimate_similarity(src, dst)
    assert est.scale == pytest.approx(truth.scale, rel=1e-3)
    assert (est.inverse() @ truth).rotation_angle_deg() < 0.05


def test_umeyama_weights_ignore_outliers() -> None:
    rng = np.random.default_rng(6)
    truth = _random_sim3(13)
    src = rng.normal(0, 5, (100, 3))
    dst = truth.apply(src)
    dst[:10] += 1000.0
    w = np.ones(100)
    w[:10] = 0.0
    est = estimate_similarity(src, dst, weights=w)
    np.testing.assert_allclose(est.matrix, truth.matrix, rtol=1e-8, atol=1e-6)


def test_umeyama_rejects_degenerate() -> None:
    line = np.outer(np.arange(10.0), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="degenerate"):
        estimate_similarity(line, line)
    with pytest.raises(ValueError, match="at least 3"):
        estimate_similarity(np.zeros((2, 3)), np.zeros((2, 3)))


def test_cloud_select_concat_transform() -> None:
    rng = np.random.default_rng(0)
    c = Cloud(
        xyz=rng.normal(size=(10, 3)),
        rgb=rng.integers(0, 255, (10, 3)),
        normals=np.tile([0.0, 0.0, 1.0], (10, 1)),
        attributes={"intensity": np.arange(10, dtype=np.uint16)},
    )
    part = c.select(c.attributes["intensity"] < 4)
    assert len(part) == 4 and part.rgb is not None and part.rgb.dtype == np.uint8
    both = Cloud.concat([part, c])
    assert len(both) == 14
    np.testing.assert_array_equal(both.attributes["intensity"][:4], np.arange(4))
    T = Sim3(2.0, random_rotation(rng), np.ones(3))
    moved = c.transformed(T)
    np.testing.assert_allclose(moved.xyz, T.apply(c.xyz))
    assert moved.normals is not None
    np.testing.assert_allclose(np.linalg.norm(moved.normals, axis=1), 1.0, atol=1e-6)
    with pytest.raises(ValueError, match="shape"):
        Cloud(xyz=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="attributes"):
        Cloud(xyz=np.zeros((3, 3)), attributes={"a": np.zeros(2)})


def test_camera_view_projection_and_centre() -> None:
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    R = random_rotation(np.random.default_rng(1))
    centre = np.array([1.0, 2.0, 3.0])
    cam = CameraView("a.jpg", K, 640, 480, R, -R @ centre)
    np.testing.assert_allclose(cam.centre_world, centre, atol=1e-12)
    point = centre + R.T @ np.array([0.0, 0.0, 4.0])  # 4 m straight ahead
    uv, z = cam.project(point[None])
    np.testing.assert_allclose(uv[0], [320, 240], atol=1e-9)
    assert z[0] == pytest.approx(4.0)
    back = CameraView.from_dict(cam.to_dict())
    np.testing.assert_allclose(back.R_cam_world, R)


def test_registration_result_to_dict() -> None:
    r = RegistrationResult(Sim3.identity(), True, 3, 0.9, 0.01, 0.5, {"x": 1})
    d = r.to_dict()
    assert d["converged"] is True and d["T_target_source"]["scale"] == 1.0


def test_open3d_round_trip() -> None:
    from fusion.o3d import from_open3d, to_open3d

    rng = np.random.default_rng(2)
    n = rng.normal(size=(50, 3))
    c = Cloud(
        xyz=rng.normal(size=(50, 3)),
        rgb=rng.integers(0, 256, (50, 3)),
        normals=n / np.linalg.norm(n, axis=1, keepdims=True),
    )
    back = from_open3d(to_open3d(c))
    np.testing.assert_array_equal(back.xyz, c.xyz)
    assert back.rgb is not None and c.rgb is not None and c.normals is not None
    np.testing.assert_array_equal(back.rgb, c.rgb)
    assert back.normals is not None
    np.testing.assert_allclose(back.normals, c.normals, atol=1e-7)
    plain = from_open3d(to_open3d(Cloud(xyz=c.xyz)))
    assert plain.rgb is None and plain.normals is None


@pytest.mark.parametrize(
    ("R", "words"),
    [
        (np.diag([1.0, 1.0, 1.1]), "not orthonormal"),
        (np.diag([1.0, 1.0, -1.0]), "det"),
        (np.array([[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]]), "not orthonormal"),
        (np.full((3, 3), np.nan), "finite"),
        (np.eye(2), "(3, 3)"),
    ],
)
def test_sim3_refuses_a_matrix_that_is_not_a_rotation(R: np.ndarray, words: str) -> None:
    with pytest.raises(ValueError, match=f"Sim3.R.*{words}" if words != "(3, 3)" else r"\(3, 3\)"):
        Sim3(1.0, R, np.zeros(3))


def test_sim3_refuses_non_finite_scale_and_translation() -> None:
    with pytest.raises(ValueError, match="scale"):
        Sim3(float("inf"), np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="Sim3.t.*finite"):
        Sim3(1.0, np.eye(3), [0.0, np.nan, 0.0])


def test_sim3_nearest_re_orthonormalises_a_numerically_composed_rotation() -> None:
    R = random_rotation(np.random.default_rng(3))
    drifted = R + 1e-4 * np.random.default_rng(4).normal(size=(3, 3))
    with pytest.raises(ValueError, match="not orthonormal"):
        Sim3(2.0, drifted, np.ones(3))
    T = Sim3.nearest(2.0, drifted, np.ones(3))
    np.testing.assert_allclose(T.R.T @ T.R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T.R, R, atol=1e-3)
    with pytest.raises(ValueError, match="det"):
        Sim3.nearest(1.0, np.diag([1.0, 1.0, -1.0]), np.zeros(3))
