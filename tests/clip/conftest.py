"""A tiny synthetic scene shared by the clip and fuse tests (generated once per session)."""

from __future__ import annotations

from pathlib import Path

import pytest
from tiny_scene import tiny_scene


@pytest.fixture(scope="session")
def tiny_scene_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny scene with LiDAR colours (the true texture) and 4 photos of 96×72."""
    from fusion.synth import SceneSpec, generate_scene

    spec = tiny_scene(photos=4)
    spec["lidar"]["rgb"] = True
    spec["photos"].update(width=96, height=72)
    out = tmp_path_factory.mktemp("clipfuse_scene")
    generate_scene(SceneSpec.model_validate(spec), out, progress=False)
    return out
