"""Scale and place an SfM model from the photos' EXIF GPS positions.

GPS positions (WGS84 latitude, longitude, ellipsoidal altitude) are converted either into a
target CRS (``EPSG:…``, WKT, or a LAS/LAZ file whose header carries the CRS: the LiDAR's frame,
so that registration starts near the truth) or into local east-north-up metres about the first
GPS position; pycolmap's robust alignment of camera centres to locations then moves the model.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fusion.errors import InputError
from fusion.optional import optional_import
from fusion.sfm.images import ImageInfo
from fusion.types import F64

log = logging.getLogger(__name__)


def resolve_crs(target: str) -> str:
    """A CRS string for pyproj: a LAS/LAZ path gives its header's WKT, anything else is kept.

    Raises:
        InputError: the LAS file has no CRS.
    """
    p = Path(target)
    if p.suffix.lower() in (".las", ".laz") and p.is_file():
        from fusion.io.las import las_info

        wkt = las_info(p).crs_wkt
        if not wkt:
            raise InputError(p, "has no CRS in its header", field="header.crs")
        return str(wkt)
    return target


def geodetic_to_enu(lat_lon_alt: F64, origin: Sequence[float] | None = None) -> F64:
    """(N, 3) latitude°, longitude°, altitude m (WGS84) → (N, 3) east, north, up metres about
    ``origin`` (default: the first row)."""
    from pyproj import Transformer

    lla = np.asarray(lat_lon_alt, dtype=np.float64).reshape(-1, 3)
    o = lla[0] if origin is None else np.asarray(origin, dtype=np.float64)
    to_ecef = Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    x, y, z = to_ecef.transform(lla[:, 1], lla[:, 0], lla[:, 2])
    ox, oy, oz = to_ecef.transform(o[1], o[0], o[2])
    lat, lon = np.radians(o[0]), np.radians(o[1])
    R = np.array(
        [
            [-np.sin(lon), np.cos(lon), 0.0],
            [-np.sin(lat) * np.cos(lon), -np.sin(lat) * np.sin(lon), np.cos(lat)],
            [np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)],
        ]
    )
    d = np.stack([np.asarray(x) - ox, np.asarray(y) - oy, np.asarray(z) - oz], axis=1)
    return np.asarray(d @ R.T, dtype=np.float64)


def crs_to_geodetic(xyz: F64, crs: str) -> F64:
    """(N, 3) coordinates in ``crs`` (heights ellipsoidal) → (N, 3) latitude°, longitude°,
    altitude m (WGS84); the inverse of :func:`geodetic_to_crs`."""
    from pyproj import CRS, Transformer

    p = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    tr = Transformer.from_crs(CRS.from_user_input(crs), CRS.from_epsg(4979), always_xy=True)
    lon, lat, alt = tr.transform(p[:, 0], p[:, 1], p[:, 2])
    return np.stack([np.asarray(lat), np.asarray(lon), np.asarray(alt)], axis=1)


def geodetic_to_crs(lat_lon_alt: F64, crs: str) -> F64:
    """(N, 3) latitude°, longitude°, altitude m (WGS84) → (N, 3) coordinates in ``crs``."""
    from pyproj import CRS, Transformer

    lla = np.asarray(lat_lon_alt, dtype=np.float64).reshape(-1, 3)
    tr = Transformer.from_crs(CRS.from_epsg(4979), CRS.from_user_input(crs), always_xy=True)
    x, y, z = tr.transform(lla[:, 1], lla[:, 0], lla[:, 2])
    return np.stack([np.asarray(x), np.asarray(y), np.asarray(z)], axis=1)


def align_to_gps(
    rec: Any, infos: Sequence[ImageInfo], target_crs: str | None, max_error_m: float = 10.0
) -> dict[str, Any]:
    """Transform ``rec`` (pycolmap.Reconstruction, in place) onto the images' GPS positions.

    Returns the georeference record for the summary; the model stays in its own frame (with a
    warning) when fewer than 3 registered images have GPS or the alignment fails.
    """
    import pycolmap

    optional_import("pyproj", "geo", "alignment to EXIF GPS positions")
    registered = {rec.images[i].name for i in rec.reg_image_ids()}
    with_gps = [i for i in infos if i.gps is not None and i.name in registered]
    if len(with_gps) < 3:
        log.warning(
            "only %d registered images carry GPS: the SfM frame stays arbitrary", len(with_gps)
        )
        return {"frame": "arbitrary (unscaled SfM frame)", "gps_images": len(with_gps)}
    lla = np.array([i.gps for i in with_gps], dtype=np.float64)
    if target_crs:
        crs = resolve_crs(target_crs)
        xyz = geodetic_to_crs(lla, crs)
        frame: dict[str, Any] = {"frame": "crs", "crs": crs}
    else:
        xyz = geodetic_to_enu(lla)
        frame = {"frame": "local east-north-up metres", "origin_lat_lon_alt": lla[0].tolist()}
    ransac = pycolmap.RANSACOptions()
    ransac.max_error = max_error_m
    sim = pycolmap.align_reconstruction_to_locations(
        rec, [i.name for i in with_gps], xyz, 3, ransac
    )
    if sim is None:
        log.warning("alignment to the GPS positions failed: the SfM frame stays arbitrary")
        return {"frame": "arbitrary (unscaled SfM frame)", "gps_images": len(with_gps)}
    rec.transform(sim)
    frame.update(gps_images=len(with_gps), T_gps_sfm=np.asarray(sim.matrix()).tolist())
    return frame
