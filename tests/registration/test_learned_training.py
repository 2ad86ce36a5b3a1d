"""Training for a few steps on tiny data: checkpoints, log, curve, resume; the config model."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from fusion.errors import ConfigError

pytest.importorskip("torch")

from fusion.registration.learned.train_config import load_train_config

REPO = Path(__file__).resolve().parents[2]
TINY = [
    "batch_size=2",
    "val_pairs=2",
    "val_every=2",
    "max_steps=4",
    "data.sample_points=[300, 400]",
    "hparams.width=8",
    "hparams.points=48",
]


@pytest.mark.slow
@pytest.mark.parametrize("model", ["deepgmr", "rpmnet"])
def test_a_few_steps_write_checkpoints_and_resume(model: str, tmp_path: Path) -> None:
    import torch

    from fusion.registration.learned.checkpoint import load_model
    from fusion.registration.learned.training import train

    extra = (  # deepgmr: with the objects' symmetries (the pool, the nearest-truth loss)
        ["hparams.components=4", "data.symmetry_points=500"]
        if model == "deepgmr"
        else ["hparams.iterations=2"]
    )
    cfg = load_train_config(None, model, [*TINY, *extra])
    summary = train(cfg, tmp_path)
    assert summary["steps"] == 4
    for name in ("last.pt", "best.pt", "log.csv", "curves.png", "train_config.yaml"):
        assert (tmp_path / name).is_file(), name
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert [int(r["step"]) for r in rows] == [2, 4]
    _, data = load_model(tmp_path / "best.pt", model)
    assert data["train_config"]["model"] == model and "optimizer" not in data
    last = torch.load(tmp_path / "last.pt", weights_only=True)
    assert last["step"] == 4 and "optimizer" in last
    more = cfg.model_copy(update={"max_steps": 6})
    assert train(more, tmp_path, resume=True)["steps"] == 6
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert [int(r["step"]) for r in rows] == [2, 4, 6]


def test_unknown_key_is_a_config_error(tmp_path: Path) -> None:
    path = tmp_path / "t.yaml"
    path.write_text("model: rpmnet\nbatch_sise: 4\n")
    with pytest.raises(ConfigError, match="batch_sise"):
        load_train_config(path, "rpmnet")
    path.write_text("model: rpmnet\n")
    with pytest.raises(ConfigError, match="trains 'rpmnet'"):
        load_train_config(path, "deepgmr")


def test_committed_training_configs_validate() -> None:
    for model in ("deepgmr", "rpmnet"):
        cfg = load_train_config(REPO / "configs" / f"train_{model}.yaml", model)
        assert cfg.threads == 2 and cfg.time_budget_s <= 900


@pytest.mark.slow
def test_script_trains_and_resumes(tmp_path: Path) -> None:
    sets = [a for s in [*TINY, "hparams.components=4"] for a in ("--set", s)]
    cmd = [
        sys.executable,
        str(REPO / "scripts" / "train_learned.py"),
        "--model",
        "deepgmr",
        "--config",
        str(REPO / "configs" / "train_deepgmr.yaml"),
        "--out",
        str(tmp_path),
        "-q",
        *sets,
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert '"steps": 4' in proc.stdout
    proc = subprocess.run(
        [*cmd, "--resume", "--set", "max_steps=6"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert '"steps": 6' in proc.stdout


def _scan(tmp_path: Path, suffix: str) -> Path:
    """A small "scan" of the user's: a synthetic scene's surface sample written as a file."""
    import numpy as np

    from fusion.io import write_cloud
    from fusion.registration.learned.data import PairSpec, random_mesh, sample_surface
    from fusion.types import Cloud

    rng = np.random.default_rng(5)
    mesh = random_mesh(rng, PairSpec(scene_probability=1.0))
    return write_cloud(tmp_path / f"scan{suffix}", Cloud(xyz=sample_surface(mesh, 30_000, rng)))


@pytest.mark.parametrize("suffix", [".ply", ".laz"])
def test_pairs_cut_from_own_clouds_hold_their_truth(tmp_path: Path, suffix: str) -> None:
    import numpy as np
    from scipy.spatial import cKDTree

    from fusion.registration.learned.data import PairSpec, held_out_pairs

    path = _scan(tmp_path, suffix)
    before = path.read_bytes()
    spec = PairSpec(clouds=[str(path)], region_points=6000, max_noise=0.0)
    pairs = held_out_pairs(4, spec, 3)
    for p in pairs:
        spacing = np.median(cKDTree(p.target).query(p.target, k=2)[0][:, 1])
        d, _ = cKDTree(p.target).query(p.T_target_source.apply(p.source))
        assert np.median(d) < 2 * spacing  # the truth puts the source on the target
        assert not np.allclose(p.T_target_source.R, np.eye(3))
    # two regions of one cloud differ; the file is only read
    assert not np.allclose(pairs[0].target.mean(0), pairs[1].target.mean(0))
    assert path.read_bytes() == before


def test_missing_own_cloud_is_a_config_error_naming_it(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="data.clouds") as exc:
        load_train_config(None, "rpmnet", [f"data.clouds=[{tmp_path / 'nope.laz'}]"])
    assert "nope.laz" in str(exc.value)


def test_unreadable_own_cloud_is_an_input_error_naming_it(tmp_path: Path) -> None:
    from fusion.errors import InputError
    from fusion.registration.learned.data import PairSpec, held_out_pairs

    bad = tmp_path / "broken.ply"
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n")
    with pytest.raises(InputError, match="broken.ply"):
        held_out_pairs(1, PairSpec(clouds=[str(bad)], cloud_probability=1.0), 0)


@pytest.mark.slow
def test_fine_tuning_on_own_clouds_starts_from_the_weights(tmp_path: Path) -> None:
    import torch

    from fusion.registration.learned.checkpoint import load_model, save_checkpoint
    from fusion.registration.learned.hparams import RpmNetHParams
    from fusion.registration.learned.models import build_model
    from fusion.registration.learned.training import train

    scan = _scan(tmp_path, ".ply")
    hp = RpmNetHParams(neighbours=6, width=12, points=48, iterations=2)
    torch.manual_seed(1)
    save_checkpoint(tmp_path / "init.pt", build_model(hp), hp, train_config={}, step=7, metrics={})
    overrides = [
        *TINY,
        "max_steps=2",
        "learning_rate=1e-9",  # the weights barely move: the start must be init.pt's
        f"init_weights={tmp_path / 'init.pt'}",
        f"data.clouds=[{scan}]",
        "data.region_points=2000",
        "hparams.points=64",  # does not shape the network: the config's goes
        "hparams.iterations=3",
    ]
    cfg = load_train_config(None, "rpmnet", overrides)
    train(cfg, tmp_path / "run")
    tuned, data = load_model(tmp_path / "run" / "last.pt", "rpmnet")
    init, _ = load_model(tmp_path / "init.pt", "rpmnet")
    # the checkpoint's shape, not the config's; the config's point and iteration counts
    assert data["hparams"]["neighbours"] == 6 and data["hparams"]["width"] == 12
    assert data["hparams"]["points"] == 64 and data["hparams"]["iterations"] == 3
    for a, b in zip(tuned.state_dict().values(), init.state_dict().values(), strict=True):
        assert torch.allclose(a, b, atol=1e-6)


def test_symmetric_objects_carry_their_equivalent_truths() -> None:
    """Each twin truth puts the source on the target as well as the plain one; the batch
    pads the truths of pairs with fewer twins with their plain truth."""
    import numpy as np
    from scipy.spatial import cKDTree

    from fusion.registration.learned.data import PairSpec, held_out_pairs, network_batch

    spec = PairSpec(
        max_noise=0.0, floor_probability=0.0, scene_probability=0.0, symmetry_points=2000
    )
    pairs = held_out_pairs(12, spec, 8)
    twins = [p for p in pairs if len(p.symmetries) > 1]
    assert twins and len(twins) < len(pairs)  # boxes and benches have, statues not
    for p in twins:
        tree = cKDTree(p.target)
        spacing = np.median(tree.query(p.target, k=2)[0][:, 1])
        for T in p.truths()[1:]:
            assert (T.inverse() @ p.T_target_source).rotation_angle_deg() > 80.0
            assert np.median(tree.query(T.apply(p.source))[0]) < 2 * spacing
    *_, s, R, t = network_batch(pairs, 64, np.random.default_rng(0))
    k = max(len(p.symmetries) for p in pairs)
    assert s.shape == (12, k) and R.shape == (12, k, 3, 3) and t.shape == (12, k, 3)
    plain = next(i for i, p in enumerate(pairs) if len(p.symmetries) == 1)
    assert np.allclose(R[plain], R[plain][0]) and np.allclose(t[plain], t[plain][0])
    none = held_out_pairs(12, spec.model_copy(update={"symmetry_points": 0}), 8)
    assert all(len(p.symmetries) == 1 for p in none)
    assert np.array_equal(none[3].source, pairs[3].source)  # the same stream either way


def test_the_object_pool_depends_on_the_step_alone() -> None:
    """A resumed run (an empty pool) sees the objects a straight run saw at that step."""
    import numpy as np

    from fusion.registration.learned.data import ObjectPool, PairSpec

    spec = PairSpec(symmetry_points=500)
    straight = ObjectPool(spec, seed=1, slots=4, steps_per_object=3)
    for step in range(7):
        seen = [straight.draw(np.random.default_rng([1, step]), step) for _ in range(3)]
    resumed = ObjectPool(spec, seed=1, slots=4, steps_per_object=3)
    again = [resumed.draw(np.random.default_rng([1, 6]), 6) for _ in range(3)]
    for (m1, s1), (m2, s2) in zip(seen, again, strict=True):
        assert np.array_equal(m1[0], m2[0]) and len(s1) == len(s2)
    # objects are renewed: step 0's and step 6's slot-0 objects differ
    first = ObjectPool(spec, seed=1, slots=1, steps_per_object=3)
    a = first.draw(np.random.default_rng(0), 0)[0][0]
    assert first.draw(np.random.default_rng(0), 2)[0][0] is a
    assert not np.array_equal(first.draw(np.random.default_rng(0), 6)[0][0], a)


def test_the_loss_is_taken_against_the_nearest_truth() -> None:
    """A network output equal to a twin truth costs what it costs against that twin alone."""
    import torch

    from fusion.registration.learned.models import nearest_truth_loss

    s = torch.ones(2, 3)
    R = torch.eye(3).expand(2, 3, 3, 3).clone()
    t = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [2, 0, 0]], [[5.0, 0, 0], [0, 0, 0], [0, 0, 0]]])
    estimate = torch.tensor([[1.0, 0, 0], [0, 0, 0]])

    def against(T: tuple[torch.Tensor, torch.Tensor, torch.Tensor]) -> torch.Tensor:
        return (T[2] - estimate).norm(dim=-1)

    assert torch.equal(nearest_truth_loss(against, (s, R, t)), torch.tensor([0.0, 0.0]))
    one = nearest_truth_loss(against, (s[:, 0], R[:, 0], t[:, 0]))
    assert torch.equal(one, torch.tensor([1.0, 5.0]))
