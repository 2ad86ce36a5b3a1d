"""fusion as an installable package: the wheel carries the committed learned models."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from fusion.registration.learned.common import default_weights

REPO = Path(__file__).resolve().parents[1]


def test_the_default_weights_are_package_resources() -> None:
    for model in ("deepgmr", "rpmnet"):
        path = default_weights(model)
        assert path.is_file() and path.parent.name == "weights"
        assert path.is_relative_to(REPO / "fusion")


@pytest.mark.slow
def test_the_wheel_holds_both_models(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation"]
    subprocess.run([*cmd, "-w", str(tmp_path), str(REPO)], check=True, capture_output=True)
    (wheel,) = tmp_path.glob("fusion-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    weights = "fusion/registration/learned/weights"
    assert {f"{weights}/deepgmr.pt", f"{weights}/rpmnet.pt", f"{weights}/README.md"} <= names
    assert not any(n.startswith(("tests/", "scripts/")) for n in names)
