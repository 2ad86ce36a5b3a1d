"""Axis alignment on the real public scans in ../shared/data (skipped when absent)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fusion.align import YawParams
from fusion.align.axes import analyse_cloud, check_estimate
from fusion.errors import AlignmentFailed
from fusion.io import read_cloud
from fusion.types import Sim3

pytestmark = pytest.mark.shared_data


def test_real_lidar_pair_relative_yaw(shared_data: Path) -> None:
    """Two outdoor multi-beam scans with a ground-truth transform (yaw −0.696°): the yaw
    difference of their walls matches it. The scans are sparse (70k points over 40 × 60 m,
    ~150 wall cells), which limits the precision to a few tenths of a degree."""
    folder = shared_data / "ply_small_gicp_lidar_pair"
    source = read_cloud(folder / "source.ply")
    target = read_cloud(folder / "target.ply")
    T = np.loadtxt(folder / "T_target_source.txt")
    gt_yaw = np.degrees(np.arctan2(T[1, 0], T[0, 0]))
    a = analyse_cloud(source.xyz, YawParams())
    b = analyse_cloud(target.xyz, YawParams())
    check_estimate(folder / "source.ply", a, 0.3)
    diff = (b.yaw_deg - a.yaw_deg + 45) % 90 - 45
    assert abs(diff - gt_yaw) < 0.5, (diff, gt_yaw)
    # Rotating the scan by a known yaw moves the estimate by that yaw.
    moved = analyse_cloud(Sim3.from_yaw(np.radians(33.3)).apply(source.xyz), YawParams())
    assert abs((moved.yaw_deg - a.yaw_deg - 33.3 + 45) % 90 - 45) < 0.2


def test_small_indoor_scan_is_refused_for_lack_of_evidence(shared_data: Path) -> None:
    path = shared_data / "e57_pye57_testdata" / "pumpAVisualReferenceImage.e57"
    est = analyse_cloud(read_cloud(path).xyz, YawParams())
    with pytest.raises(AlignmentFailed, match="wall cells"):
        check_estimate(path, est, 0.3)


def test_aerial_scan_without_walls_fails_clearly(shared_data: Path) -> None:
    path = shared_data / "las_pdal_testdata" / "valid" / "autzen_trim.las"
    with pytest.raises(AlignmentFailed, match="no wall surfaces"):
        analyse_cloud(read_cloud(path).xyz, YawParams(), name=str(path))
