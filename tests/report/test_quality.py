"""The quality check: pass / warn / fail per stage from the stages' artefacts, thresholds from
the report's config, failed and degraded runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError
from report_runs import make_run

from fusion.report import QualityThresholds, ReportOptions
from fusion.report.quality import StageCheck, quality_check
from fusion.report.run import load_run
from fusion.stages.report import ReportConfig


def _rows(
    tmp_path: Path, th: QualityThresholds | None = None, **kw: object
) -> dict[str, StageCheck]:
    run = load_run(make_run(tmp_path, **kw))  # type: ignore[arg-type]
    return {r.stage: r for r in quality_check(run, th or QualityThresholds(), writer="report")}


def _check(row: StageCheck, label: str) -> tuple[str, str]:
    c = next(c for c in row.checks if c.label.startswith(label))
    return c.status, c.figure


def test_a_good_run_passes_every_stage_with_its_figures(tmp_path: Path) -> None:
    rows = _rows(tmp_path)
    assert list(rows) == ["scene", "sfm", "dense", "align", "register", "clip", "fuse", "metrics"]
    assert {r.status for r in rows.values() if r.stage != "dense"} == {"pass"}
    assert _check(rows["sfm"], "images registered") == ("pass", "24 of 24 (100.0 %)")
    assert _check(rows["align"], "axis confidence")[1] == "0.930"
    assert _check(rows["register"], "inlier RMSE")[1].startswith("4.00 mm (0.40 ×")
    assert _check(rows["register"], "σ translation")[1] == "x 2.00 mm, y 1.00 mm, z 4.00 mm"
    assert _check(rows["fuse"], "voxels seen by both")[1] == "4,000 of 10,000 voxels (40.0 %)"
    assert _check(rows["metrics"], "rotation error vs truth") == ("pass", "0.080°")
    assert _check(rows["clip"], "reference points kept")[1] == "9,500 of 10,000 (95.0 %)"


def test_sfm_that_registered_60_percent_of_the_images_warns(tmp_path: Path) -> None:
    rows = _rows(tmp_path, images_given=20, images_registered=12)
    assert rows["sfm"].status == "warn"
    assert _check(rows["sfm"], "images registered") == ("warn", "12 of 20 (60.0 %)")
    assert rows["align"].status == "pass"


def test_low_confidence_alignment_warns(tmp_path: Path) -> None:
    rows = _rows(tmp_path, align_confidence=0.41)
    assert rows["align"].status == "warn"
    assert _check(rows["align"], "axis confidence") == ("warn", "0.410")


def test_refused_registration_is_a_fail_row_quoting_its_message(tmp_path: Path) -> None:
    message = "registration refused: fitness 0.412 below 0.700 (fitness 0.412, inlier RMSE 0.02)"
    rows = _rows(tmp_path, fail=("register", "RegistrationFailed", message))
    assert rows["register"].status == "fail"
    assert rows["register"].checks[0].figure == message
    assert rows["sfm"].status == rows["align"].status == "pass"  # what succeeded is reported
    assert rows["clip"].status == rows["fuse"].status == "not run"


def test_sigma_and_degeneracy_are_judged_only_where_registration_json_has_them(
    tmp_path: Path,
) -> None:
    flagged = _rows(tmp_path / "a", verdict="accepted_flagged")
    status, words = _check(flagged["register"], "constrained in every direction")
    assert status == "warn" and "sliding along z" in words
    assert flagged["register"].status == "warn"
    plain = _rows(tmp_path / "b", sigma=False)
    labels = [c.label for c in plain["register"].checks]
    assert not any(label.startswith("σ") for label in labels)
    assert "ambiguity margin" in labels


def test_ambiguity_margin_and_fusion_overlap_bands(tmp_path: Path) -> None:
    rows = _rows(tmp_path, rival_share=0.93, both=100)
    assert _check(rows["register"], "ambiguity margin")[0] == "warn"  # 7 % behind the winner
    assert _check(rows["fuse"], "voxels seen by both")[0] == "fail"  # 1 % of the voxels


def test_thresholds_come_from_the_report_config(tmp_path: Path) -> None:
    cfg = ReportConfig.model_validate(
        {"type": "report", "quality": {"sfm_registered_share": {"pass_min": 0.5, "warn_min": 0.4}}}
    )
    rows = _rows(tmp_path, cfg.quality, images_given=20, images_registered=12)
    assert rows["sfm"].status == "pass"
    threshold = next(c.threshold for c in rows["sfm"].checks if c.label == "images registered")
    assert threshold == "pass ≥ 50.0 %, warn ≥ 40.0 %"
    with pytest.raises(ValidationError, match="warn_min"):
        QualityThresholds.model_validate({"align_confidence": {"pass_min": 0.3, "warn_min": 0.5}})
    with pytest.raises(ValidationError, match="extra"):
        ReportOptions.model_validate({"quality": {"sfm_registerd_share": {}}})
    # Every threshold is documented (the docstring becomes the config's help).
    for name, f in QualityThresholds.model_fields.items():
        assert f.description, name


def test_dense_row_judges_points_and_the_share_of_the_object_covered(tmp_path: Path) -> None:
    rows = _rows(tmp_path / "a")  # photo points in 6,000 of the 10,000 fused voxels
    assert _check(rows["dense"], "dense points") == ("pass", "250,000")
    status, figure = _check(rows["dense"], "share of the object covered")
    assert status == "warn" and figure.startswith("6,000 of 10,000 (60.0 %)")
    few = _rows(tmp_path / "b", dense_points=5_000, both=7_000)
    assert _check(few["dense"], "dense points")[0] == "fail"
    assert _check(few["dense"], "share of the object covered")[0] == "pass"
    assert "dense" not in _rows(tmp_path / "c", dense=False)


def test_frames_row_judges_the_frames_kept() -> None:
    from fusion.report.quality import CHECKERS
    from fusion.report.run import RunView, StageView

    def check(kept: int) -> tuple[str, str]:
        s = StageView("frames", "frames", "ran", metrics={"frames_written": kept})
        c = CHECKERS["frames"](s, RunView(Path("."), {"config": {}}, [s]), QualityThresholds())
        return c[0].status, c[0].figure

    assert check(24) == ("pass", "24") and check(5) == ("warn", "5") and check(2)[0] == "fail"


def test_the_picture_leaves_a_rooms_ceiling_out_but_keeps_an_objects_head() -> None:
    from fusion.report.figures import below_ceiling

    rng = np.random.default_rng(0)
    floor = np.column_stack([rng.uniform(0, 6, 4000), rng.uniform(0, 4, 4000), np.zeros(4000)])
    ceiling = floor + [0.0, 0.0, 3.0]
    wall = np.column_stack([rng.uniform(0, 6, 2000), np.zeros(2000), rng.uniform(0, 3, 2000)])
    room = np.concatenate([floor, ceiling, wall])
    keep = below_ceiling(room)
    assert not keep[4000:8000].any() and keep[:4000].all()
    statue = np.column_stack(
        [rng.normal(0, 0.2, 3000), rng.normal(0, 0.2, 3000), rng.uniform(0, 1.8, 3000)]
    )
    assert below_ceiling(np.concatenate([floor[:1000] * 0.3, statue])).all()
