"""Point-cloud readers and writers, one registry keyed by file type.

``read_cloud(path)`` and ``write_cloud(path, cloud)`` dispatch on the file's extension (or, for
a folder, on its content: a COLMAP reconstruction). Third parties add formats through the
entry-point groups ``fusion.readers`` / ``fusion.writers`` (each entry point is named after the
format and names its reader or writer function; see :mod:`fusion.registry`).
"""

from __future__ import annotations

from fusion.io._registry import (
    READERS,
    WRITERS,
    cloud_format,
    read_cloud,
    register_reader,
    register_writer,
    write_cloud,
)

# Built-in formats register themselves on import (explicit imports, no magic).
from fusion.io import las as _las  # noqa: F401  isort: skip
from fusion.io import ply as _ply  # noqa: F401  isort: skip
from fusion.io import pcd as _pcd  # noqa: F401  isort: skip
from fusion.io import e57 as _e57  # noqa: F401  isort: skip
from fusion.io import colmap as _colmap  # noqa: F401  isort: skip

__all__ = [
    "READERS",
    "WRITERS",
    "cloud_format",
    "read_cloud",
    "register_reader",
    "register_writer",
    "write_cloud",
]
