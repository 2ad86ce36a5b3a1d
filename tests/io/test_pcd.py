"""PCD reader/writer: round-trips, LZF, hand-written files, malformed input, real files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fusion.errors import InputError
from fusion.io import read_cloud, write_cloud
from fusion.io.pcd import lzf_decompress, read_pcd, read_pcd_header, write_pcd
from fusion.types import Cloud


def _cloud(n: int = 40, seed: int = 1) -> Cloud:
    rng = np.random.default_rng(seed)
    return Cloud(
        xyz=rng.normal(size=(n, 3)) * 500.0 + 4.3e6 / 7.0,
        rgb=rng.integers(0, 256, size=(n, 3)).astype(np.uint8),
        normals=rng.normal(size=(n, 3)).astype(np.float32),
        attributes={
            "intensity": rng.integers(0, 65536, n).astype(np.uint16),
            "ring": rng.integers(0, 128, n).astype(np.uint8),
            "label": rng.integers(-(2**31), 2**31 - 1, n).astype(np.int32),
            "stamp": rng.integers(0, 2**62, n).astype(np.int64),
            "curvature": rng.random(n).astype(np.float32),
            "gps_time": rng.random(n) * 1e9,
            "flag": rng.random(n) < 0.3,
        },
    )


def _assert_same(a: Cloud, b: Cloud) -> None:
    np.testing.assert_array_equal(b.xyz, a.xyz)
    np.testing.assert_array_equal(b.rgb, a.rgb)
    np.testing.assert_array_equal(b.normals, a.normals)
    assert set(b.attributes) == set(a.attributes)
    for name, values in a.attributes.items():
        np.testing.assert_array_equal(b.attributes[name], values, err_msg=name)


@pytest.mark.parametrize("ascii", [False, True])
def test_round_trip_is_exact(tmp_path: Path, ascii: bool) -> None:
    cloud = _cloud()
    write_pcd(tmp_path / "c.pcd", cloud, ascii=ascii)
    back = read_pcd(tmp_path / "c.pcd")
    _assert_same(cloud, back)
    for name in ("intensity", "ring", "label", "stamp", "curvature", "gps_time"):
        assert back.attributes[name].dtype == cloud.attributes[name].dtype, name
    assert back.attributes["flag"].dtype == np.uint8
    assert back.meta["pcd"]["data"] == ("ascii" if ascii else "binary")
    assert not list(tmp_path.glob(".*tmp*"))


@pytest.mark.parametrize("ascii", [False, True])
def test_float32_and_viewpoint_carried(tmp_path: Path, ascii: bool) -> None:
    cloud = Cloud(xyz=np.random.default_rng(2).normal(size=(9, 3)))
    cloud.meta["pcd"] = {"viewpoint": [1.0, 2.0, 3.0, 0.0, 1.0, 0.0, 0.0]}
    write_pcd(tmp_path / "c.pcd", cloud, ascii=ascii, float32=True)
    header = read_pcd_header(tmp_path / "c.pcd")
    assert [f.size for f in header.fields] == [4, 4, 4]
    assert header.viewpoint == (1.0, 2.0, 3.0, 0.0, 1.0, 0.0, 0.0)
    back = read_pcd(tmp_path / "c.pcd")
    np.testing.assert_array_equal(back.xyz, cloud.xyz.astype(np.float32))


def test_empty_and_registry(tmp_path: Path) -> None:
    for ascii in (False, True):
        write_cloud(tmp_path / "e.pcd", Cloud(xyz=np.empty((0, 3))), ascii=ascii)
        assert len(read_cloud(tmp_path / "e.pcd")) == 0
    cloud = _cloud(5)
    write_cloud(tmp_path / "r.pcd", cloud)
    _assert_same(cloud, read_cloud(tmp_path / "r.pcd"))


# --- LZF ----------------------------------------------------------------------------------


def test_lzf_literal_backref_and_overlap() -> None:
    assert lzf_decompress(b"\x02abc", 3) == b"abc"
    assert lzf_decompress(b"\x02abc\x20\x02", 6) == b"abcabc"  # length 3, distance 3
    assert lzf_decompress(b"\x00a\xe0\x00\x00", 10) == b"a" * 10  # length 9, distance 1
    assert lzf_decompress(b"\x01ab\xe0\x03\x01", 14) == b"ab" * 7  # length 12 (7+3+2), dist 2
    assert lzf_decompress(b"", 0) == b""


@pytest.mark.parametrize(
    ("stream", "size", "match"),
    [
        (b"\x05abc", 6, "literal run"),
        (b"\x00a\x20\x05", 4, "before the start"),
        (b"\x02abc\x20", 6, "truncated"),
        (b"\x00a\xe0", 12, "truncated"),
        (b"\x02abc", 4, "expected 4"),
        (b"\x02abc\x20\x02", 4, "more than"),
    ],
)
def test_lzf_corrupt_streams(stream: bytes, size: int, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        lzf_decompress(stream, size)


def test_binary_compressed_written_by_open3d(tmp_path: Path) -> None:
    o3d = pytest.importorskip("open3d")
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(2000, 3))
    xyz[::5] = np.round(xyz[::5], 1)  # repeated bytes, so that LZF uses back-references
    colours = rng.integers(0, 256, (2000, 3))
    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(xyz)
    pc.colors = o3d.utility.Vector3dVector(colours / 255.0)
    path = tmp_path / "o3d.pcd"
    assert o3d.io.write_point_cloud(str(path), pc, compressed=True)
    assert read_pcd_header(path).data == "binary_compressed"
    c = read_pcd(path)
    np.testing.assert_array_equal(c.xyz, xyz.astype(np.float32))
    np.testing.assert_array_equal(c.rgb, colours)


# --- hand-written files -------------------------------------------------------------------


def _pcd(path: Path, header: dict[str, str], body: bytes | str) -> Path:
    lines = ["# .PCD v0.7"] + [f"{k} {v}" for k, v in header.items()]
    raw = body.encode() if isinstance(body, str) else body
    path.write_bytes(("\n".join(lines) + "\n").encode() + raw)
    return path


def _header(fields: str, size: str, type_: str, n: int, data: str, **extra: str) -> dict[str, str]:
    k = len(fields.split())
    h = {"VERSION": "0.7", "FIELDS": fields, "SIZE": size, "TYPE": type_, "COUNT": "1 " * k}
    h |= {"WIDTH": str(n), "HEIGHT": "1", "VIEWPOINT": "0 0 0 1 0 0 0", "POINTS": str(n)}
    h |= extra
    h["DATA"] = data
    return h


def test_ascii_packed_rgb_both_spellings(tmp_path: Path) -> None:
    # PCL writes float rgb as its uint32 bit pattern in ASCII; others write the float itself.
    bits = np.array([0x00FF8000, 0xFF0A141E], dtype=np.uint32)
    as_float = bits.view(np.float32)
    for i, values in enumerate([bits.tolist(), [f"{v:.9g}" for v in as_float]]):
        body = "".join(f"{j} 0 0 {v}\n" for j, v in enumerate(values))
        h = _header("x y z rgb", "4 4 4 4", "F F F F", 2, "ascii")
        c = read_pcd(_pcd(tmp_path / f"rgb{i}.pcd", h, body))
        np.testing.assert_array_equal(c.rgb, [[255, 128, 0], [10, 20, 30]])


def test_organized_cloud_drops_nan_points(tmp_path: Path) -> None:
    rec = np.zeros(6, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgba", "<u4")])
    rec["x"] = [0, 1, np.nan, 3, 4, np.nan]
    rec["z"] = [1, 1, 1, np.inf, 1, 1]
    rec["rgba"] = 0xFF000000 + np.arange(6, dtype=np.uint32)
    h = _header("x y z rgba", "4 4 4 4", "F F F U", 6, "binary")
    h |= {"WIDTH": "3", "HEIGHT": "2"}
    c = read_pcd(_pcd(tmp_path / "org.pcd", h, rec.tobytes()))
    np.testing.assert_array_equal(c.xyz[:, 0], [0, 1, 4])
    assert c.rgb is not None
    np.testing.assert_array_equal(c.rgb[:, 2], [0, 1, 4])
    assert c.meta["pcd"]["width"] == 3 and c.meta["pcd"]["height"] == 2
    assert c.meta["pcd"]["points_in_file"] == 6


def test_count_fields_padding_and_16bit_colours(tmp_path: Path) -> None:
    rec = np.zeros(
        2,
        dtype=[
            ("X", "<f8"), ("Y", "<f8"), ("Z", "<f8"), ("_", "u1", (3,)),
            ("hist", "<f4", (3,)), ("Red", "<u2"), ("Green", "<u2"), ("Blue", "<u2"),
        ],
    )  # fmt: skip
    rec["X"] = [1, 2]
    rec["hist"] = [[1, 2, 3], [4, 5, 6]]
    rec["Red"] = [65535, 0]
    rec["Blue"] = [256, 512]
    h = _header("X Y Z _ hist Red Green Blue", "8 8 8 1 4 2 2 2", "F F F U F U U U", 2, "binary")
    h["COUNT"] = "1 1 1 3 3 1 1 1"
    c = read_pcd(_pcd(tmp_path / "count.pcd", h, rec.tobytes()))
    np.testing.assert_array_equal(c.xyz[:, 0], [1, 2])
    assert sorted(c.attributes) == ["hist_0", "hist_1", "hist_2"]
    np.testing.assert_array_equal(c.attributes["hist_2"], [3, 6])
    np.testing.assert_array_equal(c.rgb, [[255, 0, 1], [0, 0, 2]])  # 16-bit: high byte


def test_version_5_header_without_viewpoint_and_commas(tmp_path: Path) -> None:
    h = {"VERSION": ".5", "FIELDS": "x y z", "SIZE": "4 4 4", "TYPE": "F F F", "COUNT": "1 1 1"}
    h |= {"WIDTH": "2", "HEIGHT": "1", "POINTS": "2", "DATA": "ascii"}
    c = read_pcd(_pcd(tmp_path / "v5.pcd", h, "1,2,3\n4,5,6\n"))
    np.testing.assert_array_equal(c.xyz, [[1, 2, 3], [4, 5, 6]])
    assert c.meta["pcd"]["version"] == ".5"


# --- malformed input ----------------------------------------------------------------------


def _expect_input_error(path: Path, match: str) -> InputError:
    with pytest.raises(InputError, match=match) as info:
        read_pcd(path)
    assert path.name in str(info.value)
    return info.value


@pytest.mark.parametrize("missing", ["FIELDS", "SIZE", "TYPE", "WIDTH", "DATA"])
def test_missing_header_line_names_it(tmp_path: Path, missing: str) -> None:
    h = _header("x y z", "4 4 4", "F F F", 1, "ascii")
    del h[missing]
    err = _expect_input_error(_pcd(tmp_path / "m.pcd", h, "1 2 3\n"), missing)
    assert err.field == f"header.{missing}"


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"SIZE": "4 4"}, "2 values for 3 fields"),
        ({"TYPE": "F F Q"}, "TYPE Q"),
        ({"SIZE": "4 4 3"}, "SIZE 3"),
        ({"COUNT": "1 0 1"}, "COUNT 0"),
        ({"WIDTH": "two"}, "non-negative"),
        ({"POINTS": "5"}, "WIDTH x HEIGHT"),
        ({"VIEWPOINT": "0 0 0"}, "VIEWPOINT"),
        ({"DATA": "binary_zstd"}, "unknown DATA"),
        ({"FIELDS": "a b c"}, "no x, y, z"),
    ],
)
def test_bad_headers(tmp_path: Path, change: dict[str, str], match: str) -> None:
    h = _header("x y z", "4 4 4", "F F F", 1, "ascii") | change
    _expect_input_error(_pcd(tmp_path / "bad.pcd", h, "1 2 3\n"), match)


def test_not_a_pcd_file(tmp_path: Path) -> None:
    path = tmp_path / "plain.pcd"
    path.write_text("1.0 2.0 3.0\n4.0 5.0 6.0\n")
    _expect_input_error(path, "missing header line FIELDS")
    with pytest.raises(InputError, match="absent.pcd"):
        read_pcd(tmp_path / "absent.pcd")


def test_truncated_and_absurd_binary(tmp_path: Path) -> None:
    h = _header("x y z", "4 4 4", "F F F", 10, "binary")
    err = _expect_input_error(_pcd(tmp_path / "t.pcd", h, bytes(12 * 9)), "10 points")
    assert err.field == "header.POINTS"
    h = _header("x y z", "4 4 4", "F F F", 10**12, "binary")
    _expect_input_error(_pcd(tmp_path / "huge.pcd", h, bytes(120)), str(10**12))


def test_bad_compressed_bodies(tmp_path: Path) -> None:
    h = _header("x y z", "4 4 4", "F F F", 2, "binary_compressed")
    sizes = np.array([10, 24], dtype="<u4").tobytes()
    _expect_input_error(_pcd(tmp_path / "c1.pcd", h, sizes + b"\x05ab"), "only 3 bytes remain")
    _expect_input_error(_pcd(tmp_path / "c2.pcd", h, sizes[:4]), "size words")
    wrong = np.array([4, 999], dtype="<u4").tobytes()
    _expect_input_error(_pcd(tmp_path / "c3.pcd", h, wrong + bytes(4)), "unpacks to 999")
    corrupt = np.array([3, 24], dtype="<u4").tobytes() + b"\x00a\x3f"
    _expect_input_error(_pcd(tmp_path / "c4.pcd", h, corrupt), "corrupt LZF")


def test_bad_ascii_bodies(tmp_path: Path) -> None:
    h = _header("x y z", "4 4 4", "F F F", 3, "ascii")
    _expect_input_error(_pcd(tmp_path / "a1.pcd", h, "1 2 3\n4 5 6\n"), "holds 2 lines")
    _expect_input_error(_pcd(tmp_path / "a2.pcd", h, "1 2 3 4\n" * 3), "4 values")
    _expect_input_error(_pcd(tmp_path / "a3.pcd", h, "1 2 3\n1 2 x\n1 2 3\n"), "bad ASCII")


def test_writer_rejects_bad_attributes_and_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "keep.pcd"
    write_pcd(out, _cloud(3))
    before = out.read_bytes()
    for attrs in ({"X": np.zeros(3)}, {"a b": np.zeros(3)}, {"c": np.zeros(3, np.complex128)}):
        with pytest.raises(InputError, match="keep.pcd"):
            write_pcd(out, Cloud(xyz=np.zeros((3, 3)), attributes=attrs))
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.pcd"]


# --- real files ---------------------------------------------------------------------------

_PCL = {
    # name: (points after dropping non-finite, rgb, normals, attributes)
    "bun0.pcd": (397, False, True, ["curvature"]),
    "bun01.pcd": (200, False, False, []),
    "bun02.pcd": (217, False, False, []),
    "bun03.pcd": (197, False, False, []),
    "bun4.pcd": (361, False, False, []),
    "bunny.pcd": (397, False, False, []),
    "car6.pcd": (10_031, False, False, []),
    "cturtle.pcd": (167_198, False, False, ["intensity"]),
    "lamppost.pcd": (1_771, False, False, []),
    "milk_color.pcd": (13_704, True, False, []),
    "office1.pcd": (254_456, True, False, []),
    "rops_cloud.pcd": (32_087, False, False, []),
    "sac_plane_test.pcd": (3_283, False, True, ["curvature"]),
    "table_scene_mug_stereo_textured.pcd": (None, True, False, []),
}


def _folder(shared_data: Path, name: str) -> Path:
    folder = shared_data / name
    if not folder.is_dir():
        pytest.skip(f"{name} is not in the shared data")
    return folder


@pytest.mark.shared_data
@pytest.mark.parametrize("name", sorted(_PCL))
def test_pcl_files(shared_data: Path, name: str) -> None:
    path = _folder(shared_data, "pcd_pcl_testdata") / name
    count, has_rgb, has_normals, attributes = _PCL[name]
    c = read_pcd(path)
    header = read_pcd_header(path)
    assert (header.width * header.height) == header.points
    if count is None:  # organized with holes; the SOURCE.md gives no finite count
        assert 0 < len(c) < header.points
    else:
        assert len(c) == count
    assert np.isfinite(c.xyz).all()
    assert (c.rgb is not None) == has_rgb and (c.normals is not None) == has_normals
    assert sorted(c.attributes) == attributes


@pytest.mark.shared_data
@pytest.mark.parametrize(
    "name", ["bun0.pcd", "milk_color.pcd", "table_scene_mug_stereo_textured.pcd"]
)
def test_pcl_files_agree_with_open3d(shared_data: Path, name: str) -> None:
    o3d = pytest.importorskip("open3d")
    path = _folder(shared_data, "pcd_pcl_testdata") / name
    ref = o3d.io.read_point_cloud(str(path), remove_nan_points=True)
    c = read_pcd(path)
    # Open3D keeps the ASCII text in double precision; fusion honours TYPE F SIZE 4.
    np.testing.assert_allclose(c.xyz, np.asarray(ref.points), rtol=1e-7, atol=1e-12)
    if ref.has_colors():
        np.testing.assert_array_equal(c.rgb, np.rint(np.asarray(ref.colors) * 255))


@pytest.mark.shared_data
@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("autzen-utm.pcd", 1065),
        ("utm17_comma.pcd", 10),
        ("utm17_space.pcd", 10),
        ("utm17_tab.pcd", 10),
        ("missingheader.pcd", "missing header line FIELDS"),
    ],
)
def test_pdal_pcd_files(shared_data: Path, name: str, expected: int | str) -> None:
    path = _folder(shared_data, "las_pdal_testdata/pcd") / name
    if isinstance(expected, str):
        _expect_input_error(path, expected)
        return
    c = read_pcd(path)
    assert len(c) == expected
    if name.startswith("utm17"):
        np.testing.assert_allclose(c.xyz[0], [289814.15, 4320978.61, 170.76], atol=0.02)
    else:
        assert c.rgb is not None and "Intensity" in c.attributes and "GpsTime" in c.attributes
