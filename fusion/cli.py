"""The ``fusion`` command: the only place that parses argv, prints, and maps errors to exit codes.

Exit codes: 0 ok, 1 other fusion error, 2 config / usage error, 3 bad input file,
4 registration failed, 5 stage failed, 6 missing optional dependency, 7 resource limit,
130 interrupted. Tracebacks are shown only with ``--debug``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from fusion.errors import EXIT_CODES, ConfigError, FusionError

log = logging.getLogger("fusion")
Handler = Callable[[argparse.Namespace], int]


def _out(text: str) -> None:
    sys.stdout.write(text if text.endswith("\n") else text + "\n")


def _err(text: str) -> None:
    sys.stderr.write(text if text.endswith("\n") else text + "\n")


# --------------------------------------------------------------------------- commands


def _cmd_run(args: argparse.Namespace) -> int:
    from fusion.pipeline import execute, load_plan

    plan = load_plan(args.config, args.set or [])
    run_dir = Path(args.out) if args.out else Path("runs") / plan.config.name
    result = execute(plan, run_dir, force=args.force, progress=not args.quiet)
    for rec in result.records:
        log.info(
            "%-14s %-10s %-7s %8.2f s %8.0f MiB",
            rec.name,
            rec.type,
            rec.status,
            rec.wall_s,
            rec.peak_rss_mb,
        )
    _out(f"run complete: {result.run_dir}")
    _out(f"  manifest: {result.run_dir / 'manifest.json'}")
    for rec in result.records:
        for name, rel in rec.artefacts.items():
            _out(f"  {rec.name}.{name}: {result.run_dir / rec.name / rel}")
    return 0


def _cmd_config_show(args: argparse.Namespace) -> int:
    from fusion.pipeline import load_plan, resolved_yaml

    plan = load_plan(args.config, args.set or [])
    if args.docs:
        from fusion.config import model_help

        for stage in plan.stages:
            _out(f"# stage {stage.name} (type {stage.cls.type_name}):")
            for line in model_help(stage.cls.Config, indent="#   "):
                _out(line)
    _out(resolved_yaml(plan))
    return 0


def _cmd_config_validate(args: argparse.Namespace) -> int:
    from fusion.pipeline import load_plan

    plan = load_plan(args.config, args.set or [])
    names = ", ".join(f"{s.name} ({s.cls.type_name})" for s in plan.stages) or "no stages"
    _out(f"{args.config}: valid; stages: {names}")
    for stage in plan.stages:
        for input_name, binding in stage.bindings.items():
            _out(f"  {stage.name}.inputs.{input_name} <- {binding.describe()}")
    return 0


def _cmd_stages(args: argparse.Namespace) -> int:
    from fusion.config import model_help
    from fusion.pipeline import load_stage_types

    registry = load_stage_types()
    names = [args.type] if args.type else sorted(registry)
    for name in names:
        if name not in registry:
            from fusion.config import suggest

            raise ConfigError(f"unknown stage type '{name}'{suggest(name, list(registry))}")
        cls = registry[name]
        _out(f"{name}: {cls.summary}")
        ins = ", ".join(f"{k}{'' if req else '?'}" for k, req in cls.inputs.items()) or "-"
        _out(f"  inputs: {ins}    outputs: {', '.join(cls.outputs) or '-'}")
        if args.type:
            _out("  options:")
            for line in model_help(cls.Config, indent="    "):
                _out(line)
    return 0


def _cmd_synth(args: argparse.Namespace) -> int:
    from fusion.config import load_yaml, validation_to_config_error
    from fusion.synth import SceneSpec, generate_scene

    data = load_yaml(args.scene) if args.scene else {}
    if args.seed is not None:
        data["seed"] = args.seed
    from pydantic import ValidationError

    try:
        spec = SceneSpec.model_validate(data)
    except ValidationError as exc:
        raise validation_to_config_error(exc, SceneSpec, file=args.scene) from None
    outputs = generate_scene(spec, Path(args.out), progress=not args.quiet)
    _out(f"scene written to {args.out}")
    for name, value in vars(outputs).items():
        if isinstance(value, Path):
            _out(f"  {name}: {value}")
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from fusion.io import cloud_format, read_cloud

    path = Path(args.file)
    fmt = cloud_format(path)
    info: dict[str, object] = {"file": str(path), "format": fmt}
    if fmt in ("las", "laz"):
        from fusion.io.las import las_info

        h = las_info(path)
        info.update(
            points=h.point_count,
            point_format=h.point_format,
            version=h.version,
            scale=h.scale.tolist(),
            offset=h.offset.tolist(),
            mins=h.mins.tolist(),
            maxs=h.maxs.tolist(),
            compressed=h.compressed,
            extra_dims=list(h.extra_dims),
            crs=(h.crs_wkt[:80] + "...") if h.crs_wkt and len(h.crs_wkt) > 80 else h.crs_wkt,
        )
    else:
        cloud = read_cloud(path)
        info.update(
            points=len(cloud),
            mins=cloud.xyz.min(axis=0).tolist() if len(cloud) else None,
            maxs=cloud.xyz.max(axis=0).tolist() if len(cloud) else None,
            colours=cloud.rgb is not None,
            normals=cloud.normals is not None,
            attributes=sorted(cloud.attributes),
        )
    _out(json.dumps(info, indent=2))
    return 0


def _cmd_convert(args: argparse.Namespace) -> int:
    from fusion.io import cloud_format, read_cloud, write_cloud

    src, dst = Path(args.input), Path(args.output)
    if src.resolve() == dst.resolve():
        raise ConfigError("input and output are the same file; inputs are never modified")
    if cloud_format(src) in ("las", "laz") and dst.suffix.lower() in (".las", ".laz"):
        from fusion.io.las import iter_las_chunks, writer_for_cloud
        from fusion.progress import track

        chunks = iter_las_chunks(src, args.chunk_points)
        first = next(chunks, None)
        if first is None:
            raise FusionError(f"{src}: has no points to convert")
        with writer_for_cloud(dst, first) as w:
            w.write(first)
            for chunk in track(chunks, desc="convert", unit="chunk"):
                w.write(chunk)
    else:
        write_cloud(dst, read_cloud(src))
    _out(f"wrote {dst}")
    return 0


def _cmd_align_axes(args: argparse.Namespace) -> int:
    from fusion.align import YawParams, align_axes
    from fusion.config import ExecutorConfig
    from fusion.parallel import make_executor

    src = Path(args.input)
    if args.output is None and not args.analyse_only:
        raise ConfigError("give an OUTPUT file, or --analyse-only to only estimate the yaw")
    dst = None if args.analyse_only else Path(args.output)
    side = src.parent if args.output is None else Path(args.output).parent
    executor_cfg = ExecutorConfig(
        type=args.executor,
        workers=args.workers,
        max_in_flight=args.max_in_flight,
        address=args.address,
    )
    if args.cell_voxels < 1 or args.cell_voxels & (args.cell_voxels - 1):
        raise ConfigError(f"--cell-voxels must be a power of two, got {args.cell_voxels}")
    params = YawParams(
        voxel_size_m=args.voxel_size, cell_voxels=args.cell_voxels, sample_step=args.sample_step
    )
    with make_executor(executor_cfg) as executor:
        out = align_axes(
            src,
            dst,
            side,
            executor,
            params=params,
            chunk_points=args.chunk_points,
            min_confidence=args.min_confidence,
            min_wall_cells=args.min_wall_cells,
            pivot=tuple(args.pivot) if args.pivot else None,
        )
    est = out.estimate
    t = est.timings_s
    _out(
        f"yaw of the walls: {est.yaw_deg:.4f}° (folded to [0°, 90°)); rotated by "
        f"{est.rotation_deg:+.4f}° about z through {out.pivot.round(3).tolist()}"
    )
    _out(
        f"confidence {est.peak.confidence:.2f} ({est.peak.share:.0%} of wall weight within ±1°)"
        f"; {est.points:,} points in {est.chunks} chunks; analysis {t['analysis_wall']:.2f} s "
        f"({est.points / t['analysis_wall'] / 1e6:.1f} M points/s)"
    )
    if out.cloud is not None:
        _out(f"wrote {out.cloud} in {out.report['timings_s']['write_wall']:.2f} s")
    _out(f"wrote {out.yaw_json} and {out.histogram_png}")
    return 0


# --------------------------------------------------------------------------- parser


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    pass


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command and its documented options."""
    from fusion import __version__

    def output_options(defaults: bool) -> argparse.ArgumentParser:
        # Sub-commands must not reset what was given before the sub-command name
        # (`fusion -q run ...`), so there the options have no default.
        kw: dict[str, Any] = {} if defaults else {"default": argparse.SUPPRESS}
        p = argparse.ArgumentParser(add_help=False)
        g = p.add_argument_group("output")
        g.add_argument(
            "-q", "--quiet", action="store_true", help="no progress bars, warnings only", **kw
        )
        g.add_argument("-v", "--verbose", action="store_true", help="log debug messages", **kw)
        g.add_argument("--debug", action="store_true", help="show tracebacks on errors", **kw)
        return p

    top_options = output_options(True)
    common = output_options(False)

    parser = argparse.ArgumentParser(
        prog="fusion",
        description="Fuse a LiDAR scan and photogrammetry into one metric, coloured point cloud, "
        "with accuracy figures.",
        epilog="Exit codes: " + ", ".join(f"{v} {k}" for k, v in EXIT_CODES.items()),
        formatter_class=_Formatter,
        parents=[top_options],
    )
    parser.add_argument("--version", action="version", version=f"fusion {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def add(name: str, handler: Handler, help_text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(
            name,
            help=help_text,
            description=help_text,
            parents=[common],
            formatter_class=_Formatter,
        )
        p.set_defaults(handler=handler)
        return p

    def add_set(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--set",
            action="append",
            metavar="KEY=VALUE",
            help="override a config field, e.g. stages.scene.scene.seed=3 "
            "(the 'stages.' prefix may be left out); repeatable",
        )

    p = add("run", _cmd_run, "Run the stages of a YAML config into a run directory.")
    p.add_argument("config", help="the run's YAML config (see configs/demo.yaml)")
    add_set(p)
    p.add_argument("--out", help="run directory (default: runs/<name>)")
    p.add_argument("--force", action="store_true", help="recompute every stage, even if cached")

    pc = add("config", lambda a: 0, "Show or validate a config without running it.")
    csub = pc.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    for name, handler, text in (
        ("show", _cmd_config_show, "Print the resolved config with every default filled in."),
        ("validate", _cmd_config_validate, "Check a config (keys, types, inputs) and exit."),
    ):
        cp = csub.add_parser(
            name, help=text, description=text, parents=[common], formatter_class=_Formatter
        )
        cp.set_defaults(handler=handler)
        cp.add_argument("config", help="the YAML config")
        add_set(cp)
        if name == "show":
            cp.add_argument("--docs", action="store_true", help="also print each option's help")

    p = add("stages", _cmd_stages, "List the stage types, or one type's options with their help.")
    p.add_argument("type", nargs="?", help="a stage type to describe in full")

    p = add(
        "synth",
        _cmd_synth,
        "Generate a synthetic scene with known truth (LiDAR LAS/LAZ, "
        "rendered photos, photogrammetry-style cloud, truth.json).",
    )
    p.add_argument("scene", nargs="?", help="scene spec YAML (default: the built-in demo scene)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, help="override the scene's seed")

    p = add(
        "align-axes",
        _cmd_align_axes,
        "Rotate a LAS/LAZ building scan onto the building's "
        "axes: chunked analysis of the wall-normal yaw histogram, then a streamed write. "
        "Writes yaw.json and yaw_histogram.png beside the output.",
    )
    p.add_argument(
        "input",
        help="input LAS/LAZ, streamed (or a smaller PLY/PCD/E57 read whole); never modified",
    )
    p.add_argument("output", nargs="?", help="output cloud (omit with --analyse-only)")
    p.add_argument("--chunk-points", type=int, default=1_000_000, help="points per chunk")
    p.add_argument("--workers", type=int, default=2, help="worker processes (local executor)")
    p.add_argument("--max-in-flight", type=int, default=4, help="most chunks queued or running")
    p.add_argument(
        "--executor",
        choices=["local", "dask"],
        default="local",
        help="local processes, or a Dask cluster",
    )
    p.add_argument("--address", help="Dask scheduler address (default: start a LocalCluster)")
    p.add_argument(
        "--min-confidence", type=float, default=0.3, help="refuse to rotate below this confidence"
    )
    p.add_argument("--voxel-size", type=float, default=0.02, help="density voxel edge, m")
    p.add_argument(
        "--cell-voxels",
        type=int,
        default=32,
        help="plane cell edge in voxels (a power of two; smaller for sparse clouds)",
    )
    p.add_argument(
        "--min-wall-cells",
        type=int,
        default=20,
        help="refuse to rotate with fewer planar wall cells than this",
    )
    p.add_argument(
        "--sample-step",
        type=int,
        default=1,
        help="analyse every n-th point only (approximate, faster)",
    )
    p.add_argument(
        "--pivot",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="rotation pivot (default: the header's bounding-box centre)",
    )
    p.add_argument(
        "--analyse-only", action="store_true", help="only estimate the yaw; write no cloud"
    )

    p = add(
        "info", _cmd_info, "Describe a point-cloud file (LAS headers are read without the points)."
    )
    p.add_argument("file", help="LAS/LAZ/PLY/PCD/E57 file or COLMAP model folder")

    p = add(
        "convert", _cmd_convert, "Convert a point cloud between formats (LAS→LAS/LAZ in chunks)."
    )
    p.add_argument("input", help="input point-cloud file")
    p.add_argument("output", help="output file; the extension picks the format")
    p.add_argument(
        "--chunk-points", type=int, default=2_000_000, help="points per chunk for LAS/LAZ streaming"
    )
    return parser


def _configure_logging(args: argparse.Namespace) -> None:
    from fusion.progress import set_progress

    level = logging.WARNING if args.quiet else logging.INFO
    if args.verbose or args.debug:
        level = logging.DEBUG
    logging.basicConfig(
        level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr, force=True
    )
    for noisy in ("matplotlib", "PIL", "numba", "distributed", "asyncio"):
        logging.getLogger(noisy).setLevel(max(level, logging.WARNING))
    set_progress(not args.quiet)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fusion`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    _configure_logging(args)
    if not args.debug:  # a Rust panic inside lazrs is reported as an InputError, not a backtrace
        os.environ.setdefault("RUST_BACKTRACE", "0")
    try:
        return int(args.handler(args))
    except FusionError as exc:
        if args.debug:
            traceback.print_exc()
        _err(f"fusion: error: {exc}")
        return exc.exit_code
    except KeyboardInterrupt:
        _err("fusion: interrupted")
        return EXIT_CODES["interrupted"]
    except Exception as exc:
        if args.debug:
            traceback.print_exc()
        _err(
            f"fusion: internal error: {type(exc).__name__}: {exc} (run with --debug for the "
            "traceback, and please report it)"
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
