from __future__ import annotations

import json
import os
from pathlib import Path

import pipeline_stages
import pytest
import yaml

from fusion.pipeline import MANIFEST, RESOLVED_CONFIG, execute, load_plan

CONFIG = """
name: t
seed: 4
stages:
  first: {type: write_lines, count: 2}
  second: {type: write_lines, count: 1}
"""


def _plan(tmp_path: Path, text: str = CONFIG, overrides: tuple[str, ...] = ()):
    p = tmp_path / "cfg.yaml"
    p.write_text(text)
    return load_plan(p, list(overrides))


def test_run_writes_artefacts_resolved_config_and_manifest(tmp_path: Path) -> None:
    run = tmp_path / "run"
    result = execute(_plan(tmp_path), run, progress=False)
    assert (run / "first" / "lines.txt").read_text().splitlines() == [
        "first 0 seed=4",
        "first 1 seed=4",
    ]
    second = (run / "second" / "lines.txt").read_text().splitlines()
    assert second == ["second 0 seed=4", "first 0 seed=4", "first 1 seed=4"]
    manifest = json.loads((run / MANIFEST).read_text())
    assert manifest["status"] == "complete"
    assert [s["name"] for s in manifest["stages"]] == ["first", "second"]
    for s in manifest["stages"]:
        assert s["wall_s"] >= 0 and s["peak_rss_mb"] > 10
    assert manifest["transforms"]["first.T_b_a"]["scale"] == 2.0
    assert manifest["metrics"]["second"]["lines"] == 3
    assert "numpy" in manifest["packages"]
    resolved = yaml.safe_load((run / RESOLVED_CONFIG).read_text())
    assert resolved["stages"]["second"]["count"] == 1
    assert result.records[0].status == "ran"
    # Each stage is a link to its one version folder; nothing else is left behind (no lock).
    versions = {p.name: os.readlink(p) for p in run.iterdir() if p.is_symlink()}
    assert sorted(versions) == ["first", "second"]
    assert sorted(p.name for p in run.iterdir()) == sorted(
        [".hash_cache.json", MANIFEST, RESOLVED_CONFIG, "first", "second", *versions.values()]
    )


def test_unchanged_stages_are_cached_and_force_recomputes(tmp_path: Path) -> None:
    pipeline_stages.CALLS.clear()
    run = tmp_path / "run"
    execute(_plan(tmp_path), run, progress=False)
    assert pipeline_stages.CALLS == {"first": 1, "second": 1}
    again = execute(_plan(tmp_path), run, progress=False)
    assert [r.status for r in again.records] == ["cached", "cached"]
    assert pipeline_stages.CALLS == {"first": 1, "second": 1}
    # Changing the second stage's config recomputes only it.
    execute(_plan(tmp_path, overrides=("second.count=2",)), run, progress=False)
    assert pipeline_stages.CALLS == {"first": 1, "second": 2}
    # Changing the first stage's config changes its output, so the second reruns too.
    execute(_plan(tmp_path, overrides=("first.count=3",)), run, progress=False)
    assert pipeline_stages.CALLS == {"first": 2, "second": 3}
    execute(_plan(tmp_path, overrides=("first.count=3",)), run, force=True, progress=False)
    assert pipeline_stages.CALLS == {"first": 3, "second": 4}


def test_tampered_artefact_is_recomputed(tmp_path: Path) -> None:
    pipeline_stages.CALLS.clear()
    run = tmp_path / "run"
    execute(_plan(tmp_path), run, progress=False)
    (run / "first" / "lines.txt").write_text("tampered")
    execute(_plan(tmp_path), run, progress=False)
    assert pipeline_stages.CALLS["first"] == 2
    assert "tampered" not in (run / "first" / "lines.txt").read_text()


def test_file_input_change_invalidates_cache(tmp_path: Path) -> None:
    pipeline_stages.CALLS.clear()
    (tmp_path / "in.txt").write_text("v1")
    text = "stages:\n  a: {type: write_lines, inputs: {text: in.txt}}\n"
    run = tmp_path / "run"
    execute(_plan(tmp_path, text), run, progress=False)
    execute(_plan(tmp_path, text), run, progress=False)
    assert pipeline_stages.CALLS["a"] == 1
    (tmp_path / "in.txt").write_text("v2, longer")
    execute(_plan(tmp_path, text), run, progress=False)
    assert pipeline_stages.CALLS["a"] == 2
    assert (run / "a" / "lines.txt").read_text().endswith("v2, longer")


def test_failed_stage_keeps_previous_complete_result(tmp_path: Path) -> None:
    run = tmp_path / "run"
    execute(_plan(tmp_path), run, progress=False)
    before = (run / "second" / "lines.txt").read_text()
    with pytest.raises(RuntimeError, match="asked to fail"):
        execute(
            _plan(tmp_path, overrides=("second.fail=true", "second.count=5")), run, progress=False
        )
    assert (run / "second" / "lines.txt").read_text() == before
    # Only the current version folder stays: the failed run's was removed.
    assert [p.name for p in run.iterdir() if p.name.startswith(".second")] == [
        os.readlink(run / "second")
    ]
    manifest = json.loads((run / MANIFEST).read_text())
    assert manifest["status"] == "failed" and "asked to fail" in manifest["error"]


def test_an_optional_input_set_to_null_stays_unbound(tmp_path: Path) -> None:
    text = CONFIG.replace(
        "second: {type: write_lines, count: 1}",
        "second: {type: write_lines, count: 1, inputs: {text: null}}",
    )
    run = tmp_path / "run"
    execute(_plan(tmp_path, text), run, progress=False)
    assert (run / "second" / "lines.txt").read_text().splitlines() == ["second 0 seed=4"]
