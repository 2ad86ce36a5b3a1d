"""Side outputs are named after the output they describe, so alignments into one folder keep
their own yaw.json and histogram."""

from __future__ import annotations

import json
from pathlib import Path

from align_data import room_points, write_cloud_las

from fusion.cli import main


def test_two_alignments_into_one_folder_keep_their_own_side_outputs(tmp_path: Path) -> None:
    first, second = tmp_path / "a.las", tmp_path / "b.las"
    write_cloud_las(first, room_points(40_000, 12.0, seed=2))
    write_cloud_las(second, room_points(40_000, 33.0, seed=3))
    out = tmp_path / "out"
    for src in (first, second):
        assert main(["-q", "align-axes", str(src), str(out / f"{src.stem}_aligned.las")]) == 0
    assert not (out / "yaw.json").exists()
    for name, yaw in (("a", 12.0), ("b", 33.0)):
        report = json.loads((out / f"{name}_aligned.yaw.json").read_text())
        assert abs(report["yaw_deg"] - yaw) < 0.1
        assert report["output"] == f"{name}_aligned.las"
        assert (out / f"{name}_aligned.yaw_histogram.png").stat().st_size > 1000


def test_analysis_only_names_the_side_outputs_after_the_input(tmp_path: Path) -> None:
    src = tmp_path / "scan.las"
    write_cloud_las(src, room_points(40_000, 20.0, seed=4))
    assert main(["-q", "align-axes", str(src), "--analyse-only"]) == 0
    report = json.loads((tmp_path / "scan.yaw.json").read_text())
    assert abs(report["yaw_deg"] - 20.0) < 0.1 and report["output"] is None
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "scan.las",
        "scan.yaw.json",
        "scan.yaw_histogram.png",
    ]


def test_the_library_names_side_outputs_after_its_output(tmp_path: Path) -> None:
    from fusion.align import align_axes
    from fusion.parallel import LocalExecutor

    src = tmp_path / "scan.las"
    write_cloud_las(src, room_points(40_000, 20.0, seed=4))
    with LocalExecutor(0) as ex:
        first = align_axes(src, tmp_path / "out" / "a.las", ex)
        second = align_axes(src, tmp_path / "out" / "b.laz", ex)
    assert first.yaw_json == tmp_path / "out" / "a.yaw.json"
    assert second.histogram_png == tmp_path / "out" / "b.yaw_histogram.png"
    assert json.loads(first.yaw_json.read_text())["output"] == "a.las"
