"""Axis alignment of very large LAS/LAZ building scans (chunked, parallel, bounded memory).

See :mod:`fusion.align.cells` for the per-chunk method, :mod:`fusion.align.histogram` for the
peak and its confidence, :mod:`fusion.align.axes` for the passes over the file.
"""

from __future__ import annotations

from fusion.align.axes import YawEstimate, analyse_file, rotation_for_yaw, write_rotated
from fusion.align.chunk import YawParams
from fusion.align.run import AlignOutputs, SideOutputs, align_axes

__all__ = [
    "AlignOutputs",
    "SideOutputs",
    "YawEstimate",
    "YawParams",
    "align_axes",
    "analyse_file",
    "rotation_for_yaw",
    "write_rotated",
]
