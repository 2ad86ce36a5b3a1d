"""The commands' options are generated from the stages' config models: every option of every
stage command is a field of its stage's config (or of the run's / executor's), documented with
the model's default, and a command given no options builds exactly the default config."""

from __future__ import annotations

import argparse
import json
import typing
from pathlib import Path
from typing import Any

import pytest
from pydantic import BaseModel
from pydantic.fields import FieldInfo

from fusion.cli import build_parser, main
from fusion.cli_options import SECTIONS, Generated
from fusion.cli_stages import ARGUMENTS, COMMANDS
from fusion.pipeline import STAGES

# The file arguments of the commands that are not stage inputs (outputs and their options).
NOT_INPUTS = {"out", "output", "analyse_only", "config", "coarse", "fine", "init", "run_dir"}
COMMON = {"help", "quiet", "verbose", "debug", "set"}
MINIMAL = {
    "register": ["s.ply", "t.las", "--out", "o"],
    "align-axes": ["in.las", "out.las"],
    "clip": ["c.las", "--hull-of", "r.ply", "--out", "o.las"],
    "fuse": ["l.las", "p.ply", "--out", "o.las"],
    "dense": ["sfm", "--out", "o"],
}


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _field(model: type[BaseModel], key: str) -> FieldInfo:
    """The field at a dotted key path, through nested models and unions selected by `type`."""
    head, _, rest = key.partition(".")
    info = model.model_fields[head]
    if not rest:
        return info
    ann: Any = info.annotation
    candidates = [a for a in typing.get_args(ann) if isinstance(a, type)] or [ann]
    members = [c for c in candidates if issubclass(c, BaseModel)]
    owners = [m for m in members if rest.partition(".")[0] in m.model_fields]
    assert owners, f"{key}: no model of {ann} has {rest}"
    return _field(owners[0], rest)


def _default_shown(info: FieldInfo) -> str:
    if info.is_required():  # a field of a nested model that is itself optional
        return "required"
    value = info.get_default(call_default_factory=True)
    return "unset" if value is None else repr(value) if isinstance(value, str) else str(value)


@pytest.mark.parametrize("command", sorted(ARGUMENTS))
def test_every_option_is_its_stage_config_field_with_the_same_default(command: str) -> None:
    parser = _subparsers()[command]
    generated = parser.get_default("generated")
    assert isinstance(generated, Generated) and generated.fields, command
    stage = COMMANDS[command].stage if command in COMMANDS else command
    cls = STAGES.lookup(stage)
    models = {"stage": cls.Config, **SECTIONS}
    for action in parser._actions:
        if action.dest in generated.fields:
            section, key, info = generated.fields[action.dest]
            field = _field(models[section], key)
            assert action.default is argparse.SUPPRESS  # unset: the model's default applies
            assert action.help and f"default {_default_shown(field)}" in action.help.replace(
                "default: ", "default "
            ), (command, key, action.help)
            if not key.endswith(".type") or "." not in key:
                assert field is info or field == info, (command, key)
        elif command in COMMANDS:  # not generated: a stage input, an output, or the output flags
            known = {*COMMANDS[command].inputs.values(), *NOT_INPUTS, *COMMON}
            assert action.dest in known, (command, action.dest)
    if command in COMMANDS:
        for input_name, dest in COMMANDS[command].inputs.items():
            assert input_name in cls.inputs, (command, input_name)
            assert dest in vars(parser.parse_args(MINIMAL[command])) or dest in NOT_INPUTS


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_no_options_build_the_stage_default_config(command: str) -> None:
    args = build_parser().parse_args(["-q", command, *MINIMAL[command]])
    config, run, executor = COMMANDS[command].config(args)
    default = STAGES.lookup(COMMANDS[command].stage).Config()
    derived = {"output_format"}  # follows the output file's extension
    got = config.model_dump(exclude=derived)
    assert got == default.model_dump(exclude=derived), command
    assert run == SECTIONS["run"]() and executor == SECTIONS["executor"]()


def test_given_options_reach_the_config() -> None:
    argv = ["-q", "fuse", *MINIMAL["fuse"], "--voxel-size-m", "0.2", "--colour", "nearest"]
    argv += ["--photo-redundant-m", "0.05", "--photo-point-weight-attribute", "err"]
    argv += ["--workers", "0", "--set", "colour.k=7"]
    args = build_parser().parse_args(argv)
    config, _, executor = COMMANDS["fuse"].config(args)
    dumped = config.model_dump()
    assert dumped["voxel_size_m"] == 0.2 and dumped["photo_redundant_m"] == 0.05
    assert dumped["colour"]["method"] == "nearest" and dumped["colour"]["k"] == 7
    assert dumped["photo_point_weight"]["attribute"] == "err"
    assert executor.workers == 0
    args = build_parser().parse_args(["clip", "c.las", "--cameras", "cams.json", "--out", "o.las"])
    config, _, _ = COMMANDS["clip"].config(args)
    assert config.model_dump()["method"]["type"] == "camera_hull"


def test_the_dense_command_runs_its_stage(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.syspath_prepend(str(Path(__file__).parent / "dense"))
    from dense_scenes import make_sfm_folder

    sfm = make_sfm_folder(tmp_path / "scene")
    out = tmp_path / "dense"
    argv = ["-q", "dense", str(sfm), "--out", str(out), "--num-depths", "24"]
    argv += ["--refine-passes", "1", "--pyramid-levels", "1", "--workers", "1"]
    assert main(argv) == 0, capsys.readouterr().err
    summary = json.loads((out / "dense_summary.json").read_text())
    assert summary["path"] == "cpu" and summary["images"] == 4 and summary["points"] > 1000
    assert (out / "depth_maps").is_dir() and "points" in capsys.readouterr().out
    assert not list(tmp_path.glob(".dense.tmp-*"))
