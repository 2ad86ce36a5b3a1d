"""A corpus of bad inputs, generated into a folder (no committed binaries).

Each :class:`Case` writes one malformed input (a file, or a folder for the image cases) and says
which ``fusion`` command should refuse it and with which error class. The corpus tests run
every case through the CLI in-process; ``scripts/fuzz.py`` reuses :func:`valid_las_bytes` and
friends as seeds for mutation.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import laspy
import numpy as np
from laspy.vlrs.vlrlist import VLRList

from fusion.errors import ConfigError, FusionError, InputError
from fusion.io import write_cloud
from fusion.io.las import write_las
from fusion.types import Cloud

# Byte offsets of LAS 1.4 public header fields (ASPRS LAS 1.4 R15, table 3).
HEADER_SIZE = 94
OFFSET_TO_POINTS = 96
VLR_COUNT = 100
POINT_FORMAT = 104
RECORD_LENGTH = 105
LEGACY_COUNT = 107
SCALE_X = 131
OFFSET_X = 155
START_OF_EVLR = 235
EVLR_COUNT = 243
POINT_COUNT_14 = 247
EVLR_HEADER_BYTES = 60


@dataclass(frozen=True)
class Case:
    """One bad input.

    Attributes:
        name: unique id of the case.
        command: ``info``, ``convert``, ``align``, ``sfm``, ``frames``, ``run`` or ``validate``.
        make: writes the bad input into the given folder and returns its path.
        error: the FusionError subclass the command must raise (its exit code is expected).
        field: the ``InputError.field`` the refusal must name, where the case pins one check.
    """

    name: str
    command: str
    make: Callable[[Path], Path]
    error: type[FusionError]
    field: str | None = None


def small_cloud(n: int = 200, seed: int = 0) -> Cloud:
    """A small coloured cloud with an intensity attribute (absolute coordinates, metres)."""
    rng = np.random.default_rng(seed)
    return Cloud(
        xyz=np.array([1000.0, 2000.0, 50.0]) + rng.uniform(0, 10, (n, 3)).round(3),
        rgb=rng.integers(0, 256, (n, 3)).astype(np.uint8),
        attributes={"intensity": rng.integers(0, 65535, n).astype(np.uint16)},
        offset=np.array([1000.0, 2000.0, 0.0]),
        crs='LOCAL_CS["fusion test",UNIT["metre",1]]',
        scale=np.array([0.001, 0.001, 0.001]),
    )


def _bytes_of(folder: Path, name: str, write: Callable[[Path], object]) -> bytes:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    write(path)
    data = path.read_bytes()
    path.unlink()
    return data


def valid_las_bytes(folder: Path, ext: str = "las", n: int = 200) -> bytes:
    """A valid LAS 1.4 (point format 7) or LAZ file's bytes."""
    return _bytes_of(folder, f".seed.{ext}", lambda p: write_las(p, small_cloud(n)))


def valid_las_with_evlr_bytes(folder: Path) -> bytes:
    """A valid LAS 1.4 file with one extended VLR after the points."""

    def write(path: Path) -> None:
        write_las(path, small_cloud(50))
        las = laspy.read(path)
        las.evlrs = VLRList([laspy.VLR("fusion_test", 7, "an EVLR", b"e" * 100)])
        las.write(path)

    return _bytes_of(folder, ".seed_evlr.las", write)


def valid_ply_bytes(folder: Path, ascii: bool = False) -> bytes:
    """A valid PLY (binary little-endian, or ASCII) of :func:`small_cloud`."""
    return _bytes_of(folder, ".seed.ply", lambda p: write_cloud(p, small_cloud(20), ascii=ascii))


def valid_pcd_bytes(folder: Path, data: str = "binary") -> bytes:
    """A valid PCD (``DATA binary`` or ``ascii``) of :func:`small_cloud`."""
    return _bytes_of(
        folder, ".seed.pcd", lambda p: write_cloud(p, small_cloud(20), ascii=data == "ascii")
    )


def _pcd_compressed_garbage(folder: Path) -> bytes:
    """A ``binary_compressed`` PCD whose LZF stream is garbage."""
    head, _, _ = valid_pcd_bytes(folder).partition(b"DATA binary\n")
    sizes = struct.pack("<II", 60, 20 * 64)
    return head + b"DATA binary_compressed\n" + sizes + bytes(range(200, 256)) + bytes(4)


def patch(data: bytes, offset: int, raw: bytes) -> bytes:
    """``data`` with ``raw`` written over it at ``offset``."""
    return data[:offset] + raw + data[offset + len(raw) :]


def _u32(data: bytes, offset: int) -> int:
    return int(struct.unpack_from("<I", data, offset)[0])


def _file(name: str, content: Callable[[Path], bytes]) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        data = content(folder)
        path = folder / name
        path.write_bytes(data)
        return path

    return make


def _las(name: str, mutate: Callable[[bytes], bytes], ext: str = "las") -> Callable[[Path], Path]:
    return _file(f"{name}.{ext}", lambda d: mutate(valid_las_bytes(d, ext)))


def _evlr(name: str, mutate: Callable[[bytes], bytes]) -> Callable[[Path], Path]:
    return _file(f"{name}.las", lambda d: mutate(valid_las_with_evlr_bytes(d)))


def _evlr_start(b: bytes) -> int:
    return int(struct.unpack_from("<Q", b, START_OF_EVLR)[0])


def _laz_chunk_table_garbage(b: bytes) -> bytes:
    """Overwrite the chunk table (its offset is the first 8 bytes of the point data)."""
    start = _u32(b, OFFSET_TO_POINTS)
    (table,) = struct.unpack_from("<q", b, start)
    rng = np.random.default_rng(1)
    return patch(b, table, rng.integers(0, 256, len(b) - table, dtype=np.uint8).tobytes())


def _laz_zero_body(b: bytes) -> bytes:
    start = _u32(b, OFFSET_TO_POINTS) + 8
    return patch(b, start, bytes(min(400, len(b) - start - 64)))


def _laz_drop_laszip_vlr(b: bytes) -> bytes:
    at = b.find(b"laszip encoded")
    assert at > 0
    return patch(b, at, b"notzip encoded")


def _laszip_vlr_data(b: bytes) -> int:
    """Byte offset of the laszip VLR's payload (its header starts 2 bytes before the user id)."""
    at = b.find(b"laszip encoded")
    assert at > 0
    return at - 2 + 54


def _laszip(offset: int, fmt: str, value: int) -> Callable[[bytes], bytes]:
    """Set a field of the laszip VLR payload (chunk size at 12, item count at 32, items from
    34 as (type, size, version) u16 triples)."""
    return lambda b: patch(b, _laszip_vlr_data(b) + offset, struct.pack(fmt, value))


def _laz_layer_size(b: bytes) -> bytes:
    """A garbage size of the first chunk's third layer (LAS 1.4 layered chunk: one raw point
    record, a u32 point count, then one u32 size per layer)."""
    record = struct.unpack_from("<H", b, RECORD_LENGTH)[0]
    return patch(b, _u32(b, OFFSET_TO_POINTS) + 8 + record + 4 + 8, struct.pack("<I", 2**32 - 1))


def _laz_table(
    entries: Callable[[int], list[tuple[int, int]]], variable: bool = False
) -> Callable[[bytes], bytes]:
    """Re-encode the chunk table with ``entries(chunk_bytes)`` as its (points, bytes) entries;
    with ``variable``, the laszip VLR is switched to variable-size chunks."""

    def edit(b: bytes) -> bytes:
        import lazrs

        if variable:
            b = _laszip(12, "<I", 0xFFFFFFFF)(b)
        vlr_at = _laszip_vlr_data(b)
        (count,) = struct.unpack_from("<H", b, vlr_at + 32)
        vlr = lazrs.LazVlr(b[vlr_at : vlr_at + 34 + 6 * count])
        start = _u32(b, OFFSET_TO_POINTS)
        (table,) = struct.unpack_from("<q", b, start)
        out = io.BytesIO()
        lazrs.write_chunk_table(out, entries(table - start - 8), vlr)
        return b[:table] + out.getvalue()

    return edit


def _laz_chunk_count(b: bytes) -> bytes:
    """10^9 points and 10^6 chunks in 1 kB of compressed data."""
    (table,) = struct.unpack_from("<q", b, _u32(b, OFFSET_TO_POINTS))
    b = patch(b, POINT_COUNT_14, struct.pack("<Q", 10**9))
    return patch(b, table + 4, struct.pack("<I", 10**6))


def _ply_text(ascii: bool, edit: Callable[[bytes], bytes]) -> Callable[[Path], bytes]:
    return lambda d: edit(valid_ply_bytes(d, ascii=ascii))


def _replace(old: bytes, new: bytes) -> Callable[[bytes], bytes]:
    def edit(b: bytes) -> bytes:
        assert old in b, old
        return b.replace(old, new, 1)

    return edit


def _ply_drop_z(b: bytes) -> bytes:
    """An ASCII PLY whose vertices have only x and y."""
    head, _, body = b.partition(b"end_header\n")
    lines = head.decode().splitlines()
    props = [ln for ln in lines if ln.startswith("property")]
    z_col = props.index(next(ln for ln in props if ln.split()[-1] == "z"))
    head = "\n".join(ln for ln in lines if ln.split()[-1:] != ["z"]) + "\nend_header\n"
    rows = []
    for row in body.decode().splitlines():
        values = row.split()
        del values[z_col]
        rows.append(" ".join(values))
    return head.encode() + "\n".join(rows).encode() + b"\n"


def _pcd_drop_z(b: bytes) -> bytes:
    """An ASCII PCD without the z field."""
    head, _, body = b.partition(b"DATA ascii\n")
    lines = head.decode().splitlines()
    fields = next(ln for ln in lines if ln.startswith("FIELDS")).split()[1:]
    z = fields.index("z")

    def drop(line: str) -> str:
        parts = line.split()
        return " ".join([parts[0], *[p for i, p in enumerate(parts[1:]) if i != z]])

    keys = ("FIELDS", "SIZE", "TYPE", "COUNT")
    new = [drop(ln) if ln.split()[:1] and ln.split()[0] in keys else ln for ln in lines]
    rows = [
        " ".join(v for i, v in enumerate(r.split()) if i != z) for r in body.decode().split("\n")
    ]
    return ("\n".join(new) + "\nDATA ascii\n" + "\n".join(rows)).encode()


def _jpeg_bytes(seed: int = 0) -> bytes:
    import io

    from PIL import Image

    rng = np.random.default_rng(seed)
    buf = io.BytesIO()
    Image.fromarray(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)).save(buf, "JPEG")
    return buf.getvalue()


def _images(name: str, files: dict[str, Callable[[], bytes]]) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        d = folder / name
        d.mkdir()
        for fname, content in files.items():
            (d / fname).write_bytes(content())
        return d

    return make


def _missing(name: str) -> Callable[[Path], Path]:
    return lambda folder: folder / name


def valid_video_bytes(folder: Path, frames: int = 30) -> bytes:
    """A small MJPG AVI of moving noise (OpenCV)."""
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    path = folder / ".seed.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, (48, 96, 3), dtype=np.uint8)
    for i in range(frames):
        writer.write(np.ascontiguousarray(base[:, i : i + 64]))
    writer.release()
    data = path.read_bytes()
    path.unlink()
    return data


def _config(name: str, text: str | bytes) -> Callable[[Path], Path]:
    raw = text.encode() if isinstance(text, str) else text
    return _file(f"{name}.yaml", lambda d: raw)


_F64 = struct.Struct("<d")


def _set_f64(offset: int, value: float) -> Callable[[bytes], bytes]:
    return lambda b: patch(b, offset, _F64.pack(value))


def _set(offset: int, fmt: str, value: int) -> Callable[[bytes], bytes]:
    return lambda b: patch(b, offset, struct.pack(fmt, value))


def _huge_coordinates(b: bytes) -> bytes:
    """Scale and offset that overflow float64 when applied (x * 1e306 + 1.7e308)."""
    return patch(patch(b, SCALE_X, _F64.pack(1e306)), OFFSET_X, _F64.pack(1.7e308))


def _huge_equal_scales(b: bytes) -> bytes:
    """Equal x/y/z scales of 1e306 (what the axis analysis accepts) that overflow float64."""
    for axis in range(3):
        b = patch(b, SCALE_X + 8 * axis, _F64.pack(1e306))
    return b


LAS_CASES = [
    Case("las_zero_bytes", "info", _file("zero.las", lambda d: b""), InputError),
    Case("las_not_las", "info", _las("not_las", lambda b: b"PLYX" + b[4:]), InputError),
    Case("las_truncated_header", "info", _las("trunc_header", lambda b: b[:150]), InputError),
    Case("las_truncated_in_vlrs", "convert", _las("trunc_vlr", lambda b: b[:400]), InputError),
    Case("las_truncated_points", "convert", _las("trunc_pts", lambda b: b[:-333]), InputError),
    Case("las_truncated_points_align", "align", _las("trunc_al", lambda b: b[:-50]), InputError),
    Case("las_header_size_small", "info", _las("hs_small", _set(94, "<H", 100)), InputError),
    Case("las_header_size_past_data", "info", _las("hs_big", _set(94, "<H", 3000)), InputError),
    Case("las14_header_size_227", "info", _las("hs_227", _set(94, "<H", 227)), InputError),
    Case("las_data_offset_past_end", "info", _las("off_end", _set(96, "<I", 10**8)), InputError),
    Case("las_data_offset_in_header", "info", _las("off_in", _set(96, "<I", 200)), InputError),
    Case("las_count_vs_size", "convert", _las("count", _set(247, "<Q", 201)), InputError),
    Case("las_count_1e12", "convert", _las("count_big", _set(247, "<Q", 10**12)), InputError),
    Case("las_record_too_small", "convert", _las("rec_small", _set(105, "<H", 10)), InputError),
    Case("las_unknown_format", "info", _las("fmt13", _set(104, "<B", 13)), InputError),
    Case("las_bad_version", "info", _las("version", _set(24, "<B", 2)), InputError),
    Case("las_scale_zero", "convert", _las("scale0", _set_f64(131, 0.0)), InputError),
    Case("las_scale_nan", "info", _las("scale_nan", _set_f64(139, float("nan"))), InputError),
    Case("las_offset_nan", "convert", _las("off_nan", _set_f64(163, float("nan"))), InputError),
    Case("las_offset_inf", "align", _las("off_inf", _set_f64(171, float("inf"))), InputError),
    Case("las_huge_coordinates", "convert", _las("huge", _huge_coordinates), InputError),
    Case("las_huge_coordinates_align", "align", _las("huge_al", _huge_equal_scales), InputError),
    Case("las_vlr_count_huge", "info", _las("vlrs", _set(100, "<I", 10**9)), InputError),
    Case(
        "las_vlr_length_past_data", "info", _las("vlr_len", _set(375 + 20, "<H", 9000)), InputError
    ),
    Case(
        "laz_truncated",
        "convert",
        _las("laz_trunc", lambda b: b[: len(b) * 2 // 3], "laz"),
        InputError,
    ),
    Case(
        "laz_chunk_table_corrupt",
        "convert",
        _las("laz_ct", _laz_chunk_table_garbage, "laz"),
        InputError,
    ),
    Case(
        "laz_chunk_table_offset_past_end",
        "convert",
        _las("laz_cto", lambda b: patch(b, _u32(b, 96), struct.pack("<q", 10**12)), "laz"),
        InputError,
    ),
    Case("laz_zeroed_body", "convert", _las("laz_zero", _laz_zero_body, "laz"), InputError),
    Case(
        "laz_without_laszip_vlr",
        "convert",
        _las("laz_novlr", _laz_drop_laszip_vlr, "laz"),
        InputError,
        "vlr.laszip",
    ),
    Case(
        "laz_layer_size_garbage",
        "convert",
        _las("laz_layer", _laz_layer_size, "laz"),
        InputError,
        "laz.chunk[0].layers",
    ),
    Case(
        "laz_chunk_size_2e31",
        "convert",
        _las("laz_cs_big", _laszip(12, "<I", 2**31), "laz"),
        InputError,
        "laz.vlr.chunk_size",
    ),
    Case(
        "laz_chunk_size_vs_chunk_count",
        "info",
        _las("laz_cs_1", _laszip(12, "<I", 1), "laz"),
        InputError,
        "laz.vlr.chunk_size",
    ),
    Case(
        "laz_item_size_vs_record_length",
        "convert",
        _las("laz_item", _laszip(34 + 6 + 2, "<H", 8), "laz"),
        InputError,
        "laz.vlr.items",
    ),
    Case(
        "laz_item_count_vs_vlr_length",
        "info",
        _las("laz_nitems", _laszip(32, "<H", 65535), "laz"),
        InputError,
        "laz.vlr.items",
    ),
    Case(
        "laz_compressor_vs_point_format",
        "convert",
        _las("laz_comp", _laszip(0, "<H", 2), "laz"),
        InputError,
        "laz.vlr.compressor",
    ),
    Case(
        "laz_chunk_count_vs_data",
        "info",
        _las("laz_nchunks", _laz_chunk_count, "laz"),
        InputError,
        "laz.chunk_table.number_of_chunks",
    ),
    Case(
        "laz_chunk_bytes_past_data",
        "convert",
        _las("laz_cbytes", _laz_table(lambda n: [(0, n + 500)]), "laz"),
        InputError,
        "laz.chunk_table.byte_counts",
    ),
    Case(
        "laz_variable_chunk_points_vs_header",
        "convert",
        _las("laz_vpoints", _laz_table(lambda n: [(199, n)], variable=True), "laz"),
        InputError,
        "laz.chunk_table.point_counts",
    ),
    Case(
        "laz_variable_chunk_too_big",
        "info",
        _las(
            "laz_vbig",
            lambda b: _laz_table(lambda n: [(10**8, n)], variable=True)(
                patch(b, POINT_COUNT_14, struct.pack("<Q", 10**8))
            ),
            "laz",
        ),
        InputError,
        "laz.chunk_table.point_counts",
    ),
    Case(
        "las14_evlr_offset_past_end",
        "info",
        _evlr("evlr_end", lambda b: patch(b, START_OF_EVLR, struct.pack("<Q", len(b) + 10**6))),
        InputError,
    ),
    Case(
        "las14_evlr_count_huge",
        "info",
        _evlr("evlr_count", _set(EVLR_COUNT, "<I", 10**9)),
        InputError,
    ),
    Case(
        "las14_evlr_length_past_end",
        "convert",
        _evlr("evlr_len", lambda b: patch(b, _evlr_start(b) + 20, struct.pack("<Q", 10**12))),
        InputError,
    ),
    Case(
        "las14_evlr_inside_points",
        "convert",
        _evlr("evlr_in", lambda b: patch(b, START_OF_EVLR, struct.pack("<Q", _u32(b, 96) + 10))),
        InputError,
    ),
]

PLY_PCD_CASES = [
    Case(
        "ply_vertex_count_too_big",
        "convert",
        _file(
            "count.ply", _ply_text(False, _replace(b"element vertex 20", b"element vertex 2000"))
        ),
        InputError,
    ),
    Case(
        "ply_ascii_vertex_count_too_big",
        "info",
        _file("acount.ply", _ply_text(True, _replace(b"element vertex 20", b"element vertex 21"))),
        InputError,
    ),
    Case(
        "ply_negative_vertex_count",
        "info",
        _file("neg.ply", _ply_text(False, _replace(b"element vertex 20", b"element vertex -5"))),
        InputError,
    ),
    Case(
        "ply_truncated_binary_body",
        "convert",
        _file("trunc.ply", lambda d: valid_ply_bytes(d)[:-37]),
        InputError,
    ),
    Case("ply_missing_z", "convert", _file("noz.ply", _ply_text(True, _ply_drop_z)), InputError),
    Case(
        "ply_no_end_header",
        "info",
        _file("noend.ply", _ply_text(False, lambda b: b.replace(b"end_header\n", b"end_headr\n"))),
        InputError,
    ),
    Case(
        "ply_bad_format",
        "info",
        _file(
            "fmt.ply", _ply_text(False, _replace(b"binary_little_endian", b"binary_middle_endian"))
        ),
        InputError,
    ),
    Case(
        "ply_ascii_garbage_value",
        "convert",
        _file("garbage.ply", _ply_text(True, lambda b: b[:-8] + b"abc def\n")),
        InputError,
    ),
    Case(
        "pcd_points_mismatch",
        "convert",
        _file("points.pcd", lambda d: _replace(b"POINTS 20", b"POINTS 25")(valid_pcd_bytes(d))),
        InputError,
    ),
    Case(
        "pcd_truncated_binary_body",
        "info",
        _file("trunc.pcd", lambda d: valid_pcd_bytes(d)[:-41]),
        InputError,
    ),
    Case(
        "pcd_missing_z",
        "convert",
        _file("noz.pcd", lambda d: _pcd_drop_z(valid_pcd_bytes(d, "ascii"))),
        InputError,
    ),
    Case(
        "pcd_unknown_data",
        "info",
        _file("data.pcd", lambda d: _replace(b"DATA binary", b"DATA zipped")(valid_pcd_bytes(d))),
        InputError,
    ),
    Case(
        "pcd_compressed_garbage", "convert", _file("lzf.pcd", _pcd_compressed_garbage), InputError
    ),
    Case(
        "pcd_ascii_count_too_big",
        "info",
        _file(
            "acount.pcd",
            lambda d: _replace(b"WIDTH 20", b"WIDTH 30")(
                _replace(b"POINTS 20", b"POINTS 30")(valid_pcd_bytes(d, "ascii"))
            ),
        ),
        InputError,
    ),
    Case("cloud_unknown_extension", "info", _file("cloud.xyzq", lambda d: b"1 2 3\n"), InputError),
    Case("e57_not_e57", "info", _file("scan.e57", lambda d: b"ASTM-E57" + bytes(500)), InputError),
]

IMAGE_VIDEO_CASES = [
    Case(
        "images_zero_byte_jpegs",
        "sfm",
        _images("zero", {f"IMG_{i}.jpg": lambda: b"" for i in range(3)}),
        InputError,
    ),
    Case(
        "images_text_with_image_names",
        "sfm",
        _images("text", {f"IMG_{i}.JPG": lambda: b"not a photo\n" for i in range(3)}),
        InputError,
    ),
    Case("images_one_image", "sfm", _images("one", {"IMG_0.jpg": _jpeg_bytes}), InputError),
    Case("images_empty_folder", "sfm", _images("empty", {}), InputError),
    Case("images_missing_folder", "sfm", _missing("no_such_photos"), InputError),
    Case(
        "images_truncated_jpegs",
        "sfm",
        _images("cut", {f"IMG_{i}.jpg": (lambda i=i: _jpeg_bytes(i)[:200]) for i in range(3)}),
        InputError,
    ),
    Case(
        "video_truncated",
        "frames",
        _file("cut.avi", lambda d: valid_video_bytes(d)[:600]),
        InputError,
    ),
    Case("video_zero_bytes", "frames", _file("zero.mp4", lambda d: b""), InputError),
    Case(
        "video_text_named_mp4",
        "frames",
        _file("text.mp4", lambda d: b"this is not a video\n" * 50),
        InputError,
    ),
    Case("video_missing", "frames", _missing("no_such_video.mp4"), InputError),
]

_GOOD_STAGE = "stages:\n  scene: {type: synth}\n"

CONFIG_CASES = [
    Case(
        "config_unknown_top_key",
        "validate",
        _config("top", "name: x\nwrokers: 2\n" + _GOOD_STAGE),
        ConfigError,
    ),
    Case(
        "config_unknown_stage_key",
        "run",
        _config("stage", "stages:\n  scene: {type: synth, sead: 1}\n"),
        ConfigError,
    ),
    Case(
        "config_unknown_executor_key",
        "run",
        _config("exe", "executor: {type: local, threads: 2}\n"),
        ConfigError,
    ),
    Case(
        "config_wrong_type_seed", "run", _config("seed", "seed: abc\n" + _GOOD_STAGE), ConfigError
    ),
    Case(
        "config_wrong_type_workers",
        "validate",
        _config("workers", "executor: {workers: two}\n"),
        ConfigError,
    ),
    Case(
        "config_wrong_type_stages",
        "run",
        _config("stages_list", "stages: [synth, metrics]\n"),
        ConfigError,
    ),
    Case(
        "config_negative_workers", "run", _config("neg", "executor: {workers: -1}\n"), ConfigError
    ),
    Case(
        "config_unknown_executor",
        "run",
        _config("exe_type", "executor: {type: slurm}\n"),
        ConfigError,
    ),
    Case(
        "config_missing_required_input",
        "run",
        _config("required", "stages:\n  align: {type: align_axes}\n"),
        ConfigError,
    ),
    Case(
        "config_unknown_stage_type",
        "validate",
        _config("type", "stages:\n  s: {type: synthh}\n"),
        ConfigError,
    ),
    Case(
        "config_bad_yaml",
        "run",
        _config("bad_yaml", "stages:\n  scene: {type: synth\n"),
        ConfigError,
    ),
    Case(
        "config_bad_yaml_tabs", "validate", _config("tabs", "stages:\n\tscene: {}\n"), ConfigError
    ),
    Case(
        "config_unsafe_python_object",
        "run",
        _config("unsafe", "name: !!python/object/apply:os.system ['touch PWNED']\n"),
        ConfigError,
    ),
    Case(
        "config_unsafe_python_name",
        "validate",
        _config("unsafe2", "stages:\n  scene: !!python/name:os.system {}\n"),
        ConfigError,
    ),
    Case("config_top_level_list", "run", _config("list", "- stages\n"), ConfigError),
    Case(
        "config_not_utf8",
        "run",
        _config("latin1", "name: caf\xe9\n".encode("latin-1")),
        ConfigError,
    ),
    Case(
        "config_input_from_later_stage",
        "run",
        _config(
            "later",
            "stages:\n  align: {type: align_axes, inputs: {lidar: scene.lidar}}\n"
            "  scene: {type: synth}\n",
        ),
        ConfigError,
    ),
    Case(
        "config_input_from_itself",
        "validate",
        _config(
            "self",
            "stages:\n  scene: {type: synth}\n"
            "  align: {type: align_axes, inputs: {lidar: align.lidar}}\n",
        ),
        ConfigError,
    ),
    Case(
        "config_input_unknown_output",
        "run",
        _config(
            "noout",
            "stages:\n  scene: {type: synth}\n"
            "  align: {type: align_axes, inputs: {lidar: scene.lidr}}\n",
        ),
        ConfigError,
    ),
    Case(
        "config_run_name_escapes",
        "run",
        _config("escape_name", "name: ../../outside\n" + _GOOD_STAGE),
        ConfigError,
    ),
    Case(
        "config_stage_name_escapes",
        "run",
        _config("escape_stage", "stages:\n  ../outside: {type: synth}\n"),
        ConfigError,
    ),
    Case(
        "config_stage_name_absolute",
        "validate",
        _config("abs_stage", "stages:\n  /tmp/outside: {type: synth}\n"),
        ConfigError,
    ),
    Case(
        "config_run_name_only_dots",
        "run",
        _config("dots_name", "name: '..'\n" + _GOOD_STAGE),
        ConfigError,
    ),
    Case(
        "config_max_memory_not_a_size",
        "validate",
        _config("max_memory", "executor: {max_memory: lots}\n" + _GOOD_STAGE),
        ConfigError,
    ),
    Case("config_missing_file", "run", _missing("no_such_config.yaml"), ConfigError),
]

CASES: list[Case] = [*LAS_CASES, *PLY_PCD_CASES, *IMAGE_VIDEO_CASES, *CONFIG_CASES]
assert len({c.name for c in CASES}) == len(CASES), "case names must be unique"


def argv_for(case: Case, bad: Path, out: Path) -> list[str]:
    """The ``fusion`` command line that feeds ``bad`` to the case's command, writing under out."""
    cmd = case.command
    if cmd == "info":
        return ["-q", "info", str(bad)]
    if cmd == "convert":
        suffix = ".ply" if bad.suffix in (".ply", ".pcd") else ".laz"
        return ["-q", "convert", str(bad), str(out / f"converted{suffix}")]
    if cmd == "align":
        return ["-q", "align-axes", str(bad), str(out / "aligned.las"), "--workers", "1"]
    if cmd == "sfm":
        return ["-q", "sfm", str(bad), "--out", str(out / "sfm")]
    if cmd == "frames":
        return ["-q", "frames", str(bad), "--out", str(out / "frames")]
    if cmd == "run":
        return ["-q", "run", str(bad), "--out", str(out / "run")]
    if cmd == "validate":
        return ["-q", "config", "validate", str(bad)]
    raise ValueError(f"unknown command {cmd!r}")


def library_call(case: Case, bad: Path, out: Path) -> None:
    """Call the library function behind the case's command (raises the case's error)."""
    cmd = case.command
    if cmd == "info":
        from fusion.io import cloud_format, read_cloud
        from fusion.io.las import las_info

        _ = las_info(bad) if cloud_format(bad) in ("las", "laz") else read_cloud(bad)
    elif cmd in ("convert", "align"):
        from fusion.io import read_cloud

        read_cloud(bad)
    elif cmd == "sfm":
        from fusion.sfm import reconstruct

        reconstruct(bad, out / "sfm", progress=False)
    elif cmd == "frames":
        from fusion.sfm import FramesOptions, extract_frames

        extract_frames(bad, out / "frames", FramesOptions(), progress=False)
    else:
        from fusion.pipeline import load_plan

        load_plan(bad)
