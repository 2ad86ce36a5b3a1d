"""E57 reader (through pye57): poses, colours, intensity, malformed files, real files."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from fusion.errors import InputError, MissingDependency
from fusion.io import read_cloud
from fusion.io.colmap import rotation_from_quaternion
from fusion.io.e57 import read_e57

pye57 = pytest.importorskip("pye57")


def _scan(rng: np.random.Generator, n: int, colours: bool) -> dict[str, np.ndarray]:
    data = {
        "cartesianX": rng.normal(size=n),
        "cartesianY": rng.normal(size=n),
        "cartesianZ": rng.normal(size=n),
        "intensity": rng.random(n),
    }
    if colours:
        for c in ("colorRed", "colorGreen", "colorBlue"):
            data[c] = rng.integers(0, 256, n).astype(np.uint8)
    return data


def _xyz(data: dict[str, np.ndarray]) -> np.ndarray:
    return np.column_stack([data["cartesianX"], data["cartesianY"], data["cartesianZ"]])


def test_scans_are_posed_into_the_world_frame(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    path = tmp_path / "two.e57"
    q = np.array([0.9, 0.1, -0.3, 0.2])
    q /= np.linalg.norm(q)
    poses = [(q, np.array([10.0, -5.0, 2.0])), (np.array([1.0, 0, 0, 0]), np.array([1.0, 2, 3]))]
    scans = [_scan(rng, 50, True), _scan(rng, 30, True)]
    with pye57.E57(str(path), mode="w") as e:
        for data, (rot, trans) in zip(scans, poses):
            e.write_scan_raw(data, rotation=rot, translation=trans)
    c = read_e57(path)
    assert len(c) == 80
    np.testing.assert_array_equal(c.attributes["scan_index"], [0] * 50 + [1] * 30)
    for i, (data, (rot, trans)) in enumerate(zip(scans, poses)):
        m = c.attributes["scan_index"] == i
        R = rotation_from_quaternion(tuple(rot))
        # pye57 stores coordinates as single precision
        np.testing.assert_allclose(c.xyz[m], _xyz(data) @ R.T + trans, atol=1e-5)
        rgb = np.column_stack([data[k] for k in ("colorRed", "colorGreen", "colorBlue")])
        assert c.rgb is not None
        np.testing.assert_array_equal(c.rgb[m], rgb)
        np.testing.assert_allclose(c.attributes["intensity"][m], data["intensity"], atol=1e-6)
    assert [s["points"] for s in c.meta["e57"]["scans"]] == [50, 30]
    np.testing.assert_array_equal(read_cloud(path).xyz, c.xyz)


def test_colour_only_when_every_scan_has_it(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    path = tmp_path / "mixed.e57"
    with pye57.E57(str(path), mode="w") as e:
        e.write_scan_raw(_scan(rng, 5, True))
        e.write_scan_raw(_scan(rng, 6, False))
    c = read_e57(path)
    assert len(c) == 11 and c.rgb is None


def test_missing_pye57_is_a_missing_dependency(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "pye57", None)
    with pytest.raises(MissingDependency, match=r"fusion\[e57\]"):
        read_e57(tmp_path / "x.e57")


def test_not_an_e57_file(tmp_path: Path) -> None:
    path = tmp_path / "fake.e57"
    path.write_bytes(b"ASTM-E57" + bytes(2000))
    with pytest.raises(InputError, match="fake.e57"):
        read_e57(path)
    with pytest.raises(InputError, match="missing.e57"):
        read_e57(tmp_path / "missing.e57")


# --- real files ---------------------------------------------------------------------------

_LIBE57 = {
    "reference/bunnyDouble.e57": (30_571, False),
    "self/ColouredCubeDouble.e57": (7_680, True),
    "self/ColouredCubeFloat.e57": (7_680, True),
    "3rdParty/las2e57/ColourRepresentation.e57": (153, True),
    "self/ZeroPoints.e57": "no valid points",
    "self/ZeroPointsInvalid.e57": "no valid points",
    "self/InvalidCVHeader.e57": "no valid points",
    "self/PinholeImageWithDistortionParameters.e57": "no scans",
    "self/empty.e57": "no scans",
    "self/bad-crc.e57": "checksum mismatch",
}
_PYE57 = {
    "pumpAVisualReferenceImage.e57": (155_201, True),
    "testWithNormals.e57": (2, False),
    "translationWithoutRotation.e57": (4, False),
}
_PDAL = {
    "A4.e57": 4,
    "A4_moved.e57": 4,
    "A_B.e57": 6,
    "A_B_different_dims.e57": 2,
    "A_merged_B.e57": 6,
    "A_moved_B.e57": 6,
    "B2.e57": 2,
}


def _folder(shared_data: Path, name: str) -> Path:
    folder = shared_data / name
    if not folder.is_dir():
        pytest.skip(f"{name} is not in the shared data")
    return folder


@pytest.mark.shared_data
@pytest.mark.parametrize("name", sorted(_LIBE57))
def test_libe57format_files(shared_data: Path, name: str) -> None:
    path = _folder(shared_data, "e57_libe57format_testdata") / name
    expected = _LIBE57[name]
    if isinstance(expected, str):
        with pytest.raises(InputError, match=expected) as info:
            read_e57(path)
        assert path.name in str(info.value)
        return
    count, has_rgb = expected
    c = read_e57(path)
    assert len(c) == count and (c.rgb is not None) == has_rgb
    assert np.isfinite(c.xyz).all()
    if name.startswith("3rdParty"):  # 16-bit colour limits (0..65535) scaled to 8 bits
        assert c.rgb is not None and c.rgb.max() > 200


@pytest.mark.shared_data
@pytest.mark.parametrize("name", sorted(_PYE57))
def test_pye57_files_match_pye57(shared_data: Path, name: str) -> None:
    path = _folder(shared_data, "e57_pye57_testdata") / name
    count, has_rgb = _PYE57[name]
    c = read_e57(path)
    assert len(c) == count and (c.rgb is not None) == has_rgb
    with pye57.E57(str(path)) as e:
        ref = e.read_scan(0, colors=has_rgb, intensity=has_rgb, ignore_missing_fields=True)
    np.testing.assert_allclose(c.xyz, _xyz(ref), atol=1e-9)
    if has_rgb:
        rgb = np.column_stack([ref[k] for k in ("colorRed", "colorGreen", "colorBlue")])
        np.testing.assert_array_equal(c.rgb, rgb)
        np.testing.assert_allclose(c.attributes["intensity"], ref["intensity"], rtol=1e-6)
    if name == "testWithNormals.e57":
        assert c.normals is not None
        np.testing.assert_allclose(np.linalg.norm(c.normals, axis=1), 1.0, atol=1e-5)
    if name == "translationWithoutRotation.e57":
        assert c.xyz[0].tolist() == [4.0, 5.0, 6.0]  # the scan's translation is applied


@pytest.mark.shared_data
@pytest.mark.parametrize("name", sorted(_PDAL))
def test_pdal_e57_files(shared_data: Path, name: str) -> None:
    c = read_e57(_folder(shared_data, "las_pdal_testdata/e57") / name)
    assert len(c) == _PDAL[name]
    assert np.isfinite(c.xyz).all()
