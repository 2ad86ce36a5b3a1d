"""Helpers shared by the benchmark scripts: run a measurement in a fresh process, print tables."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def run_measured(code: str, *, timeout_s: float = 3600) -> dict[str, Any]:
    """Run Python ``code`` in a fresh interpreter under a ResourceMonitor (this process and its
    children, sampled every 20 ms); the code sets ``result`` (a dict). Returns the dict plus
    ``wall_s`` and ``peak_rss_mb``."""
    wrapper = (
        "import json, sys\n"
        "from fusion.resources import ResourceMonitor\n"
        "result = {}\n"
        "with ResourceMonitor(interval_s=0.02) as _mon:\n"
        + "".join(f"    {line}\n" for line in code.strip().splitlines())
        + "result['wall_s'] = _mon.wall_s\n"
        "result['peak_rss_mb'] = _mon.peak_rss_mb\n"
        "print('@@RESULT@@' + json.dumps(result))\n"
    )
    return run_wrapped(wrapper, timeout_s)


def run_wrapped(wrapper: str, timeout_s: float) -> dict[str, Any]:
    """Run Python source ``wrapper`` (which prints ``@@RESULT@@`` + JSON) in a fresh
    interpreter in the repository; returns the parsed result."""
    proc = subprocess.run(
        [sys.executable, "-c", wrapper],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=REPO,
        check=False,
    )
    for line in proc.stdout.splitlines():
        if line.startswith("@@RESULT@@"):
            return dict(json.loads(line[len("@@RESULT@@") :]))
    raise RuntimeError(f"measurement failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")


def print_table(rows: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str, str]]) -> None:
    """Print rows as an aligned table; columns are (key, header, format)."""
    cells = [[h for _, h, _ in columns]]
    for r in rows:
        cells.append(
            [
                ("" if r.get(k) is None else format(r[k], f))
                if not isinstance(r.get(k), str)
                else str(r[k])
                for k, _, f in columns
            ]
        )
    widths = [max(len(row[i]) for row in cells) for i in range(len(columns))]
    for j, row in enumerate(cells):
        print("  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)))
        if j == 0:
            print("  ".join("-" * w for w in widths))


def write_json(path: Path, data: Any) -> None:
    """Write the benchmark's JSON (creating the folder)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2))
    print(f"\nwrote {path}")
