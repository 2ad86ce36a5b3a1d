"""The photographed object from the cameras (``hints.source_focus``) and its use in telling an
alignment from its twins."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fusion.registration.cameras import camera_focus, read_views
from fusion.registration.challenge import rival_weights, weighted_share
from fusion.registration.config import RegistrationConfig
from fusion.registration.run import Prepared
from fusion.types import CameraView, Sim3
from tests.registration.test_upright import _orbit_cameras, _photo_frame


def test_the_focus_is_the_point_the_cameras_look_at_in_the_photo_frame(tmp_path: Path) -> None:
    centre = np.array([1.0, -2.0, 0.8])
    T_photo_scan = _photo_frame(5)
    _orbit_cameras(tmp_path / "cameras.json", centre, T_photo_scan)
    found = camera_focus(read_views(tmp_path / "cameras.json"), share=0.5)
    assert found is not None
    focus, radius = found
    assert np.linalg.norm(focus - T_photo_scan.apply(centre[None])[0]) < 1e-6
    # the cameras stand 2 m around the centre, 0.7 m above it
    assert np.isclose(radius, 0.5 * np.hypot(2.0, 0.7) * T_photo_scan.scale)


def test_cameras_looking_the_same_way_have_no_focus() -> None:
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    R = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # all looking along +y
    views = [CameraView(f"{k}.jpg", K, 640, 480, R, -R @ [0.5 * k, 0, 1.5]) for k in range(6)]
    assert camera_focus(views) is None


def test_a_twin_that_misses_the_photographed_object_is_no_rival() -> None:
    rng = np.random.default_rng(0)
    room = rng.uniform(-4, 4, (4000, 3))
    obj = rng.uniform(-0.3, 0.3, (400, 3)) + [2.0, 1.0, 0.0]
    xyz = np.concatenate([room, obj])
    focus = (np.array([2.0, 1.0, 0.0]), 1.0)
    weights = rival_weights(xyz, focus)
    assert weights.shape == (len(xyz), 2)
    fits_room_only = np.arange(len(xyz)) < len(room)  # the half-turned room: the object is off
    assert weighted_share(weights[:, :1], fits_room_only) > 0.85  # by structure alone: a twin
    assert weighted_share(weights, fits_room_only) < 0.3  # by the object too: none
    assert weighted_share(weights, np.ones(len(xyz), dtype=bool)) == 1.0
    assert rival_weights(xyz, None).shape == (len(xyz), 1)


def test_the_result_is_refined_on_the_photographed_object_at_its_own_resolution() -> None:
    """A photo cloud of a whole room is prepared coarsely (5,000 points over the room); the
    object's own fit is prepared finer and, started 2 % off in scale, ends near the truth."""
    from fusion.registration.config import FocusConfig, HintsConfig
    from fusion.registration.run import object_refine, prepare
    from fusion.synth.interiors import room

    rng = np.random.default_rng(3)
    scan = room(rng).sample(rng, 400.0)
    centre = np.median(scan, axis=0)
    cfg = RegistrationConfig(
        hints=HintsConfig(
            source_up=[0.0, 0.0, 1.0], source_focus=FocusConfig(centre=centre.tolist(), radius=1.0)
        )
    )
    source = scan + rng.normal(0.0, 0.003, scan.shape)
    prep = prepare(source, scan, cfg, 0, ("photo", "scan"))
    T_true = prep.to_target @ prep.to_source.inverse()  # the centred frames' truth
    T_off = Sim3(1.02, np.eye(3), np.zeros(3)) @ T_true
    T = object_refine(prep, T_off, cfg, 0, "scan")
    step = prep.steps[-1]
    assert step["step"] == "object_refine"
    assert step["resolution"] < 0.7 * max(prep.pt.voxel, prep.ps.voxel)
    assert abs(T.scale / T_true.scale - 1.0) < 0.002
    c = prep.ps.xyz.mean(axis=0, keepdims=True)
    assert np.linalg.norm(T.apply(c) - T_true.apply(c)) < 0.01


def test_the_object_is_fitted_again_while_its_fit_moves_it() -> None:
    """From 5 % off in scale and 10 cm off, the first round moves the source by more than
    half the object's resolution and a second round follows (and stays); from the truth one
    round does."""
    from fusion.registration.config import FocusConfig, HintsConfig
    from fusion.registration.run import prepare, refine_on_object
    from fusion.synth.interiors import room

    rng = np.random.default_rng(3)
    scan = room(rng).sample(rng, 400.0)
    focus = FocusConfig(centre=np.median(scan, axis=0).tolist(), radius=1.0)
    cfg = RegistrationConfig(hints=HintsConfig(source_up=[0.0, 0.0, 1.0], source_focus=focus))
    source = scan + rng.normal(0.0, 0.003, scan.shape)
    rounds = []
    for off in (Sim3(1.05, np.eye(3), np.array([0.1, 0.0, 0.0])), Sim3.identity()):
        prep = prepare(source, scan, cfg, 0, ("photo", "scan"))
        T_true = prep.to_target @ prep.to_source.inverse()
        T = refine_on_object(prep, off @ T_true, cfg, 0, "scan")
        fits = [s for s in prep.steps if s["step"] == "object_refine"]
        rounds.append(len(fits))
        assert fits[-1]["moved"] <= 0.5 * fits[-1]["resolution"]
        assert abs(T.scale / T_true.scale - 1.0) < 0.002
    assert rounds == [2, 1]


def test_the_result_is_polished_on_the_room_around_the_object() -> None:
    """The photo cloud's room is distorted away from the object (2 % per metre beyond 1.6 m,
    as SfM drifts far from where the photos look): the whole clouds' fit is pulled off at the
    object; the polish on the source within `polish_reach` focus radii brings it back."""
    from fusion.registration.config import FocusConfig, HintsConfig
    from fusion.registration.run import object_refine, prepare
    from fusion.synth.interiors import room

    rng = np.random.default_rng(3)
    scan = room(rng).sample(rng, 400.0)
    focus = np.array([0.8, 0.8, 0.5])
    r = np.linalg.norm((scan - focus)[:, :2], axis=1)
    warp = 1.0 + 0.02 * np.clip(r - 1.6, 0.0, None)
    source = focus + (scan - focus) * warp[:, None] + rng.normal(0.0, 0.003, scan.shape)
    at_object = np.linalg.norm(source - focus, axis=1) < 0.75

    def error_at_object_m(polish_points: int | None) -> float:
        hints = HintsConfig(
            source_up=[0.0, 0.0, 1.0], source_focus=FocusConfig(centre=focus.tolist(), radius=0.5)
        )
        cfg = RegistrationConfig(hints=hints, polish_points=polish_points, polish_reach=3.0)
        prep = prepare(source, scan, cfg, 0, ("photo", "scan"))
        T_true = prep.to_target @ prep.to_source.inverse()
        T = object_refine(prep, T_true, cfg, 0, "scan")
        step = prep.steps[-1]
        assert step["step"] == "object_refine"
        assert (step["polish_resolution"] is None) == (polish_points is None)
        near = prep.to_source.apply(source[at_object])
        return float(np.linalg.norm(T.apply(near) - T_true.apply(near), axis=1).max())

    assert error_at_object_m(20_000) < 0.002
    assert error_at_object_m(None) > 0.01  # without the polish the room's distortion wins


def _statue_scan(rng: np.random.Generator, with_step: bool) -> np.ndarray:
    """A 0.8 × 0.6 × 1 m block on a floor between two far walls, with a 0.5 m step against
    one side or none (then it is the same half turned about its axis)."""
    from fusion.synth.interiors import Rect, box_rects

    rects = [Rect(2, 0.0, (-3, -3), (3, 3)), Rect(0, -3.0, (-3, 0), (3, 2.5))]
    rects += [Rect(0, 3.0, (-3, 0), (3, 2.5)), *box_rects((-0.4, -0.3, 0.0), (0.4, 0.3, 1.0))]
    if with_step:
        rects += box_rects((0.4, -0.3, 0.0), (0.9, 0.3, 0.5))
    return np.concatenate([r.sample(rng, 3000.0) for r in rects])


def _statue_case(with_step: bool) -> tuple[Prepared, RegistrationConfig, Sim3, Sim3]:
    """The block photographed from within 1.5 m of its axis, prepared for registration with
    the object as the source's focus: (prep, cfg, T_true, T_twin), T_twin the truth half
    turned about the block's axis."""
    from fusion.registration.config import FocusConfig, HintsConfig
    from fusion.registration.run import prepare

    rng = np.random.default_rng(7)
    scan = _statue_scan(rng, with_step)
    photographed = np.linalg.norm(scan[:, :2], axis=1) < 1.5
    source = scan[photographed] + rng.normal(0.0, 0.003, (int(photographed.sum()), 3))
    focus = FocusConfig(centre=[0.0, 0.0, 0.5], radius=0.5)
    cfg = RegistrationConfig(hints=HintsConfig(source_up=[0.0, 0.0, 1.0], source_focus=focus))
    prep = prepare(source, scan, cfg, 0, ("photo", "scan"))
    T_true = prep.to_target @ prep.to_source.inverse()
    turn = Sim3(1.0, np.diag([-1.0, -1.0, 1.0]), np.zeros(3))  # half a turn about z
    T_twin = prep.to_target @ turn @ prep.to_source.inverse()
    return prep, cfg, T_true, T_twin


def test_a_twin_of_the_object_is_judged_on_the_object_at_its_own_resolution() -> None:
    """The block's half-turned twin about its own axis: with a step on one side the twin
    leaves the step off the scan (no twin); without one it is a true twin."""
    from fusion.registration.run import object_rival_share

    shares = []
    for with_step in (True, False):
        prep, cfg, T_true, T_twin = _statue_case(with_step)
        share = object_rival_share(prep, T_true, T_twin, cfg, 0, "scan")
        assert share is not None
        shares.append(share)
    with_step_share, symmetric_share = shares
    assert with_step_share < 0.9
    assert symmetric_share >= cfg.checks.max_rival_fitness  # a true twin stays ambiguous


def test_a_rival_that_fits_the_object_better_takes_the_winners_place() -> None:
    """The block with a step, its half-turned twin the winner and the truth its rival: judged
    on the object the rival fits where the twin does not, and wins."""
    from fusion.registration.challenge import Challenge
    from fusion.registration.run import judge_rival_on_object

    prep, cfg, T_true, T_twin = _statue_case(with_step=True)
    restart = {"share": 0.99, "fitness": 0.9, "scale_ratio": 1.0, "rotation_deg": 180.0}
    challenged = Challenge(T=T_twin, start_scale=1.0, restart=restart, rival_T=T_true)
    judge_rival_on_object(prep, challenged, cfg, 0, "scan")
    assert (challenged.T.inverse() @ T_true).rotation_angle_deg() < 1.0
    assert challenged.rival_T is T_twin
