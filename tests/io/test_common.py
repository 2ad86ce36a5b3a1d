"""Attribute checks shared by the PLY and PCD writers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fusion.errors import InputError
from fusion.io import write_cloud
from fusion.types import Cloud


@pytest.mark.parametrize("ext", ["ply", "pcd"])
@pytest.mark.parametrize(
    ("name", "words"),
    [("has space", "cannot be a"), ("X", "clashes with a"), ("w", None)],
)
def test_attribute_names_and_types(tmp_path: Path, ext: str, name: str, words: str | None):
    if ext == "ply" and name == "X":
        name = "x"  # PLY names are case-sensitive, PCD's are not
    n = 10
    cloud = Cloud(xyz=np.zeros((n, 3)), attributes={name: np.ones(n, dtype=np.float16)})
    out = tmp_path / f"c.{ext}"
    if words is None:
        write_cloud(out, cloud)
        assert out.is_file()
        return
    with pytest.raises(InputError, match=f"attributes.{name}: .*{words}"):
        write_cloud(out, cloud)
    assert not out.exists()


@pytest.mark.parametrize("ext", ["ply", "pcd"])
def test_complex_attributes_are_refused(tmp_path: Path, ext: str) -> None:
    cloud = Cloud(xyz=np.zeros((3, 3)), attributes={"z2": np.ones(3, dtype=np.complex64)})
    with pytest.raises(InputError, match="cannot store"):
        write_cloud(tmp_path / f"c.{ext}", cloud)
