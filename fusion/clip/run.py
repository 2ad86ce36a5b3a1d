"""Clipping whole files: LAS/LAZ streamed in chunks (masks computed on the executor's workers),
other formats read whole; outputs written atomically."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fusion.clip.base import Region
from fusion.errors import InputError
from fusion.progress import track
from fusion.types import F64, Cloud

CHUNK_POINTS = 2_000_000


@dataclass(frozen=True)
class ClipCounts:
    """Points kept and removed of one cloud.

    Attributes:
        file: the input file.
        points: points read.
        kept: points inside the region.
    """

    file: str
    points: int
    kept: int

    @property
    def removed(self) -> int:
        """Points outside the region."""
        return self.points - self.kept

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "file": self.file,
            "points": self.points,
            "kept": self.kept,
            "removed": self.removed,
            "kept_share": self.kept / self.points if self.points else 0.0,
        }


def is_las(path: str | Path) -> bool:
    """Whether ``path`` is a LAS/LAZ file (streamed in chunks)."""
    return Path(path).suffix.lower() in (".las", ".laz")


def read_whole(path: str | Path) -> Cloud:
    """Read a cloud whole; an empty cloud is an :class:`InputError` naming the file."""
    from fusion.io import read_cloud

    cloud = read_cloud(path)
    if len(cloud) == 0:
        raise InputError(path, "the cloud has no points", expected="a non-empty cloud")
    return cloud


def las_bounds(path: str | Path) -> tuple[F64, F64]:
    """(min, max) (3,) corners of a cloud file (LAS: from the header; else by reading it).

    Raises:
        InputError: an empty cloud.
    """
    if is_las(path):
        from fusion.io.las import las_info

        info = las_info(path)
        if info.point_count == 0:
            raise InputError(path, "the cloud has no points", expected="a non-empty cloud")
        return info.mins, info.maxs
    xyz = read_whole(path).xyz
    return xyz.min(axis=0), xyz.max(axis=0)


def check_overlap(
    a_bounds: tuple[F64, F64], b_bounds: tuple[F64, F64], a_name: str, b_name: str, slack: float
) -> None:
    """Raise when two bounding boxes, each grown by ``slack``, do not intersect: the clouds are
    then not in the same frame (e.g. a photo cloud not mapped by its registration).

    Raises:
        InputError: naming ``b_name`` and both boxes.
    """
    lo = np.maximum(a_bounds[0], b_bounds[0])
    hi = np.minimum(a_bounds[1], b_bounds[1])
    if np.all(hi + slack >= lo):
        return

    def box(b: tuple[F64, F64]) -> str:
        return f"[{np.round(b[0], 2).tolist()} .. {np.round(b[1], 2).tolist()}]"

    raise InputError(
        b_name,
        f"does not overlap {a_name}: bounding boxes {box(b_bounds)} and {box(a_bounds)} are "
        "disjoint; the clouds are in different frames",
        expected="clouds in the same frame (map the photo cloud with its registration)",
    )


def _mask_task(task: tuple[str, int, int, Region]) -> np.ndarray:
    from fusion.io.las import las_info, read_xyz_range

    path, start, count, region = task
    info = las_info(path)
    raw = read_xyz_range(path, start, count)
    cols = np.empty((3, count))  # one contiguous row per axis; .T is the (N, 3) view
    for a in range(3):
        np.multiply(raw[a], info.scale[a], out=cols[a])
        cols[a] += info.offset[a]
    return np.packbits(region.contains(cols.T))


def _copy_kept_records(
    p: Path, out: Path, info: Any, ranges: list[tuple[int, int]], masks: Any
) -> int:
    """Write the records of uncompressed LAS ``p`` whose mask bit is set to ``out`` (LAS/LAZ)
    byte for byte: same point format, scales, offsets, VLRs (CRS, extra bytes), no decoding.
    laspy recomputes the header's counts and bounds. Returns the number of points written.

    Raises:
        InputError: a record length that does not match the point format, or nothing kept.
    """
    import laspy

    from fusion.atomic import temp_name

    with laspy.open(p, mode="r") as reader:
        header = reader.header
    fmt = header.point_format
    dtype = fmt.dtype()
    if dtype.itemsize != info.point_record_length:
        raise InputError(
            p,
            f"point records are {info.point_record_length} bytes, format {fmt.id} with its extra "
            f"bytes has {dtype.itemsize}",
            field="point_data_record_length",
        )
    tmp = temp_name(out)
    kept = 0
    compress = out.suffix.lower() == ".laz"
    try:
        with laspy.open(tmp, mode="w", header=header, do_compress=compress) as writer:
            for (start, count), packed in track(
                zip(ranges, masks, strict=True), desc="clip", total=len(ranges), unit="chunk"
            ):
                mask = np.unpackbits(packed, count=count).astype(bool)
                # One mapping per chunk, dropped after the copy: pages of the file do not
                # accumulate in this process's resident memory.
                mm = np.memmap(
                    p,
                    dtype=dtype,
                    mode="r",
                    offset=info.offset_to_point_data + start * dtype.itemsize,
                    shape=(count,),
                )
                block = np.asarray(mm[mask])
                del mm
                kept += len(block)
                if len(block):
                    writer.write_points(laspy.PackedPointRecord(block, fmt))
        _check_kept(p, kept, info.point_count)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return kept


def clip_file(
    path: str | Path,
    out_path: str | Path,
    region: Region,
    *,
    executor: Any = None,
    chunk_points: int = CHUNK_POINTS,
) -> ClipCounts:
    """Write the points of ``path`` inside ``region`` to ``out_path`` (atomically).

    LAS/LAZ inputs are streamed: workers compute inside-masks of point ranges while this
    process reads the same ranges in order and writes the kept points, so memory is bounded
    by a few chunks. From uncompressed LAS the kept records are copied verbatim (every field,
    extra bytes and VLRs included); LAZ is decoded and re-encoded. Other formats are read
    whole.

    Raises:
        InputError: empty input, unreadable file, or no point inside the region.
    """
    from fusion.io import write_cloud
    from fusion.resources import check_disk_space

    p, out = Path(path), Path(out_path)
    if not is_las(p):
        cloud = read_whole(p)
        mask = region.contains(cloud.xyz)
        _check_kept(p, int(mask.sum()), len(cloud))
        # The kept points in the input's encoding at most (a subset of the input).
        check_disk_space(out.parent, p.stat().st_size, what=f"writing {out}")
        write_cloud(out, cloud.select(mask))
        return ClipCounts(str(p), len(cloud), int(mask.sum()))
    from fusion.io.las import chunk_ranges, iter_las_chunks, las_info, writer_for_cloud
    from fusion.parallel import LocalExecutor

    info = las_info(p)
    if info.point_count == 0:
        raise InputError(p, "the cloud has no points", expected="a non-empty cloud")
    # At most every input record (a LAZ output is smaller; colour and attributes are kept).
    need = info.point_count * info.point_record_length + info.offset_to_point_data
    check_disk_space(out.parent, need, what=f"writing {out}")
    ranges = chunk_ranges(info.point_count, chunk_points)
    tasks = [(str(p), s, c, region) for s, c in ranges]
    ex = executor if executor is not None else LocalExecutor(workers=0)
    masks = ex.map(_mask_task, tasks, describe=lambda t: f"{t[0]} points [{t[1]}, {t[1] + t[2]})")
    if not info.compressed and out.suffix.lower() in (".las", ".laz"):
        out.parent.mkdir(parents=True, exist_ok=True)
        return ClipCounts(str(p), info.point_count, _copy_kept_records(p, out, info, ranges, masks))
    chunks = iter_las_chunks(p, chunk_points=chunk_points)
    kept = 0
    if out.suffix.lower() in (".las", ".laz"):
        first = next(iter_las_chunks(p, chunk_points=1))
        with writer_for_cloud(out, first) as writer:
            for chunk, packed in track(
                zip(chunks, masks, strict=True), desc="clip", total=len(tasks), unit="chunk"
            ):
                mask = np.unpackbits(packed, count=len(chunk)).astype(bool)
                kept += int(mask.sum())
                writer.write(chunk.select(mask))
            _check_kept(p, kept, info.point_count)
    else:
        parts = []
        for chunk, packed in zip(chunks, masks, strict=True):
            mask = np.unpackbits(packed, count=len(chunk)).astype(bool)
            parts.append(chunk.select(mask))
        kept = sum(len(c) for c in parts)
        _check_kept(p, kept, info.point_count)
        write_cloud(out, Cloud.concat(parts))
    return ClipCounts(str(p), info.point_count, kept)


def _check_kept(path: Path, kept: int, total: int) -> None:
    if kept == 0:
        raise InputError(
            path,
            f"no point of {total} lies inside the clip region",
            expected="a cloud in the same frame as the reference or cameras",
        )
