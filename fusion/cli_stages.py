"""The stage commands: which stage each fronts, its file arguments' bindings, and the few
steps that turn command-line conventions (an output file's extension, `--coarse none`) into
config data. Their options are generated (see :mod:`fusion.cli_options`)."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fusion.atomic import read_json_object, write_json_atomic
from fusion.cli_options import StageCommand, place_beside
from fusion.config import load_yaml
from fusion.errors import ConfigError
from fusion.pipeline import StageResult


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


def _place_align(result: StageResult, tmp: Path, args: argparse.Namespace) -> dict[str, Path]:
    """Place the aligned cloud at OUTPUT and its side outputs beside it; the yaw report then
    names the cloud by its placed name (the stage wrote it as its own `aligned.las`)."""
    placed = place_beside("lidar", "output")(result, tmp, args)
    if "lidar" in placed:
        report = read_json_object(placed["yaw"])
        report["output"] = placed["lidar"].name
        write_json_atomic(placed["yaw"], report)
    return placed


_EXECUTOR = ("executor:max_memory", "executor:workers", "executor:max_in_flight")
_FILES = {"cameras": "cameras", "registration": "registration"}
COMMANDS: dict[str, StageCommand] = {
    "register": StageCommand(
        "register",
        {"photo_cloud": "source", "lidar": "target", "cameras": "cameras"},
        prepare=_prepare_register,
    ),
    "align-axes": StageCommand(
        "align_axes",
        {"lidar": "input"},
        place=_place_align,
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
in :data:`ARGUMENTS`."""


OUT_DIR = ("--out", "output folder", True)
CAMERAS = [("--cameras", "cameras.json or a synthetic truth.json")]
CAMERAS += [("--registration", "registration.json (or truth.json): SfM → LiDAR frame")]
ARGUMENTS: dict[str, Sequence[tuple[Any, ...]]] = {
    "frames": [("video", "the video (anything OpenCV decodes)"), OUT_DIR],
    "sfm": [("images", "folder of photos or video frames"), OUT_DIR],
    "metrics": (
        [("cloud", "the cloud to evaluate")]
        + [(f"--{k}", f"the {k} input") for k in ("reference", "truth", "registration")]
        + [("--alignment", "the yaw.json of the LiDAR's axis alignment")]
        + [("--cameras", "the registration source's cameras.json (fusion's own SfM frame)")]
        + [("--out", "write every figure to this JSON file")]
    ),
    "report": (
        [("run_dir", "a run directory (holding manifest.json)")]
        + [("--cloud", "cloud to show (default: the run's report stage's, else its best)")]
        + [("--reference", "colour --cloud by its distance to this cloud")]
        + [("--out", "output folder (default: the run's report stage folder)")]
    ),
    "register": (
        [("source", "the photo cloud"), ("target", "the LiDAR cloud"), OUT_DIR]
        + [("--config", "YAML with options of `fusion stages register`")]
        + [("--coarse", "a coarse registrator type or 'none'")]
        + [("--fine", "comma-separated fine chain, e.g. icp_point_to_point,gicp")]
        + [("--init", "text file with a 4x4 initial T_target_source")]
        + [
            (
                "--cameras",
                "the photos' cameras.json (photo frame): gravity from them; they are "
                "written in the LiDAR frame",
            )
        ]
    ),
    "dense": (
        [("sfm_dir", "the sfm stage's folder (its model, cameras.json)"), OUT_DIR]
        + [("--photos", "folder of the photos (default: the ones the model names)")]
    ),
    "align-axes": (
        [("input", "LAS/LAZ (streamed) or PLY/PCD/E57"), ("output", "output cloud (OUT)")]
        + [("--analyse-only", "only estimate the yaw (side outputs named after INPUT)")]
    ),
    "clip": (
        [("cloud", "cloud to clip"), ("--hull-of", "the reference cloud of the convex hull")]
        + [("--out", "output cloud (side outputs beside it)", True), *CAMERAS]
    ),
    "fuse": (
        [("lidar", "the LiDAR cloud"), ("photo", "the photo cloud")]
        + [("--out", "fused .las/.laz/.ply (side outputs beside it)", True), *CAMERAS]
        + [("--photos", "folder of the photos (default: from the cameras file)")]
    ),
}
"""Command → its file arguments (flag or name, help[, required]); its help is its stage's
summary and its options are generated from the stage's config model."""
ALIASES: dict[str, dict[str, list[str]]] = {
    "frames": {"spacing_frames": ["--spacing"], "focal_length_35mm": ["--focal-35mm"]}
}
ALIASES |= {"sfm": {"num_threads": ["--threads"]}, "metrics": {"tau_m": ["--tau"]}}
