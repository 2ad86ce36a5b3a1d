"""Fixtures of the synth tests: a small, fast scene with a fixed seed, built once per session."""

from __future__ import annotations

from pathlib import Path

import pytest
from synth_helpers import scan, small_spec

from fusion.synth import SceneOutputs, SceneSpec, SyntheticWorld, build_world, generate_scene
from fusion.types import Cloud


@pytest.fixture(scope="session")
def spec() -> SceneSpec:
    """The small spec."""
    return small_spec()


@pytest.fixture(scope="session")
def world(spec: SceneSpec) -> SyntheticWorld:
    """The small scene, built."""
    return build_world(spec)


@pytest.fixture(scope="session")
def clean_world() -> SyntheticWorld:
    """The small scene without range noise or dropouts."""
    return build_world(small_spec(lidar__range_noise_sigma=0.0, lidar__dropout=0.0))


@pytest.fixture(scope="session")
def clean_scan(clean_world: SyntheticWorld) -> Cloud:
    """The noise-free scan of the small scene (absolute coordinates)."""
    return scan(clean_world)


@pytest.fixture(scope="session")
def noisy_scan(world: SyntheticWorld) -> Cloud:
    """The scan of the small scene with its default noise and dropouts."""
    return scan(world)


@pytest.fixture(scope="session")
def scene(spec: SceneSpec, tmp_path_factory: pytest.TempPathFactory) -> SceneOutputs:
    """The small scene, generated to a temporary folder."""
    out: Path = tmp_path_factory.mktemp("scene")
    return generate_scene(spec, out, progress=False)
