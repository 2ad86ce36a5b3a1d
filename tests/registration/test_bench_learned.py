"""scripts/bench_learned.py: a user's own checkpoint and clouds reach every chain."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
import bench_learned


def test_weights_go_to_the_learned_steps_only() -> None:
    w = bench_learned.parse_weights(["deepgmr=mine.pt"])
    steps = bench_learned.chain_configs("deepgmr + icp", w)
    assert steps[0] == {"type": "deepgmr", "weights": "mine.pt"}
    assert "weights" not in steps[1]
    assert "weights" not in bench_learned.chain_configs("rpmnet", w)[0]
    for bad in ("deepgmr", "icp=x.pt", "rpmnet="):
        with pytest.raises(SystemExit, match="deepgmr=PATH or rpmnet=PATH"):
            bench_learned.parse_weights([bad])


def test_a_small_run_on_a_cloud_of_ones_own(tmp_path: Path) -> None:
    """Pairs cut from a cloud file, a checkpoint given by path: the JSON says which, and the
    summary has a row per method."""
    import numpy as np

    from fusion.io import write_cloud
    from fusion.registration.learned.common import default_weights
    from fusion.types import Cloud

    rng = np.random.default_rng(0)
    box = rng.uniform(-1, 1, (20_000, 3))
    box[np.arange(20_000), rng.integers(0, 3, 20_000)] = rng.choice([-1.0, 1.0], 20_000)
    box[:, 0] *= 2.0
    cloud = tmp_path / "box.ply"
    write_cloud(cloud, Cloud(xyz=box))
    out = tmp_path / "bench.json"
    weights = str(default_weights("deepgmr"))
    rc = bench_learned.main(
        [
            "--pairs", "2", "--repeats", "1", "--out", str(out),
            "--methods", "deepgmr", "deepgmr (closed form)",
            "--clouds", str(cloud), "--region-points", "5000",
            "--weights", f"deepgmr={weights}",
        ]
    )  # fmt: skip
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["clouds"] == [str(cloud)] and d["weights"] == {"deepgmr": weights}
    assert [r["method"] for r in d["summary"]] == ["deepgmr", "deepgmr (closed form)"]
    assert len(d["per_pair"]["deepgmr"]) == 2
