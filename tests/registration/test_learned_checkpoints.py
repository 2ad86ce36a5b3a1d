"""Checkpoint I/O: round trip, corrupt files, other models, other hyper-parameters."""

from __future__ import annotations

from pathlib import Path

import pytest

from fusion.errors import InputError

torch = pytest.importorskip("torch")

from fusion.registration.learned.checkpoint import load_model, save_checkpoint  # noqa: E402
from fusion.registration.learned.hparams import DeepGmrHParams, RpmNetHParams  # noqa: E402
from fusion.registration.learned.models import build_model  # noqa: E402

SMALL = DeepGmrHParams(components=4, neighbours=4, width=8, points=32)


def _save(path: Path, hp, model=None) -> Path:  # type: ignore[no-untyped-def]
    return save_checkpoint(
        path, model or build_model(hp), hp, train_config={"x": 1}, step=3, metrics={"val_loss": 0.5}
    )


def test_round_trip(tmp_path: Path) -> None:
    model = build_model(SMALL)
    path = _save(tmp_path / "m.pt", SMALL, model)
    loaded, data = load_model(path, "deepgmr")
    assert data["step"] == 3 and data["train_config"] == {"x": 1}
    for a, b in zip(model.state_dict().values(), loaded.state_dict().values()):
        assert torch.equal(a, b)


def test_corrupt_file_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.pt"
    path.write_bytes(b"\x00not a checkpoint" * 10)
    with pytest.raises(InputError, match=r"broken\.pt: not a readable checkpoint") as e:
        load_model(path, "deepgmr")
    assert "deepgmr checkpoint" in str(e.value)


def test_truncated_file(tmp_path: Path) -> None:
    path = _save(tmp_path / "cut.pt", SMALL)
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(InputError, match="cut.pt: not a readable checkpoint"):
        load_model(path, "deepgmr")


def test_other_model_is_refused(tmp_path: Path) -> None:
    path = _save(tmp_path / "gmr.pt", SMALL)
    with pytest.raises(InputError, match=r"gmr\.pt: model: checkpoint of model 'deepgmr'.*rpmnet"):
        load_model(path, "rpmnet")


def test_weights_of_other_hyper_parameters_are_refused(tmp_path: Path) -> None:
    other = SMALL.model_copy(update={"width": 16})
    path = _save(tmp_path / "wide.pt", SMALL, build_model(other))  # hparams say width 8
    with pytest.raises(InputError, match=r"wide\.pt: state_dict: weights do not match"):
        load_model(path, "deepgmr")


def test_unknown_hyper_parameter_is_refused(tmp_path: Path) -> None:
    path = _save(tmp_path / "h.pt", RpmNetHParams(width=8, points=32))
    data = torch.load(path, weights_only=True)
    data["hparams"]["depth"] = 3
    torch.save(data, path)
    with pytest.raises(InputError, match=r"hparams: invalid hyper-parameters \(depth"):
        load_model(path, "rpmnet")


class _Payload:  # anything that is not a tensor / primitive: refused by weights_only loading
    pass


def test_pickled_objects_are_not_loaded(tmp_path: Path) -> None:
    path = tmp_path / "evil.pt"
    torch.save({"format": "fusion.learned/1", "model": "deepgmr", "x": _Payload()}, path)
    with pytest.raises(InputError, match="evil.pt: not a readable checkpoint"):
        load_model(path, "deepgmr")


def test_registrator_reports_a_bad_weights_file(tmp_path: Path) -> None:
    from fusion.registration import build_registrator

    path = tmp_path / "junk.pt"
    path.write_text("junk")
    with pytest.raises(InputError, match="junk.pt"):
        build_registrator({"type": "rpmnet", "weights": str(path)})
