"""scripts/aggregate_report.py: a run's registration is right, wrong, refused or failed, and a
refusal never counts as a success."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _script():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location(
        "aggregate_report", REPO / "scripts" / "aggregate_report.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(out: Path, scene: str, rep: int, manifest: dict) -> None:  # type: ignore[type-arg]
    d = out / scene / "default" / f"rep{rep}"
    d.mkdir(parents=True)
    (d / "manifest.json").write_text(json.dumps(manifest))


def _reg(rot: float, scale: float, trans: float) -> dict:  # type: ignore[type-arg]
    m = {"registration_rotation_deg": rot, "registration_scale_rel": scale}
    m["registration_translation_m"] = trans
    return {"status": "complete", "metrics": {"metrics": m}}


def test_outcomes_separate_right_wrong_refused_and_failed(tmp_path: Path) -> None:
    agg = _script()
    _run(tmp_path, "a", 0, _reg(0.02, 0.001, 0.003))
    _run(tmp_path, "a", 1, _reg(179.9, 0.001, 2.4))  # accepted 180° off: wrong
    _run(tmp_path, "b", 0, {"status": "failed", "failed_stage": "register", "error": "refused"})
    _run(tmp_path, "b", 1, {"status": "failed", "failed_stage": "sfm", "error": "too few"})
    _run(tmp_path, "c", 0, {"status": "complete", "metrics": {}})  # no registration: left out
    rows = agg.registration_outcomes(tmp_path)
    assert sorted((r["scene"], r["outcome"]) for r in rows) == [
        ("a", "right"),
        ("a", "wrong"),
        ("b", "failed"),
        ("b", "refused"),
    ]
    _, header, table = agg.registration_table(rows)
    total = dict(zip(header, table[-1], strict=True))
    assert total["runs"] == "4" and total["right"] == "1 (25 %)"
    assert total["refused"] == "1" and total["wrong accepted"] == "1"


def test_size_errors_are_absolute_per_run_before_they_are_averaged() -> None:
    # Two runs of one scene, +1 % and -1 % on the width: a mean over the runs first is 0 %.
    def row(width_pct: float, length_pct: float) -> dict:  # type: ignore[type-arg]
        values = {
            "metrics_fused.bench.width_pct_diff": width_pct,
            "metrics_fused.bench.length_pct_diff": length_pct,
            "metrics.bench.width_pct_diff": 9.0,  # the LiDAR's, not the fused cloud's
        }
        return {"scene": "bench", "variant": "default", "repetition": "rep0", "values": values}

    _, _, table = _script().size_summary([row(1.0, 0.2), row(-1.0, -0.2)])
    assert table[0] == ["bench", "0.60", "1.00", "4"]
    assert table[1][0] == "all (fusion)"
