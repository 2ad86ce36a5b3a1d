"""PLY reader/writer: round-trips, hand-written files, 3DGS splats, malformed input, real files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fusion.errors import InputError
from fusion.io import read_cloud, write_cloud
from fusion.io.ply import SH_C0, read_ply, read_ply_header, write_ply
from fusion.types import Cloud


def _cloud(n: int = 50, seed: int = 0) -> Cloud:
    rng = np.random.default_rng(seed)
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return Cloud(
        xyz=rng.normal(size=(n, 3)) * 1000.0 + 1e6 / 3.0,
        rgb=rng.integers(0, 256, size=(n, 3)).astype(np.uint8),
        normals=normals.astype(np.float32),
        attributes={
            "intensity": rng.integers(0, 65536, n).astype(np.uint16),
            "classification": rng.integers(0, 256, n).astype(np.uint8),
            "offset_i8": rng.integers(-128, 128, n).astype(np.int8),
            "delta": rng.integers(-30000, 30000, n).astype(np.int16),
            "source": rng.integers(-(2**31), 2**31 - 1, n).astype(np.int32),
            "count": rng.integers(0, 2**32 - 1, n, dtype=np.uint64).astype(np.uint32),
            "weight": rng.random(n).astype(np.float32),
            "gps_time": rng.random(n) * 1e9,
            "synthetic": rng.random(n) < 0.5,
            "index": np.arange(n, dtype=np.int64),
        },
    )


def _assert_same(a: Cloud, b: Cloud, *, xyz_rtol: float = 0.0) -> None:
    if xyz_rtol:
        np.testing.assert_allclose(b.xyz, a.xyz, rtol=xyz_rtol)
    else:
        np.testing.assert_array_equal(b.xyz, a.xyz)
    assert b.xyz.dtype == np.float64
    np.testing.assert_array_equal(b.rgb, a.rgb)
    np.testing.assert_array_equal(b.normals, a.normals)
    assert set(b.attributes) == set(a.attributes)
    for name, values in a.attributes.items():
        np.testing.assert_array_equal(b.attributes[name], values, err_msg=name)


@pytest.mark.parametrize("ascii", [False, True])
def test_round_trip_is_exact(tmp_path: Path, ascii: bool) -> None:
    cloud = _cloud()
    out = tmp_path / "c.ply"
    write_ply(out, cloud, ascii=ascii)
    back = read_ply(out)
    _assert_same(cloud, back)
    for name in ("intensity", "classification", "offset_i8", "delta", "source", "count", "weight"):
        assert back.attributes[name].dtype == cloud.attributes[name].dtype, name
    assert back.attributes["gps_time"].dtype == np.float64
    assert back.attributes["synthetic"].dtype == np.uint8  # bool is stored as uchar
    assert back.attributes["index"].dtype == np.int32  # int64 that fits is stored as int
    assert back.meta["ply"]["format"] == ("ascii" if ascii else "binary_little_endian")
    assert not list(tmp_path.glob(".*tmp*")), "temporary file left behind"


@pytest.mark.parametrize("ascii", [False, True])
def test_float32_option(tmp_path: Path, ascii: bool) -> None:
    cloud = _cloud()
    write_ply(tmp_path / "c.ply", cloud, ascii=ascii, float32=True)
    header = read_ply_header(tmp_path / "c.ply")
    vertex = header.element("vertex")
    assert vertex is not None and vertex.properties[0].dtype == np.float32
    back = read_ply(tmp_path / "c.ply")
    np.testing.assert_array_equal(back.xyz, cloud.xyz.astype(np.float32).astype(np.float64))


def test_xyz_only_and_empty(tmp_path: Path) -> None:
    for n in (0, 1, 7):
        cloud = Cloud(xyz=np.arange(3 * n, dtype=float).reshape(n, 3))
        for ascii in (False, True):
            write_ply(tmp_path / "c.ply", cloud, ascii=ascii)
            back = read_ply(tmp_path / "c.ply")
            assert len(back) == n and back.rgb is None and back.normals is None
            np.testing.assert_array_equal(back.xyz, cloud.xyz)


def test_registry_dispatch(tmp_path: Path) -> None:
    cloud = _cloud(10)
    write_cloud(tmp_path / "r.ply", cloud, ascii=True)
    _assert_same(cloud, read_cloud(tmp_path / "r.ply"))


def test_comments_written_and_read(tmp_path: Path) -> None:
    write_ply(tmp_path / "c.ply", _cloud(3), comments=["made in a test", "two\nlines"])
    header = read_ply_header(tmp_path / "c.ply")
    assert "made in a test" in header.comments
    assert "two lines" in header.comments


def test_hand_written_ascii_with_faces_after(tmp_path: Path) -> None:
    text = """ply
format ascii 1.0
comment hand written
obj_info some tool
element vertex 3
property float x
property float y
property float z
property uchar red
property uchar green
property uchar blue
property float quality
element face 1
property list uchar int vertex_indices
end_header
0 0 0 255 0 0 0.5
1 0 0 0 255 0 1.5
0 1 0.25 0 0 255 2.5
3 0 1 2
"""
    path = tmp_path / "h.ply"
    path.write_text(text)
    c = read_ply(path)
    np.testing.assert_array_equal(c.xyz, [[0, 0, 0], [1, 0, 0], [0, 1, 0.25]])
    np.testing.assert_array_equal(c.rgb, [[255, 0, 0], [0, 255, 0], [0, 0, 255]])
    np.testing.assert_array_equal(
        c.attributes["quality"], np.array([0.5, 1.5, 2.5], dtype=np.float32)
    )
    assert c.meta["ply"]["comments"] == ["hand written"]
    assert c.meta["ply"]["obj_info"] == ["some tool"]
    assert c.meta["ply"]["elements"] == {"vertex": 3, "face": 1}


def _binary_file(path: Path, header_lines: list[str], body: bytes) -> Path:
    path.write_bytes(("\n".join(header_lines) + "\nend_header\n").encode() + body)
    return path


def test_big_endian_with_float_colours_and_normals(tmp_path: Path) -> None:
    rec = np.zeros(
        2,
        dtype=[
            ("x", ">f8"), ("y", ">f8"), ("z", ">f8"),
            ("nx", ">f4"), ("ny", ">f4"), ("nz", ">f4"),
            ("red", ">f4"), ("green", ">f4"), ("blue", ">f4"),
            ("t", ">u2"),
        ],
    )  # fmt: skip
    rec["x"] = [1.5, -2.25]
    rec["z"] = [1e7, 3]
    rec["nz"] = 1
    rec["red"] = [1.0, 0.0]
    rec["green"] = [0.5, 0.2]
    rec["t"] = [65535, 7]
    props = [f"property double {a}" for a in "xyz"]
    props += [f"property float {a}" for a in ("nx", "ny", "nz", "red", "green", "blue")]
    props += ["property ushort t"]
    path = _binary_file(
        tmp_path / "be.ply",
        ["ply", "format binary_big_endian 1.0", "element vertex 2", *props],
        rec.tobytes(),
    )
    c = read_ply(path)
    np.testing.assert_array_equal(c.xyz, [[1.5, 0, 1e7], [-2.25, 0, 3]])
    np.testing.assert_array_equal(c.normals, [[0, 0, 1], [0, 0, 1]])
    np.testing.assert_array_equal(c.rgb, [[255, 128, 0], [0, 51, 0]])
    np.testing.assert_array_equal(c.attributes["t"], [65535, 7])
    assert c.attributes["t"].dtype == np.uint16


_TRIS = np.zeros(2, dtype=[("n", "u1"), ("v", "<i4", (3,)), ("flag", "u1")])
_TRIS["n"] = 3
_TRIS["v"] = [[0, 1, 2], [2, 1, 0]]
_VERTS = np.array([(1.0, 2.0, 3.0), (4.0, 5.0, 6.0), (7.0, 8.0, 9.0)], dtype="<f4")
_FACE_HEADER = [
    "ply",
    "format binary_little_endian 1.0",
    "element face 2",
    "property list uchar int vertex_indices",
    "property uchar flag",
    "element vertex 3",
    "property float x",
    "property float y",
    "property float z",
]


def test_faces_before_vertices_fixed_length(tmp_path: Path) -> None:
    path = _binary_file(tmp_path / "f.ply", _FACE_HEADER, _TRIS.tobytes() + _VERTS.tobytes())
    np.testing.assert_array_equal(read_ply(path).xyz, _VERTS)


def test_faces_before_vertices_mixed_lengths(tmp_path: Path) -> None:
    tri = np.array([3], "u1").tobytes() + np.array([0, 1, 2], "<i4").tobytes() + b"\x01"
    quad = np.array([4], "u1").tobytes() + np.array([0, 1, 2, 0], "<i4").tobytes() + b"\x02"
    path = _binary_file(tmp_path / "f.ply", _FACE_HEADER, tri + quad + _VERTS.tobytes())
    np.testing.assert_array_equal(read_ply(path).xyz, _VERTS)


def test_faces_before_vertices_ascii(tmp_path: Path) -> None:
    header = [h.replace("binary_little_endian", "ascii") for h in _FACE_HEADER]
    body = "3 0 1 2 1\n4 0 1 2 0 2\n1 2 3\n4 5 6\n7 8 9\n"
    path = tmp_path / "f.ply"
    path.write_text("\n".join(header) + "\nend_header\n" + body)
    np.testing.assert_array_equal(read_ply(path).xyz, _VERTS)


def test_faces_before_vertices_truncated(tmp_path: Path) -> None:
    quad = np.array([200], "u1").tobytes() + np.array([0, 1, 2, 0], "<i4").tobytes()
    path = _binary_file(tmp_path / "ft.ply", _FACE_HEADER, quad)
    with pytest.raises(InputError, match="ft.ply"):
        read_ply(path)


# --- 3D Gaussian Splatting ----------------------------------------------------------------


def _splat_file(path: Path, opacity_logit: np.ndarray) -> tuple[Path, dict[str, np.ndarray]]:
    n = len(opacity_logit)
    rng = np.random.default_rng(3)
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    names += [f"f_rest_{i}" for i in range(9)]  # SH degree 1
    names += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    values = {name: rng.normal(size=n).astype(np.float32) for name in names}
    for a in ("nx", "ny", "nz"):
        values[a][:] = 0
    values["f_dc_0"][0] = 10.0  # saturates to 255
    values["f_dc_1"][0] = -10.0  # saturates to 0
    values["opacity"] = opacity_logit.astype(np.float32)
    rec = np.zeros(n, dtype=[(name, "<f4") for name in names])
    for name in names:
        rec[name] = values[name]
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    header += [f"property float {name}" for name in names]
    return _binary_file(path, header, rec.tobytes()), values


def test_gaussian_splat_detection_and_opacity_filter(tmp_path: Path) -> None:
    logits = np.array([5.0, -5.0, 0.0, -2.0, -2.5, 3.0])  # sigmoid: .993 .0067 .5 .119 .076 .95
    path, v = _splat_file(tmp_path / "splat.ply", logits)
    c = read_ply(path)
    keep = np.array([True, False, True, True, False, True])
    assert len(c) == keep.sum()
    f_dc = np.column_stack([v[f"f_dc_{i}"] for i in range(3)]).astype(np.float64)
    rgb = np.rint(np.clip(0.5 + SH_C0 * f_dc, 0, 1) * 255).astype(np.uint8)
    assert c.rgb is not None
    np.testing.assert_array_equal(c.rgb, rgb[keep])
    assert tuple(c.rgb[0, :2]) == (255, 0)
    opacity = 1 / (1 + np.exp(-logits))
    np.testing.assert_allclose(c.attributes["opacity"], opacity[keep], rtol=1e-6)
    scales = np.column_stack([v[f"scale_{i}"] for i in range(3)]).astype(np.float64)
    np.testing.assert_allclose(c.attributes["scale_max"], np.exp(scales.max(1))[keep], rtol=1e-6)
    assert set(c.attributes) == {"opacity", "scale_max"}
    assert c.normals is None  # all-zero placeholder normals are dropped
    assert c.meta["gaussian_splat"] == {
        "sh_degree": 1,
        "gaussians": 6,
        "kept": 4,
        "min_opacity": 0.1,
    }
    assert len(read_ply(path, min_opacity=0.0)) == 6
    assert len(read_ply(path, min_opacity=0.9)) == 2
    with pytest.raises(ValueError):
        read_ply(path, min_opacity=1.5)


# --- malformed input ----------------------------------------------------------------------


def _expect_input_error(path: Path, match: str) -> InputError:
    with pytest.raises(InputError, match=match) as info:
        read_ply(path)
    assert path.name in str(info.value)
    return info.value


_XYZ_HEADER = ["property float x", "property float y", "property float z"]


def test_not_a_ply_file(tmp_path: Path) -> None:
    path = tmp_path / "junk.ply"
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    _expect_input_error(path, "not a PLY file")
    path.write_bytes(b"")
    _expect_input_error(path, "not a PLY file")


def test_missing_file() -> None:
    with pytest.raises(InputError, match="nope.ply"):
        read_ply(Path("/nonexistent/nope.ply"))


@pytest.mark.parametrize(
    ("lines", "match"),
    [
        (["format binary_middle_endian 1.0", "element vertex 1", *_XYZ_HEADER], "bad format"),
        (["element vertex 1", *_XYZ_HEADER], "no format line"),
        (["format ascii 1.0", "element vertex -3", *_XYZ_HEADER], "bad element line"),
        (["format ascii 1.0", "element vertex 1", "property float128 x"], "unknown property type"),
        (["format ascii 1.0", "property float x"], "before any element"),
        (["format ascii 1.0", "element vertex 1", "property float"], "malformed property"),
        (["format ascii 1.0", "element vertex 1", "property float x", "property float x"], "dup"),
        (["format ascii 1.0", "elephant vertex 1"], "unknown header keyword"),
        (["format ascii 1.0", "element face 1", "property list uchar int v"], "no vertex element"),
        (["format ascii 1.0", "element vertex 1", "property float x", "property float y"], "'z'"),
        (
            ["format ascii 1.0", "element vertex 1", *_XYZ_HEADER, "property list uchar int v"],
            "list property",
        ),
        (["format ascii 1.0", "element vertex 1", "property list float int x"], "not an integer"),
    ],
)
def test_bad_headers(tmp_path: Path, lines: list[str], match: str) -> None:
    path = tmp_path / "bad.ply"
    path.write_text("\n".join(["ply", *lines, "end_header", "0 0 0"]) + "\n")
    _expect_input_error(path, match)


def test_no_end_header(tmp_path: Path) -> None:
    path = tmp_path / "open.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 1\n")
    _expect_input_error(path, "end_header")


def test_binary_body_truncated(tmp_path: Path) -> None:
    header = ["ply", "format binary_little_endian 1.0", "element vertex 10", *_XYZ_HEADER]
    path = _binary_file(tmp_path / "trunc.ply", header, bytes(12 * 9 + 5))
    err = _expect_input_error(path, "10 vertices")
    assert err.field == "element vertex"


def test_absurd_vertex_count_is_rejected_before_reading(tmp_path: Path) -> None:
    for fmt in ("binary_little_endian", "ascii"):
        header = ["ply", f"format {fmt} 1.0", f"element vertex {10**12}", *_XYZ_HEADER]
        path = _binary_file(tmp_path / f"huge_{fmt}.ply", header, b"0 0 0\n" * 4)
        _expect_input_error(path, str(10**12))


def test_ascii_too_few_lines_and_bad_values(tmp_path: Path) -> None:
    head = "ply\nformat ascii 1.0\nelement vertex 3\n" + "\n".join(_XYZ_HEADER) + "\nend_header\n"
    path = tmp_path / "short.ply"
    path.write_text(head + "0 0 0\n1 1 1\n" + "                    \n")
    _expect_input_error(path, "only 2 vertex lines")
    path.write_text(head + "0 0 0\n1 1 1\n2 2 two\n")
    _expect_input_error(path, "bad ASCII")
    path.write_text(head + "0 0 0 0\n1 1 1 1\n2 2 2 2\n")
    _expect_input_error(path, "values")
    path.write_bytes(head.encode() + "0 0 0\n1 1 1\n2 2 \xe9\n".encode("latin-1"))
    _expect_input_error(path, "non-ASCII")


def test_writer_rejects_bad_attributes_and_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "keep.ply"
    write_ply(out, _cloud(3))
    before = out.read_bytes()
    bad: list[dict[str, np.ndarray]] = [
        {"z": np.zeros(3)},
        {"has space": np.zeros(3)},
        {"complex": np.zeros(3, dtype=np.complex64)},
        {"text": np.array(["a", "b", "c"])},
    ]
    for attrs in bad:
        with pytest.raises(InputError, match="keep.ply"):
            write_ply(out, Cloud(xyz=np.zeros((3, 3)), attributes=attrs))
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.ply"]


def test_int64_beyond_32_bits_is_written_as_double(tmp_path: Path) -> None:
    big = np.array([2**40, -(2**40), 5], dtype=np.int64)
    write_ply(tmp_path / "b.ply", Cloud(xyz=np.zeros((3, 3)), attributes={"big": big}))
    back = read_ply(tmp_path / "b.ply").attributes["big"]
    assert back.dtype == np.float64
    np.testing.assert_array_equal(back, big)


# --- real files ---------------------------------------------------------------------------

_PDAL_PLY = {
    "issue_2421.ply": 1,
    "mesh.ply": 4,
    "mesh_fixed.ply": 4,
    "simple_binary.ply": 3,
    "simple_text.ply": 3,
    "text_extradim.ply": 1,
    "no_vertex.ply": "no vertex element",
    "sized_dims.ply": "no 'z'",  # x, y and two extra dims, but no z
    "unsized_dims.ply": "no 'z'",
}


def _folder(shared_data: Path, name: str) -> Path:
    folder = shared_data / name
    if not folder.is_dir():
        pytest.skip(f"{name} is not in the shared data")
    return folder


@pytest.mark.shared_data
@pytest.mark.parametrize(("name", "expected"), sorted(_PDAL_PLY.items()))
def test_pdal_ply_files(shared_data: Path, name: str, expected: int | str) -> None:
    path = _folder(shared_data, "las_pdal_testdata/ply") / name
    if isinstance(expected, str):
        _expect_input_error(path, expected)
        return
    c = read_ply(path)
    assert len(c) == expected
    assert np.isfinite(c.xyz).all()
    if name == "text_extradim.ply":
        np.testing.assert_allclose(c.xyz, [[-2.64944, -13.0955, 0.00640115]], rtol=1e-6)
        assert c.normals is not None
        np.testing.assert_allclose(
            c.normals, np.array([[-0.0237552, -0.00902114, 0.999665]]), rtol=1e-6
        )
        np.testing.assert_array_equal(c.rgb, [[63, 200, 64]])
        assert c.attributes["omg"].tolist() == [1234] and c.attributes["alpha"].tolist() == [255]
    if name == "issue_2421.ply":
        assert c.xyz[0, 2] == 1234567890.12345 and c.attributes["i"].tolist() == [1234567890]
    if name in ("simple_binary.ply", "simple_text.ply"):
        assert sorted(map(tuple, c.xyz.tolist())) == [(-1, 0, 0), (0, 1, 0), (1, 0, 0)]


@pytest.mark.shared_data
@pytest.mark.parametrize(("name", "count"), [("source.ply", 69_792), ("target.ply", 69_088)])
def test_small_gicp_lidar_pair(shared_data: Path, name: str, count: int) -> None:
    c = read_ply(_folder(shared_data, "ply_small_gicp_lidar_pair") / name)
    assert len(c) == count
    assert list(c.attributes) == ["scalar_intensity"]
    assert np.isfinite(c.xyz).all() and c.rgb is None


@pytest.mark.shared_data
@pytest.mark.parametrize(
    ("name", "count", "mean_opacity"),
    [
        ("lod2_tile_0.ply", 6_831, 0.31),
        ("lod3_tile_0.ply", 1_971, 0.28),
        ("lod4_tile_0.ply", 489, 0.29),
        ("lod5_tile_0.ply", 111, 0.32),
    ],
)
def test_gsplat_tiles(shared_data: Path, name: str, count: int, mean_opacity: float) -> None:
    path = _folder(shared_data, "gsplat_gaussiansplats3d_lod_tiles") / name
    everything = read_ply(path, min_opacity=0.0)
    assert len(everything) == count
    assert everything.meta["gaussian_splat"]["sh_degree"] == 3
    assert abs(float(everything.attributes["opacity"].mean()) - mean_opacity) < 0.01
    assert set(everything.attributes) == {"opacity", "scale_max"}
    xy = everything.xyz[:, :2]
    assert xy.min() > -0.5 and xy.max() < 4.5  # one 4 m x 4 m tile
    default = read_ply(path)
    assert 0 < len(default) < count
    assert (default.attributes["opacity"] >= 0.1).all()
