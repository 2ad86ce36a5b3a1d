"""The stage commands: which stage each fronts, its file arguments' bindings, and the few
steps that turn command-line conventions (an output file's extension, `--coarse none`) into
config data. Their options are generated (see :mod:`fusion.cli_options`)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from fusion.cli_options import StageCommand, place_beside
from fusion.config import load_yaml
from fusion.errors import ConfigError


def _out_format(key: str, arg: str, formats: tuple[str, ...]) -> Callable[..., None]:
    """A `prepare` step: the stage's output format from the extension of the output path."""

    def prepare(data: dict[str, Any], args: argparse.Namespace) -> None:
        path = getattr(args, arg)
        suffix = Path(path).suffix.lower().lstrip(".") if path else ""
        if path and suffix not in formats:
            raise ConfigError(f"{path}: expected a .{' / .'.join(formats)} output file")
        if suffix:
            data[key] = suffix

    return prepare


def _prepare_clip(data: dict[str, Any], args: argparse.Namespace) -> None:
    if not args.hull_of and not args.cameras:
        raise ConfigError("clip needs --hull-of OTHER or --cameras cameras.json")
    if not args.hull_of:  # with cameras only, the clipper is one that needs no reference
        vars(args).setdefault("stage:method.type", "camera_hull")
    _out_format("output_format", "out", ("las", "laz", "ply"))(data, args)


def _prepare_register(data: dict[str, Any], args: argparse.Namespace) -> None:
    data.update(load_yaml(args.config) if args.config else {})
    if args.coarse is not None:
        data["coarse"] = None if args.coarse == "none" else {"type": args.coarse}
    if args.fine is not None:
        data["fine"] = [{"type": t} for t in args.fine.split(",") if t]
    if args.init is not None:
        data.setdefault("hints", {})["initial_transform"] = np.loadtxt(args.init).reshape(4, 4)


def _prepare_align(data: dict[str, Any], args: argparse.Namespace) -> None:
    if args.output is None and not args.analyse_only:
        raise ConfigError("give an OUTPUT file, or --analyse-only to only estimate the yaw")
    if args.analyse_only:
        data["write_cloud"] = False
        args.output = str(Path(args.input).with_suffix(".yaw"))  # names the side outputs
    else:
        _out_format("output_format", "output", ("las", "laz"))(data, args)


_EXECUTOR = ("executor:max_memory", "executor:workers", "executor:max_in_flight")
_FILES = {"cameras": "cameras", "registration": "registration"}
COMMANDS: dict[str, StageCommand] = {
    "register": StageCommand(
        "register", {"photo_cloud": "source", "lidar": "target"}, prepare=_prepare_register
    ),
    "align-axes": StageCommand(
        "align_axes",
        {"lidar": "input"},
        place=place_beside("lidar", "output"),
        out_dir="output",
        run_options=(*_EXECUTOR, "executor:type", "executor:address"),
        aliases={"voxel_size_m": ("--voxel-size",)},
        prepare=_prepare_align,
        skip=("write_cloud", "output_format"),
    ),
    "clip": StageCommand(
        "clip",
        {"cloud": "cloud", "reference": "hull_of", **_FILES},
        place=place_beside("clipped"),
        run_options=_EXECUTOR,
        aliases={"method.type": ("--type",), "method.margin_m": ("--margin",)},
        prepare=_prepare_clip,
        skip=("output_format",),
    ),
    "dense": StageCommand(
        "dense",
        {"sfm_model": "sfm_dir", "photos": "photos"},
        run_options=("executor:workers", "executor:max_in_flight"),
    ),
    "fuse": StageCommand(
        "fuse",
        {"lidar": "lidar", "photo": "photo", "photos": "photos", **_FILES},
        place=place_beside("fused"),
        run_options=_EXECUTOR,
        aliases={"voxel_size_m": ("--voxel-size",), "colour.method": ("--colour",)},
        prepare=_out_format("output_format", "out", ("las", "laz", "ply")),
        skip=("output_format",),
    ),
}
"""Command → the stage it fronts. A stage's command is one entry here and its file arguments
in :data:`fusion.cli._ARGS`."""
