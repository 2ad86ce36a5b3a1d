"""Interiors that trap a registration: a row of identical bays started one bay off, a room
started upside down (its floor on the ceiling), a cloud that lies on the target's surfaces but
not on its edges. Each is refused or resolved, never accepted wrong."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fusion.errors import RegistrationFailed
from fusion.geometry import random_rotation
from fusion.registration import RegistrationConfig, register_clouds
from fusion.registration.checks import check_result
from fusion.registration.config import ChecksConfig
from fusion.synth.interiors import Interior, bays, room
from fusion.types import RegistrationResult, Sim3

REPO = Path(__file__).resolve().parents[2]


def _crop_pair(
    scene: Interior, seed: int, density: float = 1500.0
) -> tuple[np.ndarray, np.ndarray, Sim3]:
    """A 3 m target crop about the scene's first source centre and a 1.75 m source sub-crop
    moved by a similarity; returns source, target, T_target_source."""
    rng = np.random.default_rng(seed)
    pts = scene.sample(rng, density)
    c = scene.source_centres[0]
    d = np.linalg.norm(pts - c, axis=1)
    target = pts[d <= 3.0] + rng.normal(0, 0.002, (int((d <= 3.0).sum()), 3))
    src = pts[d <= 1.75] + rng.normal(0, 0.002, (int((d <= 1.75).sum()), 3))
    T = Sim3(0.6, random_rotation(rng), np.array([4.0, -2.0, 1.0]))  # T_target_source
    return T.inverse().apply(src), target, T


def _refused_or_right(source: np.ndarray, target: np.ndarray, start: Sim3, T_true: Sim3) -> str:
    """Register from ``start`` (no coarse step); 'refused', or 'right' when the result is within
    1° and 2 cm of the truth (AssertionError otherwise)."""
    cfg = RegistrationConfig.model_validate(
        {"coarse": None, "hints": {"initial_transform": start.matrix.tolist()}}
    )
    try:
        out = register_clouds(source, target, cfg)
    except RegistrationFailed as exc:
        assert exc.exit_code == 4
        return "refused"
    T = out.result.T_target_source
    err = T.inverse() @ T_true
    shift = float(np.linalg.norm(T.apply(source).mean(0) - T_true.apply(source).mean(0)))
    assert err.rotation_angle_deg() < 1.0 and shift < 0.02, (err.rotation_angle_deg(), shift)
    return "right"


@pytest.mark.slow
def test_a_row_of_bays_started_one_bay_off_is_refused_or_resolved() -> None:
    """The source starts slid by one bay: the slide rivals (scored on the target around every
    rival, not only around the start) find the other bay; the result is refused as ambiguous
    or moved to the truth, never accepted one bay off."""
    scene = bays(np.random.default_rng(3))
    pitch = float(scene.rects[3].offset - scene.rects[2].offset)  # neighbouring partitions
    source, target, T_true = _crop_pair(scene, 4)
    start = Sim3(1.0, np.eye(3), np.array([pitch, 0.0, 0.0])) @ T_true
    _refused_or_right(source, target, start, T_true)


@pytest.mark.slow
def test_a_room_started_upside_down_is_refused_or_turned_right_side_up() -> None:
    """The source starts turned 180° about a horizontal axis at mid-height (floor onto the
    ceiling): the turns about the target's wall and floor normals, settled onto the surfaces,
    and the structure-weighted fitness refuse it or turn it right side up."""
    scene = room(np.random.default_rng(11))
    source, target, T_true = _crop_pair(scene, 12)
    h = float(target[:, 2].max() + target[:, 2].min()) / 2
    c = np.array([*scene.source_centres[0][:2], h])
    R = np.diag([1.0, -1.0, -1.0])  # a half turn about x
    start = Sim3(1.0, R, c - R @ c) @ T_true
    _refused_or_right(source, target, start, T_true)


def test_a_low_structure_weighted_fitness_is_refused() -> None:
    """Planes on planes but edges off: the check names the structure-weighted fitness."""
    result = RegistrationResult(
        T_target_source=Sim3.identity(),
        converged=True,
        iterations=1,
        fitness=0.9,
        inlier_rmse=0.01,
        runtime_s=0.0,
        diagnostics={"structure_fitness": 0.6},
    )
    with pytest.raises(RegistrationFailed, match="structure-weighted fitness 0.600 below 0.900"):
        check_result(result, ChecksConfig(), resolution=0.05, coarse=None)
    result.diagnostics["structure_fitness"] = 0.95
    check_result(result, ChecksConfig(), resolution=0.05, coarse=None)


DEMO = REPO / "runs" / "demo"


@pytest.mark.slow
@pytest.mark.skipif(
    not (DEMO / "sfm" / "sfm" / "photo_cloud.ply").exists(),
    reason="needs the demo run (scripts/demo.sh)",
)
def test_the_demos_sparse_cloud_on_the_whole_scan_is_refused(tmp_path: Path) -> None:
    """`fusion register` of the demo's sparse SfM cloud (7.7k points) onto the whole
    axis-aligned scan without an ROI exited 0 with scale 0.233 (the truth is about 0.93): a
    cloud shrunk to a quarter lies on some surfaces (fitness 0.75) but not on the edges. It
    must exit 4 (or, were it ever found, give a scale near the truth)."""
    from fusion.cli import main

    src, tgt = DEMO / "sfm" / "sfm" / "photo_cloud.ply", DEMO / "align" / "aligned.laz"
    out = tmp_path / "out"
    rc = main(["-q", "register", str(src), str(tgt), "--out", str(out)])
    if rc == 0:
        T = Sim3.from_dict(json.loads((out / "registration.json").read_text())["T_target_source"])
        assert abs(np.log(T.scale / 0.93)) < 0.05, T.scale
    else:
        assert rc == 4


def test_normal_axes_find_a_rooms_floor_and_walls_whatever_their_areas() -> None:
    """The floor's and walls' normals of a turned room crop (walls and floor of alike areas,
    where the eigenvectors of the normals' scatter mix them, plus scattered boxes) come out
    as the axes within 1°, and the six axis turns take each of them, either way, onto +z."""
    from fusion.registration.classical.ransac import axis_turns, normal_axes

    rng = np.random.default_rng(3)
    R = random_rotation(rng)
    floor = np.tile([0.0, 0.0, 1.0], (3000, 1))
    walls = np.concatenate(
        [np.tile([1.0, 0.0, 0.0], (2900, 1)), np.tile([0.0, 1.0, 0.0], (3100, 1))]
    )
    clutter = rng.normal(size=(1500, 3))
    normals = np.concatenate([floor, walls, clutter]) + rng.normal(0, 0.02, (10500, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    normals[rng.random(len(normals)) < 0.5] *= -1.0  # normals come either way
    axes = normal_axes(normals @ R.T)
    found = np.degrees(np.arccos(np.clip(np.abs(axes.T @ R), 0.0, 1.0)))  # axis k vs truth j
    assert np.all(found.min(axis=1) < 1.0), found
    ups = [
        T @ (sign * axes[:, a])
        for T, (a, sign) in zip(
            axis_turns(axes), [(a, s) for a in range(3) for s in (1.0, -1.0)], strict=True
        )
    ]
    assert np.allclose(ups, [0.0, 0.0, 1.0], atol=1e-9)
