"""The HTML report: content and order, self-containment, and rendering in headless Chromium."""

from __future__ import annotations

import io
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image
from report_runs import make_run
from tiny_scene import tiny_scene

from fusion.cli import main
from fusion.pipeline import execute, load_plan
from fusion.report import Figure, Report, report_run, to_html
from fusion.report.view3d import scatter3d_html

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed")

SCENE = tiny_scene(seed=5, yaw_deg=17.0, resolution_deg=0.5)
SCREEN = (1400, 900)
FILE_SUFFIXES = {"las", "laz", "ply", "json", "png", "html", "md", "yaml", "jpg", "avi", "txt"}


@pytest.fixture(scope="module")
def report_html(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real (tiny) pipeline run ending with the report stage."""
    folder = tmp_path_factory.mktemp("report")
    cfg = {
        "name": "r",
        "stages": {
            "scene": {"type": "synth", "scene": SCENE},
            "align": {"type": "align_axes", "min_wall_cells": 5},
            "metrics": {
                "type": "metrics",
                "k": 10,
                # the truth placed in the aligned cloud's frame by the alignment
                "inputs": {
                    "cloud": "align.lidar",
                    "truth": "scene.truth",
                    "alignment": "align.yaw",
                },
            },
            "report": {"type": "report", "view_points": 5000, "inputs": {"cloud": "align.lidar"}},
        },
    }
    (folder / "cfg.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    execute(load_plan(folder / "cfg.yaml"), folder / "run", progress=False)
    return folder / "run" / "report" / "report.html"


@pytest.fixture(scope="module")
def demo_like(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The report of a hand-made demo-like run (every stage type, a fused LAS cloud)."""
    run = make_run(tmp_path_factory.mktemp("demo"), align_confidence=0.41)
    html_path, _ = report_run(run, writer="report")
    return html_path


class _Text(HTMLParser):
    """The visible text of a page up to its first <details> (scripts and styles skipped)."""

    def __init__(self) -> None:
        super().__init__()
        self.parts: list[str] = []
        self.skip = 0
        self.done = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.done = self.done or tag == "details"
        self.skip += tag in ("script", "style")

    def handle_endtag(self, tag: str) -> None:
        self.skip -= tag in ("script", "style")

    def handle_data(self, data: str) -> None:
        if not self.skip and not self.done:
            self.parts.append(data)


def _text_above_details(page: str) -> str:
    parser = _Text()
    parser.feed(page)
    return " ".join(parser.parts)


def _dotted_keys(text: str) -> list[str]:
    found = re.findall(r"\b[A-Za-z_]\w*\.[A-Za-z_]\w*\b", text)
    return [k for k in found if k.rsplit(".", 1)[1].lower() not in FILE_SUFFIXES]


def _assert_self_contained(text: str) -> None:
    # Every src/href of the markup (outside the embedded scripts, whose strings hold e.g. map
    # attributions) is inline (data:) or a fragment.
    markup = re.sub(r"<script[^>]*>.*?</script>", "", text, flags=re.S)
    assert "<script src" not in text
    refs = re.findall(r"""(?:src|href)\s*=\s*["']([^"']+)["']""", markup)
    external = [r for r in refs if not r.startswith(("data:", "#", "javascript:"))]
    assert external == [], external[:5]


def test_pipeline_report_leads_with_the_answers_and_is_self_contained(report_html: Path) -> None:
    text = report_html.read_text()
    order = [
        text.index(s)
        for s in (
            "id='quality-check'",
            "id='picture'",
            "3D view",
            "Size of the bench",
            "<details",
            "Stages: time and memory",
            "Resolved config",
        )
    ]
    assert order == sorted(order)
    assert "histogram of the wall directions" in text
    assert "running" not in _text_above_details(text)  # the report stage's run is complete
    assert "r: complete" in text and "writing this report" in text
    _assert_self_contained(text)
    assert report_html.stat().st_size <= 10_000_000
    md = report_html.with_name("report.md").read_text()
    assert md.index("## Summary") < md.index("## Quality check") < md.index("Size of the bench")
    assert "| stage | type | status |" in md


def test_demo_like_report_has_no_raw_keys_above_the_details(demo_like: Path) -> None:
    text = demo_like.read_text()
    visible = _text_above_details(text)
    assert _dotted_keys(visible) == []
    manifest = json.loads((demo_like.parents[1] / "manifest.json").read_text())
    for stage in manifest["stages"]:
        for key in stage["metrics"]:  # raw identifiers: timings_s, cloud_kept, statue.length_m
            if "_" in key or "." in key:
                assert re.search(rf"\b{re.escape(key)}\b", visible) is None, key
    # ... while the details keep them (e.g. the clip stage's memory figures).
    assert "memory.estimate_bytes" in text[text.index("<details") :]
    assert _dotted_keys("see timings_s.extraction and fused.las") == ["timings_s.extraction"]


def test_demo_like_report_sections_and_print_stylesheet(demo_like: Path) -> None:
    text = demo_like.read_text()
    assert demo_like.stat().st_size <= 10_000_000
    assert "WGS 84 / UTM zone 32N (EPSG:32632)" in text
    assert "fused.las: 20,000 points" in text
    assert "(500,000.00, 5,400,000.00, 100.00) m" in text  # the offset, stated once
    assert text.count("5,400,000") == 1
    # The registered transform's translation is shown in local coordinates.
    assert "1.400 m, -0.600 m, 0.900 m" in text
    assert "Registration uncertainty, 1σ" in text and "Registration against the truth" in text
    assert "Cloud-to-cloud distances of fused.las" in text
    # Print: the 3D view is screen-only, its picture printed instead; no table cut.
    css = text[text.index("<style>") : text.index("</style>")]
    assert "@media print" in css and "break-inside:avoid" in css
    assert "id='view3d-section' class='screen-only'" in text
    assert "<div class='print-only'><h2>3D view</h2><figure><img" in text
    # The picture is a real picture of the cloud, not a blank frame.
    png = re.search(r"<img id='picture' alt='[^']*' src='data:image/png;base64,([^']+)'", text)
    assert png is not None
    import base64

    img = np.asarray(Image.open(io.BytesIO(base64.b64decode(png.group(1)))).convert("RGB"))
    assert img.std() > 20 and (img.min(axis=2) < 200).mean() > 0.05
    md = demo_like.with_name("report.md").read_text()
    assert md.index("## Summary") < md.index("## Quality check") < md.index("Registration")
    assert "| align | warn | axis confidence | 0.410 |" in md


def test_fusion_report_writes_a_failed_runs_report(tmp_path: Path) -> None:
    message = "registration refused: ambiguous: a restart 180.0° / ×1.000 away reaches 97% of the"
    run = make_run(tmp_path, fail=("register", "RegistrationFailed", message))
    assert main(["report", str(run), "-q"]) == 0
    text = (run / "report" / "report.html").read_text()
    row = re.search(
        r"<tbody class='stage' data-stage='register' data-status='fail'>.*?</tbody>", text
    )
    assert row is not None and message in row.group(0)
    assert "demo: failed at stage register (RegistrationFailed)" in text
    assert "data-stage='sfm' data-status='pass'>" in text  # what succeeded is reported
    assert "data-stage='fuse' data-status='not run'>" in text
    # Without a fused cloud, the report pictures the best cloud there is (none here).
    assert "No cloud to show." in text
    md = (run / "report" / "report.md").read_text()
    assert f"| register | fail | stage failed | {message} |" in md
    assert main(["report", str(tmp_path / "nope"), "-q"]) == 2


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
        "--hide-scrollbars",
        f"--user-data-dir={tmp / 'profile'}",
        "--enable-unsafe-swiftshader",
        "--use-angle=swiftshader",
        "--enable-logging=stderr",
        "--v=0",
        "--virtual-time-budget=15000",
        *args,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)


_BOXES_JS = """<script>window.addEventListener('load',function(){setTimeout(function(){
var out={};['quality-check','picture','summary','view3d'].forEach(function(id){
var e=document.getElementById(id);if(e){var r=e.getBoundingClientRect();
out[id]=[r.left,r.top,r.right,r.bottom];}});var p=document.createElement('pre');
p.id='boxes';p.textContent=JSON.stringify(out);document.body.appendChild(p);},200);});</script>"""


@pytest.fixture(scope="module")
def first_screen(demo_like: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """Element boxes of the demo-like report laid out at 1400×900 (read back through
    --dump-dom, with any request leaving the machine made to fail), and its screenshot."""
    if CHROMIUM is None:
        pytest.skip("chromium is not installed")
    tmp = tmp_path_factory.mktemp("chromium")
    page = tmp / "boxes.html"
    page.write_text(demo_like.read_text().replace("</body>", _BOXES_JS + "</body>"))
    size = f"--window-size={SCREEN[0]},{SCREEN[1]}"
    dom = _chromium(
        ["--host-resolver-rules=MAP * ~NOTFOUND", size, "--dump-dom", page.as_uri()], tmp
    )
    assert dom.returncode == 0, dom.stderr[-2000:]
    boxes = re.search(r"<pre id=\"boxes\">(.*?)</pre>", dom.stdout)
    assert boxes is not None, dom.stdout[-500:]
    shot = tmp / "shot.png"
    proc = _chromium([size, f"--screenshot={shot}", demo_like.as_uri()], tmp)
    assert proc.returncode == 0 and shot.is_file(), proc.stderr[-2000:]
    return {"boxes": json.loads(boxes.group(1)), "dom": dom, "shot": shot}


@needs_chromium
def test_first_screen_holds_the_quality_check_and_the_picture(
    first_screen: dict[str, object],
) -> None:
    boxes = first_screen["boxes"]
    assert isinstance(boxes, dict)
    for element in ("quality-check", "picture", "summary"):
        left, top, right, bottom = boxes[element]
        assert 0 <= left < right <= SCREEN[0] and 0 <= top < bottom <= SCREEN[1], (element, boxes)
    assert boxes["view3d"][1] > boxes["picture"][1]  # the interactive view follows
    shot = first_screen["shot"]
    assert isinstance(shot, Path)
    img = np.asarray(Image.open(shot).convert("RGB")).astype(np.float64)
    left, top, right, bottom = (int(v) for v in boxes["picture"])
    picture = img[top:bottom, left:right]
    assert picture.std() > 20  # the rendered picture is not blank
    assert len(np.unique(picture.reshape(-1, 3).astype(np.uint8), axis=0)) > 100
    # The warn row of the low-confidence alignment is drawn in the warn colour.
    qc = img[int(boxes["quality-check"][1]) : int(boxes["quality-check"][3])]
    warn = np.all(np.abs(qc - [255, 241, 184]) < 6, axis=2)
    assert warn.sum() > 50


@needs_chromium
def test_report_opens_offline_without_console_errors(first_screen: dict[str, object]) -> None:
    # Any request leaving the machine would fail to resolve and be logged as a console error.
    dom = first_screen["dom"]
    assert isinstance(dom, subprocess.CompletedProcess)
    console = [ln for ln in dom.stderr.splitlines() if ":CONSOLE" in ln]
    errors = [
        ln for ln in console if "Uncaught" in ln or ":ERROR:CONSOLE" in ln or "Failed to load" in ln
    ]
    assert errors == [], errors
    assert "gl-container" in dom.stdout or "<canvas" in dom.stdout  # plotly built its scene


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
    from fusion.report import Shown, collect
    from fusion.types import Cloud

    rng = np.random.default_rng(0)
    xyz = rng.uniform(0, 2, (3000, 3))
    fused = Cloud(xyz=xyz, attributes={"source": rng.integers(1, 4, 3000).astype(np.uint8)})
    reference = Cloud(xyz=xyz[:1500] + 0.01)
    shown = Shown(fused, "fused.las", 3000, reference)
    rep = collect(report_html.parent.parent, shown)
    titles = [f.title for f in rep.figures]
    assert any(t.endswith("coloured by source") for t in titles)
    assert any(t.endswith("coloured by distance to the reference") for t in titles)
    for f in rep.figures:
        if "coloured by" in f.title:
            assert f.png[:8] == b"\x89PNG\r\n\x1a\n" and len(f.png) > 10_000
    assert isinstance(rep.picture, Figure) and rep.picture.id == "picture"


def test_a_failed_run_gets_its_report_from_the_pipeline(tmp_path: Path) -> None:
    """`fusion run` whose alignment is refused (exit 4) still writes the report: the fail row
    quotes the error; `fusion report RUN_DIR` writes the same row after the fact."""
    from fusion.io.las import writer_for_cloud
    from fusion.report import report_failed_run
    from fusion.types import Cloud

    noise = Cloud(xyz=np.random.default_rng(0).uniform(0, 3, (3000, 3)))
    with writer_for_cloud(tmp_path / "noise.las", noise) as w:
        w.write(noise)
    cfg = {
        "name": "f",
        "stages": {
            "align": {"type": "align_axes", "inputs": {"lidar": "noise.las"}},
            "report": {"type": "report"},
        },
    }
    (tmp_path / "cfg.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    run = tmp_path / "run"
    assert main(["run", str(tmp_path / "cfg.yaml"), "--out", str(run), "-q"]) == 4
    html_path = run / "report" / "report.html"
    by_pipeline = html_path.read_text()
    row = re.search(
        r"<tbody class='stage' data-stage='align' data-status='fail'>.*?</tbody>", by_pipeline
    )
    assert row is not None and "found no wall surfaces" in row.group(0)
    assert "f: failed at stage align (AlignmentFailed)" in by_pipeline
    assert "noise.las: 3,000 points" in by_pipeline  # the summary lists the input
    html_path.unlink()
    assert main(["report", str(run), "-q"]) == 0
    assert row.group(0) in html_path.read_text()
    # The hook itself, as execute() calls it: a run without a report stage gets none.
    cfg["stages"].pop("report")
    (tmp_path / "cfg.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    with pytest.raises(Exception, match="no wall surfaces"):
        execute(load_plan(tmp_path / "cfg.yaml"), tmp_path / "bare", on_failure=report_failed_run)
    assert not (tmp_path / "bare" / "report").exists()
