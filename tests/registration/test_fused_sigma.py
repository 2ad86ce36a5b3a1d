"""The fused LAS carries the registration's σ and verdict in a VLR."""

from __future__ import annotations

import json
from pathlib import Path

import laspy
import numpy as np

from fusion.fuse.output import REGISTRATION_VLR, write_fused
from fusion.fuse.voxel import FusedVoxels
from fusion.registration.outputs import registration_uncertainty


def test_the_fused_las_stores_the_registration_sigma(tmp_path: Path) -> None:
    reg = tmp_path / "registration.json"
    sigma = {"rotation_deg": [0.01, 0.02, 0.03], "translation": [0.001] * 3, "scale_pct": 0.02}
    reg.write_text(json.dumps({"sigma": sigma, "degeneracy": {"verdict": "constrained"}}))
    record = registration_uncertainty(reg)
    assert record is not None and record["verdict"] == "constrained"
    n = 50
    rng = np.random.default_rng(0)
    voxels = FusedVoxels(
        xyz=rng.uniform(0, 1, (n, 3)),
        rgb=np.full((n, 3), 100, np.uint8),
        coloured=np.ones(n, bool),
        counts=np.ones((n, 2), np.int64),
        weight=np.ones(n),
        voxel_size_m=np.full(n, 0.01),
    )
    out = write_fused(tmp_path / "fused.las", voxels, ["lidar", "photo"], registration=record)
    las = laspy.read(out)
    vlr = [v for v in las.header.vlrs if (v.user_id, v.record_id) == REGISTRATION_VLR]
    assert len(vlr) == 1
    assert json.loads(vlr[0].record_data.decode("utf-8"))["sigma"] == sigma


def test_a_truth_file_has_no_sigma(tmp_path: Path) -> None:
    truth = tmp_path / "truth.json"
    truth.write_text(json.dumps({"T_lidar_photo": {"matrix": np.eye(4).tolist()}}))
    assert registration_uncertainty(truth) is None
