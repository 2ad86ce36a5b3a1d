"""`fusion register` and the `register` stage on small files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from golden import T_TRUE, errors, make_pair

from fusion.cli import main
from fusion.io import write_cloud
from fusion.pipeline import execute, plan_run
from fusion.types import Cloud, Sim3


def _files(tmp_path: Path) -> tuple[Path, Path]:
    pair = make_pair(0.002, seed=6, n_target=30000, n_source=8000)
    src, tgt = tmp_path / "photo.ply", tmp_path / "lidar.ply"
    rgb = np.full((len(pair.source), 3), 200, np.uint8)
    write_cloud(src, Cloud(xyz=pair.source, rgb=rgb))
    write_cloud(tgt, Cloud(xyz=pair.target))
    return src, tgt


def test_cli_register_writes_outputs(tmp_path: Path) -> None:
    src, tgt = _files(tmp_path)
    out = tmp_path / "out"
    assert main(["-q", "register", str(src), str(tgt), "--out", str(out)]) == 0
    report = json.loads((out / "registration.json").read_text())
    T = Sim3.from_dict(report["T_target_source"])
    dR, ds, dt = errors(T, T_TRUE)
    assert dR < 0.3 and ds < 0.003 and dt < 0.01
    assert len(report["T_target_source"]["matrix"]) == 4
    assert {"fitness", "inlier_rmse", "steps"} <= set(report)
    assert all("time_s" in s for s in report["steps"])
    assert (out / "registered.ply").stat().st_size > 0
    assert (out / "residuals.png").read_bytes()[:4] == b"\x89PNG"


def test_cli_register_refuses_with_exit_code_4(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    plane = np.column_stack([rng.uniform(-1, 1, 3000), rng.uniform(-1, 1, 3000), np.zeros(3000)])
    v = rng.normal(size=(6000, 3))
    sphere = 3 * v / np.linalg.norm(v, axis=1, keepdims=True)
    write_cloud(tmp_path / "a.ply", Cloud(xyz=plane))
    write_cloud(tmp_path / "b.ply", Cloud(xyz=sphere))
    code = main(
        [
            "-q",
            "register",
            str(tmp_path / "a.ply"),
            str(tmp_path / "b.ply"),
            "--set",
            "attempts=1",
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert code == 4
    err = capsys.readouterr().err
    assert "fitness" in err and "RMSE" in err
    assert not (tmp_path / "o" / "registration.json").exists()


def test_register_stage_records_the_transform(tmp_path: Path) -> None:
    src, tgt = _files(tmp_path)
    plan = plan_run(
        {
            "stages": {
                "register": {
                    "inputs": {"photo_cloud": str(src), "lidar": str(tgt)},
                    "fine": [{"type": "icp_point_to_point"}, {"type": "small_gicp"}],
                }
            }
        }
    )
    result = execute(plan, tmp_path / "run", progress=False)
    manifest = json.loads((result.run_dir / "manifest.json").read_text())
    T = Sim3.from_dict(manifest["transforms"]["register.T_lidar_photo"])
    dR, ds, dt = errors(T, T_TRUE)
    assert dR < 0.3 and ds < 0.003 and dt < 0.01
