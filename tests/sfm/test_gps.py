"""GPS in EXIF: the model is moved and scaled into the LiDAR's CRS (read from its LAS header)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fusion.io.las import las_info
from fusion.sfm import SfmOptions, list_images, load_cameras, reconstruct
from fusion.sfm.gps import crs_to_geodetic, geodetic_to_crs, geodetic_to_enu, resolve_crs
from fusion.synth import load_truth


def _dms(deg: float) -> tuple[float, float, float]:
    a = abs(deg)
    d = int(a)
    m = int((a - d) * 60)
    return float(d), float(m), (a - d - m / 60) * 3600


def _write_gps(path: Path, lat: float, lon: float, alt: float) -> None:
    with Image.open(path) as im:
        im.load()
        exif = im.getexif()
        gps = exif.get_ifd(0x8825)
        gps.update({1: "N" if lat >= 0 else "S", 2: _dms(lat), 3: "E" if lon >= 0 else "W"})
        gps.update({4: _dms(lon), 5: 0, 6: float(alt)})
        im.save(path, quality=95, exif=exif)


def test_enu_of_known_offsets() -> None:
    origin = (48.0, 11.0, 500.0)
    lla = np.array([origin, (48.0 + 1 / 111_200, 11.0, 500.0), (48.0, 11.0, 510.0)])
    enu = geodetic_to_enu(lla)
    np.testing.assert_allclose(enu[0], 0, atol=1e-6)
    assert enu[1, 1] == pytest.approx(1.0, abs=0.01) and abs(enu[1, 0]) < 1e-3
    assert enu[2, 2] == pytest.approx(10.0, abs=1e-3)


def test_geotagged_photos_land_in_the_lidar_crs_global_mapper(
    scene_dir: Path, tmp_path: Path
) -> None:
    truth = load_truth(scene_dir)
    lidar = scene_dir / truth.data["files"]["lidar"]
    crs = resolve_crs(str(lidar))
    assert crs == las_info(lidar).crs_wkt
    photos = tmp_path / "photos"
    shutil.copytree(scene_dir / "photos", photos)
    cams = truth.cameras
    absolute = np.array([c.centre_world for c in cams]) + truth.lidar_offset
    lla = crs_to_geodetic(absolute, crs)
    np.testing.assert_allclose(geodetic_to_crs(lla, crs), absolute, atol=1e-6)
    for cam, (lat, lon, alt) in zip(cams, lla, strict=True):
        _write_gps(photos / cam.name, lat, lon, alt)
    assert all(i.gps is not None for i in list_images(photos))
    out = reconstruct(
        photos,
        tmp_path / "sfm",
        SfmOptions(camera_model="PINHOLE", mapper="global", target_crs=str(lidar), num_threads=1),
        progress=False,
    )
    assert out.summary["georeference"]["frame"] == "crs" and out.summary["mapper"] == "global"
    got = {v.name: v.centre_world for v in load_cameras(out.cameras)}
    err = [np.linalg.norm(got[c.name] - a) for c, a in zip(cams, absolute, strict=True)]
    assert np.median(err) < 0.02  # metres, straight from GPS: no similarity fitted here
