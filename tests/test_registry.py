"""The generic plug-in registry: look-up with "did you mean", the known names in the error,
entry-point plug-ins (a real distribution on sys.path), a broken plug-in skipped, and the four
registries (stages, registrators, clippers, readers/writers) behind their old names."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import pytest

from fusion.errors import ConfigError
from fusion.registry import Registry


def test_lookup_suggests_and_lists_the_known_names() -> None:
    reg: Registry[int] = Registry("widget")
    reg.register("icp_point_to_plane", 1)
    reg.register("gicp", 2)
    assert reg.lookup("gicp") == 2 and reg.names() == ["gicp", "icp_point_to_plane"]
    with pytest.raises(ConfigError) as info:
        reg.lookup("icp_point_to_plan", file="c.yaml", key="fine[0].type")
    text = str(info.value)
    assert "c.yaml" in text and "fine[0].type" in text
    assert "unknown widget type 'icp_point_to_plan'" in text
    assert "did you mean 'icp_point_to_plane'?" in text and "gicp, icp_point_to_plane" in text
    with pytest.raises(ConfigError, match="known types"):
        reg.lookup(None)


def _plugin_dist(root: Path, group: str, entries: dict[str, str]) -> None:
    """A minimal installed distribution: dist-info with entry_points.txt, and its module."""
    (root / "fusion_test_plugin.py").write_text("WIDGET = 42\n")
    info = root / "fusion_test_plugin-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: fusion-test-plugin\nVersion: 1.0\n"
    )
    lines = "\n".join(f"{name} = {target}" for name, target in entries.items())
    (info / "entry_points.txt").write_text(f"[{group}]\n{lines}\n")


def test_entry_point_plugins_load_and_a_broken_one_is_skipped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    group = "fusion.test_widgets"
    entries = {"answer": "fusion_test_plugin:WIDGET", "broken": "no_such_module:X"}
    _plugin_dist(tmp_path, group, entries)
    monkeypatch.syspath_prepend(str(tmp_path))
    reg: Registry[int] = Registry("widget", group=group, builtins=("fusion.stages",))
    reg.register("builtin", 1)
    with caplog.at_level(logging.WARNING):
        assert reg.names() == ["answer", "builtin"]
    assert reg["answer"] == 42
    assert "could not load widget plug-in 'broken'" in caplog.text
    assert "fusion.stages" in sys.modules  # the built-ins were imported on the first look-up


def test_the_four_registries_keep_their_names() -> None:
    from fusion.clip import build_region
    from fusion.clip import known_names as clippers
    from fusion.io import READERS, WRITERS
    from fusion.pipeline import load_stage_types
    from fusion.registration import build_registrator
    from fusion.registration import known_names as registrators

    assert {"synth", "register", "clip", "fuse", "align_axes"} <= set(load_stage_types())
    assert {"ransac_fpfh", "gicp", "deepgmr"} <= set(registrators())
    assert clippers() == ["camera_hull", "camera_plane", "convex_hull"]
    assert {"las", "laz", "ply"} <= set(READERS) and "ply" in WRITERS
    with pytest.raises(ConfigError, match="did you mean 'gicp'"):
        build_registrator({"type": "gicpp"})
    with pytest.raises(ConfigError, match="unknown clipper type 'hull'"):
        build_region({"type": "hull"}, None)  # type: ignore[arg-type]
