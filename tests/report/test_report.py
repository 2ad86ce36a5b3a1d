"""The HTML report: content, self-containment, and rendering in headless Chromium."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image
from tiny_scene import tiny_scene

from fusion.pipeline import execute, load_plan
from fusion.report import Report, to_html
from fusion.report.view3d import scatter3d_html

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed")

SCENE = tiny_scene(seed=5, yaw_deg=17.0, resolution_deg=0.5)


@pytest.fixture(scope="module")
def report_html(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("report")
    cfg = {
        "name": "r",
        "stages": {
            "scene": {"type": "synth", "scene": SCENE},
            "align": {"type": "align_axes", "min_wall_cells": 5},
            "metrics": {
                "type": "metrics",
                "k": 10,
                "inputs": {"cloud": "align.lidar", "truth": "scene.truth"},
            },
            "report": {"type": "report", "view_points": 5000, "inputs": {"cloud": "align.lidar"}},
        },
    }
    (folder / "cfg.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    execute(load_plan(folder / "cfg.yaml"), folder / "run", progress=False)
    return folder / "run" / "report" / "report.html"


def test_report_has_the_tables_and_is_self_contained(report_html: Path) -> None:
    text = report_html.read_text()
    for needle in (
        "Stages: time and memory",
        "align.T_aligned_lidar",
        "size of bench",
        "yaw_histogram",
        "3D view",
        "Resolved config",
    ):
        assert needle in text, needle
    # No external resources: every src/href of the markup (outside the embedded scripts, whose
    # strings hold e.g. map attributions) is inline (data:) or a fragment.
    markup = re.sub(r"<script[^>]*>.*?</script>", "", text, flags=re.S)
    assert "<script src" not in text
    refs = re.findall(r"""(?:src|href)\s*=\s*["']([^"']+)["']""", markup)
    external = [r for r in refs if not r.startswith(("data:", "#", "javascript:"))]
    assert external == [], external[:5]
    md = report_html.with_name("report.md").read_text()
    assert "| stage | type | status |" in md and "size of bench" in md


def _chromium(args: list[str], tmp: Path) -> subprocess.CompletedProcess[str]:
    assert CHROMIUM is not None
    cmd = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={tmp / 'profile'}",
        "--enable-unsafe-swiftshader",
        "--use-angle=swiftshader",
        "--enable-logging=stderr",
        "--v=0",
        "--virtual-time-budget=15000",
        *args,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)


@needs_chromium
def test_report_renders_without_console_errors(report_html: Path, tmp_path: Path) -> None:
    # Any request leaving the machine would fail to resolve and be logged as a console error.
    proc = _chromium(
        ["--host-resolver-rules=MAP * ~NOTFOUND", "--dump-dom", report_html.as_uri()], tmp_path
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    console = [ln for ln in proc.stderr.splitlines() if ":CONSOLE" in ln]
    errors = [
        ln for ln in console if "Uncaught" in ln or ":ERROR:CONSOLE" in ln or "Failed to load" in ln
    ]
    assert errors == [], errors
    dom = proc.stdout
    assert "gl-container" in dom or "<canvas" in dom  # plotly built its WebGL scene


@needs_chromium
def test_3d_view_is_not_blank(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(3000, 3)) * [3, 2, 1]
    rgb = rng.integers(0, 256, (3000, 3)).astype(np.uint8)
    page = tmp_path / "view.html"
    page.write_text(to_html(Report(title="view", view3d=scatter3d_html(xyz, rgb, title="t"))))
    shot = tmp_path / "shot.png"
    proc = _chromium(["--window-size=1000,900", f"--screenshot={shot}", page.as_uri()], tmp_path)
    assert proc.returncode == 0 and shot.is_file(), proc.stderr[-2000:]
    img = np.asarray(Image.open(shot).convert("RGB")).astype(np.float64)
    view = img[150:800, 50:950]  # below the title, where the plot is drawn
    assert view.std() > 10  # not a blank page
    colours = len(np.unique(view.reshape(-1, 3).astype(np.uint8), axis=0))
    assert colours > 200  # the coloured points are drawn (WebGL worked)


def test_views_by_source_and_by_distance(report_html: Path) -> None:
    """A fused cloud (``source`` attribute) gets a view coloured by source, and a reference a
    view coloured by distance; both are PNG figures of the report."""
    from fusion.report.build import collect
    from fusion.types import Cloud

    rng = np.random.default_rng(0)
    xyz = rng.uniform(0, 2, (3000, 3))
    fused = Cloud(xyz=xyz, attributes={"source": rng.integers(1, 4, 3000).astype(np.uint8)})
    reference = Cloud(xyz=xyz[:1500] + 0.01)
    rep = collect(report_html.parent.parent, fused, "fused.las", 3000, reference=reference)
    titles = [t for t, _ in rep.figures]
    assert any(t.endswith("coloured by source") for t in titles)
    assert any(t.endswith("coloured by distance to the reference") for t in titles)
    for t, png in rep.figures:
        if "coloured by" in t:
            assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
