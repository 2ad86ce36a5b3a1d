"""The benchmark's SGBM peer (scripts/dense_sgbm_peer.py) on the tiny plane scene: rectified
pairs whose source lies left or right of the reference give depths on the plane."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from fusion.io import read_cloud

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from dense_sgbm_peer import run_sgbm


def test_sgbm_peer_reconstructs_the_plane(tiny_sfm: Path, tmp_path: Path) -> None:
    res = run_sgbm(str(tiny_sfm), str(tmp_path / "out"))
    cloud = read_cloud(res["cloud"])
    assert res["points"] == len(cloud) > 1000
    # The plane the views see: z ≈ 4 at x = y = 0, normal (0, -0.35, -1) normalised.
    n = np.array([0.0, -0.35, -1.0]) / np.linalg.norm([0.0, -0.35, -1.0])
    dist = np.abs(cloud.xyz @ n - n @ np.array([0.0, 0.0, 4.0]))
    assert np.median(dist) < 0.01 and np.percentile(dist, 90) < 0.04
