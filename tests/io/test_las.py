from __future__ import annotations

import hashlib
from pathlib import Path

import laspy
import numpy as np
import pytest

from fusion.errors import InputError
from fusion.io import read_cloud, write_cloud
from fusion.io.las import (
    LasChunkWriter,
    iter_las_chunks,
    las_info,
    read_las,
    read_xyz_range,
    write_las,
)
from fusion.types import Cloud

WKT = 'PROJCS["WGS 84 / UTM zone 32N",GEOGCS["WGS 84"],UNIT["metre",1]]'
OFFSET = np.array([500000.0, 5400000.0, 100.0])


def _cloud(n: int = 5000, seed: int = 0) -> Cloud:
    rng = np.random.default_rng(seed)
    return Cloud(
        xyz=OFFSET + rng.uniform(0, 50, (n, 3)).round(3),
        rgb=rng.integers(0, 256, (n, 3)),
        attributes={
            "intensity": rng.integers(0, 65535, n).astype(np.uint16),
            "classification": rng.integers(0, 20, n).astype(np.uint8),
            "gps_time": rng.uniform(0, 1e5, n),
            "object_id": rng.integers(0, 5, n).astype(np.uint16),
            "range_m": rng.uniform(0, 80, n).astype(np.float32),
        },
        crs=WKT,
        offset=OFFSET,
        scale=np.array([0.001, 0.001, 0.001]),
    )


def _assert_clouds_equal(a: Cloud, b: Cloud) -> None:
    np.testing.assert_array_equal(a.xyz, b.xyz)
    assert (a.rgb is None) == (b.rgb is None)
    if a.rgb is not None and b.rgb is not None:
        np.testing.assert_array_equal(a.rgb, b.rgb)
    assert sorted(a.attributes) == sorted(b.attributes)
    for k in a.attributes:
        np.testing.assert_array_equal(a.attributes[k], b.attributes[k], err_msg=k)


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_write_read_keeps_scale_offset_crs_extra_dims(tmp_path: Path, ext: str) -> None:
    c = _cloud()
    path = tmp_path / f"c.{ext}"
    write_cloud(path, c)
    back = read_cloud(path)
    np.testing.assert_allclose(back.xyz, c.xyz, atol=0.0005 + 1e-9)
    np.testing.assert_array_equal(back.scale, c.scale)
    np.testing.assert_array_equal(back.offset, c.offset)
    assert back.crs == WKT
    assert back.rgb is not None and c.rgb is not None
    np.testing.assert_array_equal(back.rgb, c.rgb)
    for k in ("intensity", "classification", "object_id", "range_m"):
        np.testing.assert_array_equal(back.attributes[k], c.attributes[k], err_msg=k)
        assert back.attributes[k].dtype == c.attributes[k].dtype
    info = las_info(path)
    assert info.extra_dims == ("object_id", "range_m")
    assert info.compressed == (ext == "laz")
    assert info.point_count == len(c)
    # Second round-trip is exact (coordinates already quantised) and keeps the metadata.
    path2 = tmp_path / f"c2.{ext}"
    write_las(path2, back)
    _assert_clouds_equal(back, read_las(path2))
    assert read_las(path2).crs == WKT


@pytest.mark.parametrize("ext", ["las", "laz"])
@pytest.mark.parametrize("chunk", [1, 7, 999, 5000, 10_000])
def test_chunked_read_equals_whole_read(tmp_path: Path, ext: str, chunk: int) -> None:
    path = tmp_path / f"c.{ext}"
    write_las(path, _cloud(n=2000 if chunk == 1 else 5000))
    whole = read_las(path)
    chunks = list(iter_las_chunks(path, chunk_points=chunk))
    assert all(len(c) <= chunk for c in chunks)
    _assert_clouds_equal(Cloud.concat(chunks), whole)


def test_chunked_writing_equals_single_write(tmp_path: Path) -> None:
    c = _cloud(n=3000)
    write_las(tmp_path / "one.las", c)
    with LasChunkWriter(
        tmp_path / "many.las",
        offset=OFFSET,
        crs_wkt=WKT,
        extra_dims={"object_id": np.uint16, "range_m": np.float32},
    ) as w:
        for start in range(0, len(c), 700):
            w.write(c.select(np.arange(start, min(start + 700, len(c)))))
    _assert_clouds_equal(read_las(tmp_path / "one.las"), read_las(tmp_path / "many.las"))
    info = las_info(tmp_path / "many.las")
    np.testing.assert_allclose(info.mins, c.xyz.min(axis=0), atol=0.001)
    np.testing.assert_allclose(info.maxs, c.xyz.max(axis=0), atol=0.001)


def test_other_vlrs_are_carried_through(tmp_path: Path) -> None:
    c = _cloud(n=10)
    vlr = laspy.VLR(user_id="fusion_test", record_id=42, description="x", record_data=b"hello")
    write_las(tmp_path / "a.las", c, vlrs=[vlr])
    back = read_las(tmp_path / "a.las")
    write_las(tmp_path / "b.las", back)
    with laspy.open(tmp_path / "b.las") as r:
        found = [v for v in r.header.vlrs if v.user_id == "fusion_test"]
    assert len(found) == 1 and found[0].record_data == b"hello"


def test_failed_write_leaves_nothing(tmp_path: Path) -> None:
    path = tmp_path / "out.las"
    with pytest.raises(RuntimeError), LasChunkWriter(path, offset=OFFSET) as w:
        w.write(_cloud(n=10))
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_coordinates_that_do_not_fit_int32_are_refused(tmp_path: Path) -> None:
    c = _cloud(n=10)
    with (
        pytest.raises(ValueError, match="do not fit"),
        LasChunkWriter(tmp_path / "x.las", offset=(0, 0, 0)) as w,
    ):
        w.write(c)
    assert not (tmp_path / "x.las").exists()


def _valid_bytes(tmp_path: Path) -> bytes:
    write_las(tmp_path / "ok.las", _cloud(n=100))
    return (tmp_path / "ok.las").read_bytes()


def _patch(data: bytes, offset: int, raw: bytes) -> bytes:
    return data[:offset] + raw + data[offset + len(raw) :]


@pytest.mark.parametrize(
    ("name", "mutate", "field"),
    [
        ("truncated", lambda b: b[: len(b) - 500], "header.point_count"),
        (
            "count_too_big",
            lambda b: _patch(b, 247, np.uint64(10**12).tobytes()),
            "header.point_count",
        ),
        ("not_las", lambda b: b"PLYX" + b[4:], "header.signature"),
        ("short_header", lambda b: b[:100], "header"),
        ("bad_format", lambda b: _patch(b, 104, bytes([13])), "header.point_format"),
        (
            "small_record",
            lambda b: _patch(b, 105, np.uint16(10).tobytes()),
            "header.point_record_length",
        ),
        ("zero_scale", lambda b: _patch(b, 131, np.float64(0).tobytes()), "header.scale.x"),
        ("nan_offset", lambda b: _patch(b, 163, np.float64(np.nan).tobytes()), "header.offset.y"),
        (
            "vlr_count",
            lambda b: _patch(b, 100, np.uint32(10**9).tobytes()),
            "header.number_of_vlrs",
        ),
        ("data_offset_past_end", lambda b: _patch(b, 96, np.uint32(10**8).tobytes()), "header"),
    ],
)
def test_malformed_las_gives_input_error(tmp_path: Path, name: str, mutate, field: str) -> None:
    data = mutate(_valid_bytes(tmp_path))
    path = tmp_path / f"{name}.las"
    path.write_bytes(data)
    digest = hashlib.sha256(data).hexdigest()
    with pytest.raises(InputError) as err:
        read_las(path)
    assert str(path) in str(err.value)
    assert field in str(err.value)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == digest  # input untouched


def test_missing_and_unknown_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        read_cloud(tmp_path / "nope.las")
    (tmp_path / "a.xyzq").write_text("1 2 3")
    with pytest.raises(InputError, match="unknown point-cloud file type"):
        read_cloud(tmp_path / "a.xyzq")


def test_empty_las_reads_as_empty_cloud(tmp_path: Path) -> None:
    with LasChunkWriter(tmp_path / "empty.las", offset=OFFSET, crs_wkt=WKT):
        pass
    c = read_las(tmp_path / "empty.las")
    assert len(c) == 0 and c.crs == WKT
    assert list(iter_las_chunks(tmp_path / "empty.las")) == []


@pytest.mark.shared_data
def test_real_las_files_read_or_raise_input_error(shared_data: Path) -> None:
    files = sorted((shared_data / "las_laspy_testdata").glob("*.la[sz]"))
    files += sorted((shared_data / "las_pdal_testdata" / "valid").glob("*.la[sz]"))
    assert files
    for f in files:
        header = las_info(f)
        c = read_las(f)
        assert len(c) == header.point_count, f.name
        assert np.all(np.isfinite(c.xyz)), f.name


@pytest.mark.shared_data
@pytest.mark.parametrize(
    ("name", "expect_error"),
    [
        ("1.2-no-points.las", True),
        ("garbage_nVariableLength.las", True),
        ("bad_vlr_count.las", True),
        ("simple-laszip-compressor-version-1.2r0.laz", True),
        ("no-points.las", False),
        ("lots_of_vlr.las", False),
        ("hextest.las", False),
    ],
)
def test_pdal_malformed_files(shared_data: Path, name: str, expect_error: bool) -> None:
    path = shared_data / "las_pdal_testdata" / "edge_and_malformed" / name
    if expect_error:
        with pytest.raises(InputError) as err:
            read_las(path)
        assert name in str(err.value)
    else:
        assert len(read_las(path)) == las_info(path).point_count


def test_forked_workers_read_laz_after_the_parent_did(tmp_path: Path) -> None:
    """lazrs's multi-threaded reader starts a thread pool that does not survive a fork: a
    worker forked after the parent read a LAZ file must not use it (it used to wait forever)."""
    import subprocess
    import sys
    import textwrap

    path = tmp_path / "big.laz"
    rng = np.random.default_rng(0)
    write_las(path, Cloud(xyz=rng.uniform(0, 10, (300_000, 3))))
    code = textwrap.dedent(
        f"""
        from fusion.io.las import read_las, iter_las_chunks
        from fusion.parallel import LocalExecutor
        read_las({str(path)!r})  # the parent decompresses (with lazrs's thread pool if any)
        def count(i):
            return sum(len(c) for c in iter_las_chunks({str(path)!r}, chunk_points=100_000))
        print(list(LocalExecutor(2, 2, start_method="fork").map(count, range(2))))
        """
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "[300000, 300000]" in proc.stdout


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_las_1_5_written_by_laspy_reads_whole_and_in_chunks(tmp_path: Path, ext: str) -> None:
    n = 3000
    rng = np.random.default_rng(9)
    header = laspy.LasHeader(point_format=7, version="1.5")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = OFFSET
    las = laspy.LasData(header)
    xyz = OFFSET + rng.uniform(0, 20, (n, 3)).round(3)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.intensity = rng.integers(0, 65535, n).astype(np.uint16)
    las.red = las.green = las.blue = np.full(n, 257 * 200, np.uint16)
    path = tmp_path / f"v15.{ext}"
    las.write(path)
    assert path.read_bytes()[24:26] == bytes([1, 5])
    info = las_info(path)
    assert info.version == "1.5" and info.point_count == n
    whole = read_las(path)
    np.testing.assert_allclose(whole.xyz, xyz, atol=5e-4)
    np.testing.assert_array_equal(whole.attributes["intensity"], las.intensity)
    _assert_clouds_equal(Cloud.concat(list(iter_las_chunks(path, chunk_points=700))), whole)
    xyz_int = read_xyz_range(path, 1000, 500)
    np.testing.assert_array_equal(xyz_int[0], np.asarray(las.X[1000:1500]))


def test_las_1_5_header_fields_are_checked(tmp_path: Path) -> None:
    header = laspy.LasHeader(point_format=6, version="1.5")
    las = laspy.LasData(header)
    las.x = las.y = las.z = np.arange(10.0)
    path = tmp_path / "v15.las"
    las.write(path)
    data = path.read_bytes()
    short = tmp_path / "short.las"
    short.write_bytes(_patch(data, 94, np.uint16(375).tobytes()))
    with pytest.raises(InputError, match=r"header.header_size: LAS 1.5 header of 375 bytes"):
        read_las(short)
    future = tmp_path / "v16.las"
    future.write_bytes(_patch(data, 25, bytes([6])))
    with pytest.raises(InputError, match=r"header.version: unsupported LAS version 1.6"):
        read_las(future)
