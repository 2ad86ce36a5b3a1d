from __future__ import annotations

import hashlib
import json
from pathlib import Path

import laspy
import numpy as np
import pytest
from align_data import OFFSET, cylinder_points, room_points, write_cloud_las

from fusion.align import YawParams, align_axes, analyse_file
from fusion.align.axes import FUSION_VLR_USER_ID
from fusion.cli import main
from fusion.io import write_cloud
from fusion.io.las import read_las
from fusion.parallel import DaskExecutor, LocalExecutor
from fusion.types import Cloud

YAW = 31.7


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def room_las(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("room") / "room.las"
    write_cloud_las(path, room_points(400_000, YAW, seed=5))
    return path


def test_align_rotates_walls_onto_axes_and_keeps_every_field(room_las: Path, tmp_path: Path):
    before = _sha(room_las)
    out = tmp_path / "aligned.las"
    with LocalExecutor(2, 4) as ex:
        res = align_axes(room_las, out, ex, chunk_points=60_000)
    assert abs(res.estimate.yaw_deg - YAW) < 0.02
    assert _sha(room_las) == before  # the input is untouched
    src, dst = read_las(room_las), read_las(out)
    assert len(dst) == len(src)
    for name in ("intensity", "object_id", "classification"):
        np.testing.assert_array_equal(dst.attributes[name], src.attributes[name])
    np.testing.assert_array_equal(dst.xyz[:, 2], src.xyz[:, 2])
    expected = res.T_aligned_input.apply(src.xyz)
    assert np.abs(dst.xyz - expected).max() <= 0.0005 + 1e-9  # re-quantised to 1 mm
    assert dst.crs == src.crs
    with laspy.open(out) as r:
        meta = [v for v in r.header.vlrs if v.user_id == FUSION_VLR_USER_ID]
    assert json.loads(meta[0].record_data)["yaw_deg"] == pytest.approx(res.estimate.yaw_deg)
    report = json.loads((tmp_path / "aligned.yaw.json").read_text())
    assert report["status"] == "ok" and report["points_written"] == len(src)
    assert (tmp_path / "aligned.yaw_histogram.png").stat().st_size > 1000
    with LocalExecutor(0) as ex:
        again = analyse_file(out, YawParams(), ex)
    assert abs((again.yaw_deg + 45) % 90 - 45) < 0.02  # the walls now lie on the axes


def test_chunked_analysis_matches_one_chunk(room_las: Path) -> None:
    with LocalExecutor(0) as ex:
        whole = analyse_file(room_las, YawParams(), ex, chunk_points=10**9)
        chunked = analyse_file(room_las, YawParams(), ex, chunk_points=25_000)
    assert chunked.chunks == 16 and whole.chunks == 1
    # Cell moments are added across chunks exactly, so the planes, weights and histogram are
    # those of the single batch; only occupancy (a support filter) is summed, not united.
    assert chunked.yaw_deg == pytest.approx(whole.yaw_deg, abs=1e-9)
    np.testing.assert_allclose(chunked.hist, whole.hist, rtol=1e-9, atol=1e-9)
    assert chunked.voxels >= whole.voxels


def test_local_and_dask_executors_give_identical_results(room_las: Path, tmp_path: Path):
    with LocalExecutor(2, 3) as ex:
        local = align_axes(room_las, tmp_path / "local.las", ex, chunk_points=50_000)
    with DaskExecutor(None, workers=2, max_in_flight=3) as ex:
        dask = align_axes(room_las, tmp_path / "dask.las", ex, chunk_points=50_000)
    assert local.estimate.yaw_deg == dask.estimate.yaw_deg
    np.testing.assert_array_equal(local.estimate.hist, dask.estimate.hist)
    assert _sha(tmp_path / "local.las") == _sha(tmp_path / "dask.las")


def test_laz_input_gives_the_same_yaw(tmp_path: Path) -> None:
    xyz = room_points(150_000, 12.5, seed=9)
    write_cloud_las(tmp_path / "r.las", xyz)
    write_cloud_las(tmp_path / "r.laz", xyz)
    with LocalExecutor(2) as ex:
        a = analyse_file(tmp_path / "r.las", YawParams(), ex, chunk_points=40_000)
        b = analyse_file(tmp_path / "r.laz", YawParams(), ex, chunk_points=40_000)
    assert a.yaw_deg == b.yaw_deg
    np.testing.assert_array_equal(a.hist, b.hist)


def _bad_inputs(tmp: Path) -> dict[str, tuple[Path, int, str]]:
    good = tmp / "good.las"
    write_cloud_las(good, room_points(20_000, 10.0))
    data = good.read_bytes()
    cases: dict[str, tuple[Path, int, str]] = {}

    def put(name: str, raw: bytes, code: int, words: str) -> None:
        p = tmp / name
        p.write_bytes(raw)
        cases[name] = (p, code, words)

    put("truncated.las", data[: len(data) // 2], 3, "header.point_count")
    put("count.las", data[:247] + np.uint64(10**7).tobytes() + data[255:], 3, "header.point_count")
    put("record.las", data[:105] + np.uint16(40).tobytes() + data[107:], 3, "header says")
    empty = tmp / "empty.las"
    write_cloud_las(empty, np.empty((0, 3)))
    cases["empty.las"] = (empty, 3, "no points")
    flat = tmp / "flat.las"
    rng = np.random.default_rng(0)
    write_cloud_las(flat, np.c_[rng.uniform(-5, 5, (20_000, 2)), rng.normal(0, 0.001, 20_000)])
    cases["flat.las"] = (flat, 4, "found no wall surfaces")
    round_ = tmp / "round.las"
    write_cloud_las(round_, cylinder_points(200_000))
    cases["round.las"] = (round_, 4, "no dominant pair of orthogonal wall directions")
    nan = tmp / "nan.ply"
    write_cloud(nan, Cloud(xyz=np.full((100, 3), np.nan)))
    cases["nan.ply"] = (nan, 3, "no finite points")
    return cases


def test_bad_inputs_fail_clearly_and_leave_nothing(tmp_path: Path, capsys) -> None:
    for name, (path, code, words) in _bad_inputs(tmp_path).items():
        before = _sha(path)
        out_dir = tmp_path / f"out_{name}"
        out = out_dir / "aligned.las"
        rc = main(["-q", "align-axes", str(path), str(out), "--chunk-points", "50000"])
        err = capsys.readouterr().err
        assert rc == code, (name, rc, err)
        assert path.name in err and words in err, (name, err)
        assert "Traceback" not in err
        assert not out_dir.exists() or list(out_dir.iterdir()) == [], name
        assert _sha(path) == before, name


def test_output_over_input_is_refused(room_las: Path, capsys) -> None:
    before = _sha(room_las)
    assert main(["-q", "align-axes", str(room_las), str(room_las)]) == 3
    assert "never modified" in capsys.readouterr().err
    assert _sha(room_las) == before


def test_georeferenced_offsets_are_handled(room_las: Path) -> None:
    info = read_las(room_las)
    assert info.xyz[:, :2].min() > 1e5  # large coordinates: the analysis works in local frames
    np.testing.assert_array_equal(info.offset, OFFSET)
