from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fusion.io.las import write_las
from fusion.metrics import knn_stats
from fusion.metrics.tiled import knn_stats_tiled, plan_tiles
from fusion.parallel import LocalExecutor
from fusion.types import Cloud


@pytest.fixture(scope="module")
def las(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rng = np.random.default_rng(4)
    # A plane with clusters of different density, so that tiles are uneven.
    xyz = np.r_[
        np.c_[rng.uniform(0, 40, (60_000, 2)), rng.normal(0, 0.01, 60_000)],
        np.c_[rng.normal(10, 1, (40_000, 2)), rng.normal(0, 0.01, 40_000)],
    ]
    path = tmp_path_factory.mktemp("tiled") / "c.las"
    write_las(path, Cloud(xyz=xyz + [1000.0, 2000.0, 10.0], offset=[1000.0, 2000.0, 0.0]))
    return path


def test_tiles_cover_every_point_once(las: Path) -> None:
    boxes = plan_tiles(las, 20_000, 30_000)
    assert len(boxes) >= 5
    from fusion.io.las import read_las

    xyz = read_las(las).xyz
    inside = np.zeros(len(xyz), int)
    for x0, x1, y0, y1 in boxes:
        inside += (xyz[:, 0] >= x0) & (xyz[:, 0] < x1) & (xyz[:, 1] >= y0) & (xyz[:, 1] < y1)
    assert (inside == 1).all()


def test_tiled_knn_equals_one_tree(las: Path) -> None:
    from fusion.io.las import read_las

    full = knn_stats(read_las(las).xyz, 20)
    with LocalExecutor(2, 2) as ex:
        tiled, counts = knn_stats_tiled(las, ex, k=20, tile_points=20_000, chunk_points=30_000)
    assert counts["tiles"] >= 5 and counts["uncertain"] == 0
    assert tiled.points == full.points
    assert tiled.mean == pytest.approx(full.mean, rel=1e-12)
    assert tiled.std == pytest.approx(full.std, rel=1e-9)
    assert tiled.nn_mean == pytest.approx(full.nn_mean, rel=1e-12)
    for q in (5, 50, 95):
        assert tiled.percentiles[q] == pytest.approx(full.percentiles[q], rel=0.005)
