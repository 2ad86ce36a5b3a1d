"""A run directory under concurrent and killed runs: the run lock refuses a second live run and
takes over a stale lock; a kill at any step of a stage's swap leaves a complete result."""

from __future__ import annotations

import json
import multiprocessing
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pipeline_stages  # noqa: F401  registers the write_lines test stage
import pytest
import yaml

from fusion.pipeline import LOCK_FILE, MANIFEST, execute, load_plan

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
CONFIG = {
    "name": "safety",
    "stages": {
        "first": {"type": "write_lines", "count": 2},
        "second": {"type": "write_lines", "count": 1},
    },
}
# Runs a config in a fresh interpreter with the test stages; argv: CONFIG RUN_DIR [--set ...].
RUN = (
    "import sys, pipeline_stages\n"
    "from fusion.cli import main\n"
    "sys.exit(main(['-q', 'run', sys.argv[1], '--out', sys.argv[2], *sys.argv[3:]]))\n"
)


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": f"{REPO}{os.pathsep}{TESTS}"}


def _popen(script: str, *args: object) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-c", script, *map(str, args)]
    return subprocess.Popen(cmd, env=_env(), stderr=subprocess.PIPE, text=True)


def _write_config(tmp_path: Path, **first: object) -> Path:
    cfg = json.loads(json.dumps(CONFIG))
    cfg["stages"]["first"].update(first)
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


@pytest.mark.slow
def test_a_second_run_into_a_busy_folder_is_refused(tmp_path: Path) -> None:
    release = tmp_path / "release"
    cfg = _write_config(tmp_path, wait_for=str(release))
    run = tmp_path / "run"
    first = _popen(RUN, cfg, run)
    deadline = time.monotonic() + 60
    while not list(run.glob(".first.*")) and time.monotonic() < deadline:
        time.sleep(0.05)  # the first run is inside its first stage
    in_flight = list(run.glob(".first.*"))
    assert in_flight and first.poll() is None
    second = _popen(RUN, cfg, run)
    try:
        _, err = second.communicate(timeout=30)
    finally:
        release.touch()
        if second.poll() is None:
            second.kill()
    assert second.returncode == 2, err
    assert LOCK_FILE in err and f"pid {first.pid}" in err, err
    assert all(p.exists() for p in in_flight)  # the first run's folder was left alone
    _, err = first.communicate(timeout=60)
    assert first.returncode == 0, err
    manifest = json.loads((run / MANIFEST).read_text())
    assert manifest["status"] == "complete"
    assert manifest["command"][-1] == str(run)  # written by the first run only
    assert not (run / LOCK_FILE).exists()


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path: Path) -> None:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    run = tmp_path / "run"
    run.mkdir()
    (run / LOCK_FILE).write_text(f"{dead.pid} on here")
    cfg = _write_config(tmp_path)
    result = execute(load_plan(cfg), run, progress=False)
    assert [r.status for r in result.records] == ["ran", "ran"]
    assert not (run / LOCK_FILE).exists()


def _second_lines(run: Path) -> list[str]:
    record = json.loads((run / "second" / ".stage.json").read_text())
    lines = (run / "second" / record["artefacts"]["text"]).read_text().splitlines()
    assert len(lines) == record["metrics"]["lines"]  # the record matches the folder's content
    return lines


def _run_dying(cfg: Path, run: Path, n: int, mode: str, overrides: list[str]) -> None:
    """In a forked child: run the config, dying (os._exit) just before or after the n-th
    os.replace that touches stage 'second' (its record, its version folder or its link)."""
    real, calls = os.replace, [0]

    def replace(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
        names = (os.path.basename(os.fspath(src)), os.path.basename(os.fspath(dst)))
        touched = any(x == "second" or x.startswith(".second") for x in names)
        touched = touched or ".second." in os.fspath(dst)
        calls[0] += touched
        if touched and calls[0] == n and mode == "before":
            os._exit(9)
        real(src, dst)
        if touched and calls[0] == n and mode == "after":
            os._exit(9)

    os.replace = replace  # type: ignore[assignment]
    try:
        execute(load_plan(cfg, overrides), run, progress=False)
    except BaseException:
        os._exit(1)
    os._exit(0)


@pytest.mark.parametrize("mode", ["before", "after"])
def test_a_kill_at_any_swap_step_keeps_a_complete_result(tmp_path: Path, mode: str) -> None:
    cfg = _write_config(tmp_path)
    base = tmp_path / "base"
    execute(load_plan(cfg), base, progress=False)
    old = _second_lines(base)
    fork = multiprocessing.get_context("fork")
    for n in range(1, 10):
        run = tmp_path / f"run{n}"
        shutil.copytree(base, run, symlinks=True)
        child = fork.Process(target=_run_dying, args=(cfg, run, n, mode, ["second.count=3"]))
        child.start()
        child.join(timeout=120)
        # At this instant (the process is dead) the stage holds the old or the new result.
        lines = _second_lines(run)
        assert lines == old or lines[:3] == [f"second {i} seed=0" for i in range(3)]
        again = execute(load_plan(cfg, ["second.count=3"]), run, progress=False)
        assert len(_second_lines(run)) == 3 + 2
        assert again.records[0].status == "cached"
        if child.exitcode == 0:  # no n-th swap step: every step has been tried
            assert n > 2, "the swap was never interrupted"
            return
        assert child.exitcode == 9
    pytest.fail("more swap steps than expected")
