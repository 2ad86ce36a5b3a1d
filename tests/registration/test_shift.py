"""The translation that lays the photographed object onto the scan (``object_shift``)."""

from __future__ import annotations

import numpy as np

from fusion.registration.preprocess import estimate_normals
from fusion.registration.shift import plane_shift
from fusion.synth.interiors import Rect, box_rects


def _bench_on_floor(rng: np.random.Generator, density: float) -> np.ndarray:
    """A 1.5 × 0.4 × 0.45 m box on a 4 × 4 m floor (the floor under the box left out)."""
    floor = [Rect(2, 0.0, (-2, -2), (2, 2))]
    xyz = np.concatenate(
        [r.sample(rng, density) for r in floor + box_rects((-0.75, -0.2, 0.0), (0.75, 0.2, 0.45))]
    )
    under = (np.abs(xyz[:, 0]) < 0.75) & (np.abs(xyz[:, 1]) < 0.2) & (xyz[:, 2] < 1e-9)
    return xyz[~under]


def test_the_shift_of_a_box_on_a_floor_is_recovered_in_all_three_directions() -> None:
    rng = np.random.default_rng(3)
    target = _bench_on_floor(rng, 2500.0)
    resolution = 0.02
    normals = estimate_normals(target, 3 * resolution)
    t_true = np.array([0.009, -0.006, 0.002])
    source = _bench_on_floor(rng, 2500.0)
    source = source + rng.normal(0.0, 0.002, source.shape)
    fit = plane_shift(source - t_true, target, normals, resolution)
    assert fit.constrained == 3
    assert np.linalg.norm(fit.shift - t_true) < 0.0007


def test_a_floor_alone_fixes_only_the_height() -> None:
    """No face across x or y: the shift has no horizontal part, whatever the offset there."""
    rng = np.random.default_rng(4)
    floor = Rect(2, 0.0, (-2, -2), (2, 2))
    target = floor.sample(rng, 2500.0)
    normals = estimate_normals(target, 0.06)
    source = floor.sample(rng, 2500.0) + np.array([0.01, 0.01, -0.004])
    fit = plane_shift(source, target, normals, 0.02)
    assert fit.constrained == 1
    assert abs(fit.shift[2] - 0.004) < 0.0005
    assert np.linalg.norm(fit.shift[:2]) < 1e-9


def test_the_result_is_shifted_onto_the_photographed_object() -> None:
    """A result the room left 11 mm off at a box (rotation and scale right) is moved onto
    the box; with `object_shift` off it stays where it was."""
    from fusion.registration.config import FocusConfig, HintsConfig, RegistrationConfig
    from fusion.registration.run import object_shift, prepare
    from fusion.synth.interiors import room
    from fusion.types import Sim3

    rng = np.random.default_rng(5)
    box = box_rects((0.5, 0.5, 0.0), (1.1, 0.9, 1.0))
    scan = np.concatenate([room(rng).sample(rng, 400.0), *(r.sample(rng, 2000.0) for r in box)])
    source = scan + rng.normal(0.0, 0.002, scan.shape)
    focus = FocusConfig(centre=[0.8, 0.7, 0.5], radius=0.5)
    at_box = np.linalg.norm(source - np.array(focus.centre), axis=1) < 0.5
    for on in (True, False):
        hints = HintsConfig(source_up=[0.0, 0.0, 1.0], source_focus=focus)
        cfg = RegistrationConfig(hints=hints, object_shift=on)
        prep = prepare(source, scan, cfg, 0, ("photo", "scan"))
        T_true = prep.to_target @ prep.to_source.inverse()
        T_off = Sim3(1.0, np.eye(3), np.array([0.008, -0.007, 0.002])) @ T_true
        T = object_shift(prep, T_off, cfg, 0, "scan")
        near = prep.to_source.apply(source[at_box])
        error_m = float(np.linalg.norm(T.apply(near) - T_true.apply(near), axis=1).max())
        if on:
            step = prep.steps[-1]
            assert step["step"] == "object_shift" and step["constrained_directions"] == 3
            assert error_m < 0.0015
        else:
            assert error_m > 0.01
