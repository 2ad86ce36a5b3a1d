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
    from fusion.report import report_failed_run

    overrides = list(args.set or [])
    if args.max_memory is not None:
        overrides.append(f"executor.max_memory={args.max_memory}")
    plan = load_plan(args.config, overrides)
    run_dir = Path(args.out) if args.out else Path("runs") / plan.config.name
    result = execute(
        plan, run_dir, force=args.force, progress=not args.quiet, on_failure=report_failed_run
    )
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
    from fusion.registration.base import registry as registrators
    from fusion.registration.config import RegistrationConfig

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
            if issubclass(cls.Config, RegistrationConfig):
                _out("  registrator types (each `coarse:` / `fine:` entry is one, by `type`):")
                for entry in sorted(registrators().values(), key=lambda e: e.name):
                    _out(f"    {entry.name}: {entry.summary}")
                    for line in model_help(entry.config, indent="      "):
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


def _options_from_args(model: type, args: argparse.Namespace, flags: dict[str, str]) -> object:
    """Build an options model from explicit flags and ``--set key=value`` (YAML values)."""
    import yaml
    from pydantic import ValidationError

    from fusion.config import validation_to_config_error

    data: dict[str, object] = {}
    for assignment in args.set or []:
        key, sep, raw = assignment.partition("=")
        if not sep:
            raise ConfigError(f"--set expects key=value, got {assignment!r}")
        data[key.strip()] = yaml.safe_load(raw) if raw.strip() else None
    for dest, key in flags.items():
        value = getattr(args, dest, None)
        if value is not None:
            data[key] = value
    try:
        return model.model_validate(data)  # type: ignore[attr-defined]
    except ValidationError as exc:
        raise validation_to_config_error(exc, model, file=None, prefix=["--set"]) from None


def _cmd_frames(args: argparse.Namespace) -> int:
    from fusion.sfm import FramesOptions, extract_frames

    opts = _options_from_args(
        FramesOptions,
        args,
        {
            "spacing": "spacing_frames",
            "max_frames": "max_frames",
            "focal_35mm": "focal_length_35mm",
        },
    )
    assert isinstance(opts, FramesOptions)
    out = extract_frames(Path(args.video), Path(args.out), opts, progress=not args.quiet)
    _out(
        f"wrote {len(out.frames)} frames ({out.summary['windows']} windows of "
        f"{opts.spacing_frames} frames) to {out.out_dir}"
    )
    return 0


def _cmd_sfm(args: argparse.Namespace) -> int:
    from fusion.sfm import SfmOptions, reconstruct

    opts = _options_from_args(
        SfmOptions,
        args,
        {
            "downscale": "downscale",
            "max_image_size": "max_image_size",
            "matching": "matching",
            "mapper": "mapper",
            "threads": "num_threads",
            "camera_model": "camera_model",
            "target_crs": "target_crs",
            "dense": "dense",
        },
    )
    assert isinstance(opts, SfmOptions)
    out = reconstruct(
        Path(args.images), Path(args.out), opts, seed=args.seed, progress=not args.quiet
    )
    s = out.summary
    t = s["timings_s"]
    _out(
        f"registered {s['images_registered']} of {s['images_given']} images; {s['points']:,} "
        f"points, mean reprojection error {s['mean_reprojection_error_px']:.3f} px, mean track "
        f"length {s['mean_track_length']:.2f}"
    )
    _out("time: " + ", ".join(f"{k} {v:.1f} s" for k, v in t.items()))
    for path in (out.model_dir, out.photo_cloud, out.cameras, out.summary_path):
        _out(f"  {path}")
    return 0


def _cmd_metrics(args: argparse.Namespace) -> int:
    from fusion.atomic import write_json_atomic
    from fusion.metrics.evaluate import MetricsOptions, evaluate

    options = MetricsOptions(k=args.k, max_points=args.max_points, tau_m=args.tau)
    result = evaluate(
        Path(args.cloud),
        options,
        reference=Path(args.reference) if args.reference else None,
        truth=Path(args.truth) if args.truth else None,
        registration=Path(args.registration) if args.registration else None,
        alignment=Path(args.alignment) if args.alignment else None,
    )
    knn = result["knn"]
    _out(f"{args.cloud}: {result['points']:,} points ({result['evaluated_points']:,} evaluated)")
    _out(
        f"  kNN (k={knn['k']}) mean distance {knn['mean']:.5g} ± {knn['std']:.5g}, "
        f"nearest neighbour {knn['nn_mean']:.5g}"
    )
    if "c2c" in result:
        c = result["c2c"]
        _out(
            f"  vs {args.reference}: chamfer {c['chamfer']:.5g}, hausdorff {c['hausdorff']:.5g}, "
            f"precision {c['precision']:.3f} / recall {c['recall']:.3f} / F {c['fscore']:.3f} "
            f"at tau {c['tau']:.4g}"
        )
    for obj in result.get("objects", []):
        dims = ", ".join(
            f"{r['measured']:.3f} m vs {r['true']:.3f} m ({r['pct_diff']:+.2f} %)"
            for r in obj["sizes"]
        )
        _out(f"  {obj['name']}: {dims}")
    if "registration" in result:
        r = result["registration"]
        _out(
            f"  registration vs truth ({r['frame']} frame): rotation {r['rotation_deg']:.4f}°, "
            f"translation {r['translation']:.4g} ({100 * r['translation_rel']:.3f} % of the "
            f"object), scale {100 * r['scale_rel']:.4f} %"
        )
    if args.out:
        _out(f"wrote {write_json_atomic(Path(args.out), result)}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from fusion.report import report_run
    from fusion.report.make import options_of, report_stage_name
    from fusion.report.run import load_run

    run_dir = Path(args.run_dir)
    if not (run_dir / "manifest.json").is_file():
        raise ConfigError(f"{run_dir} is not a run directory (no manifest.json)")
    run = load_run(run_dir)
    options = options_of(run, report_stage_name(run))
    if args.view_points is not None:
        if args.view_points <= 0:
            raise ConfigError(
                f"expected a positive count, got {args.view_points}", key="--view-points"
            )
        options = options.model_copy(update={"view_points": args.view_points})
    html_path, md_path = report_run(
        run_dir,
        Path(args.out) if args.out else None,
        options=options,
        cloud=Path(args.cloud) if args.cloud else None,
        reference=Path(args.reference) if args.reference else None,
    )
    _out(f"wrote {html_path} (open it in a browser) and {md_path}")
    return 0


def _cmd_register(args: argparse.Namespace) -> int:
    import numpy as np
    from pydantic import ValidationError

    from fusion.config import load_yaml, validation_to_config_error
    from fusion.registration.config import RegistrationConfig
    from fusion.registration.outputs import write_outputs
    from fusion.registration.reading import read_points
    from fusion.registration.run import register_clouds

    data: dict[str, Any] = load_yaml(args.config) if args.config else {}
    if args.coarse is not None:
        data["coarse"] = None if args.coarse == "none" else {"type": args.coarse}
    if args.fine is not None:
        data["fine"] = [{"type": t} for t in args.fine.split(",") if t]
    if args.init is not None:
        matrix = np.loadtxt(args.init).reshape(4, 4)
        data.setdefault("hints", {})["initial_transform"] = matrix.tolist()
    try:
        cfg = RegistrationConfig.model_validate(data)
    except ValidationError as exc:
        raise validation_to_config_error(exc, RegistrationConfig, file=args.config) from None
    limit = cfg.preprocess.max_read_points
    source = read_points(args.source, max_points=limit, seed=args.seed)
    target = read_points(args.target, max_points=limit, seed=args.seed)
    outcome = register_clouds(
        source.xyz,
        target.xyz,
        cfg,
        seed=args.seed,
        source_name=args.source,
        target_name=args.target,
    )
    paths = write_outputs(outcome, source, Path(args.out), source=args.source, target=args.target)
    res = outcome.result
    T = res.T_target_source
    _out(
        f"T_target_source: scale {T.scale:.6g}, rotation {T.rotation_angle_deg():.3f}°, "
        f"translation {np.round(T.t, 4).tolist()}"
    )
    _out(
        f"fitness {res.fitness:.3f}, inlier RMSE {res.inlier_rmse:.4g} (target units), "
        f"{res.runtime_s:.2f} s: "
        + ", ".join(f"{s['step']} {s['time_s']:.2f} s" for s in outcome.steps)
    )
    for name, path in paths.items():
        _out(f"  {name}: {path}")
    return 0


def _cmd_clip(args: argparse.Namespace) -> int:
    from fusion.clip import ClipInputs, build_region, clip_file, load_cameras, read_whole
    from fusion.clip.frames import load_transform
    from fusion.clip.run import check_overlap, las_bounds
    from fusion.parallel import LocalExecutor

    if not args.hull_of and not args.cameras:
        raise ConfigError("clip needs --hull-of OTHER or --cameras cameras.json")
    default = "convex_hull" if args.hull_of else "camera_hull"
    method: dict[str, Any] = {"type": args.type or default}
    if args.margin is not None:
        method["margin_m"] = args.margin
    reference = None
    if args.hull_of:
        reference = read_whole(args.hull_of)
        if args.map_reference:
            if not args.registration:
                raise ConfigError("--map-reference needs --registration")
            reference = reference.transformed(load_transform(args.registration))
        check_overlap(
            las_bounds(args.cloud),
            (reference.xyz.min(axis=0), reference.xyz.max(axis=0)),
            args.cloud,
            args.hull_of,
            slack=0.0,
        )
    cams = load_cameras(args.cameras, args.registration) if args.cameras else None
    region = build_region(
        method,
        ClipInputs(
            reference=None if reference is None else reference.xyz,
            cameras=cams.views if cams else None,
            reference_name=args.hull_of,
            cameras_name=args.cameras,
        ),
    )
    with LocalExecutor(max(0, args.workers)) as ex:
        counts = clip_file(
            args.cloud, args.out, region, executor=ex, chunk_points=args.chunk_points
        )
    _out(
        f"{args.cloud}: kept {counts.kept:,} of {counts.points:,} points, removed "
        f"{counts.removed:,} ({method['type']}) → {args.out}"
    )
    return 0


def _cmd_fuse(args: argparse.Namespace) -> int:
    from fusion.clip import load_cameras
    from fusion.fuse import Source, colour_voxels, fuse_files, write_fused
    from fusion.parallel import LocalExecutor

    weights = args.weights or [1.0] * len(args.clouds)
    if len(weights) != len(args.clouds):
        raise ConfigError(f"--weights needs {len(args.clouds)} values, got {len(weights)}")
    n = len(args.clouds)
    names = ["lidar", "photo"] if n == 2 else [f"s{i}" for i in range(n)]
    sources = [Source(Path(c), m, w) for c, m, w in zip(args.clouds, names, weights, strict=True)]
    with LocalExecutor(max(0, args.workers)) as ex:
        result = fuse_files(
            sources,
            args.voxel_size,
            coarse_factor=args.coarse_factor,
            dense_min_points=args.dense_min_points,
            executor=ex,
            chunk_points=args.chunk_points,
        )
    views = images = None
    if args.cameras:
        cams = load_cameras(args.cameras, args.registration, args.photos)
        views, images = cams.views, cams.images
    colour_source = colour_voxels(result.voxels, args.colour, views=views, images=images)
    out = write_fused(args.out, result.voxels, names, colour_source=colour_source, crs=result.crs)
    _out(
        f"fused {sum(result.points_in):,} points of {n} clouds into "
        f"{len(result.voxels):,} voxels of {args.voxel_size} m → {out}"
    )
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
    p.add_argument(
        "--max-memory",
        metavar="SIZE",
        help="memory budget of chunked stages, e.g. 4GiB or 512MB (overrides "
        "executor.max_memory): chunk sizes and tasks in flight are lowered to fit, and a stage "
        "that cannot fit is refused before it starts (exit code 7)",
    )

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
        "frames",
        _cmd_frames,
        "Pick sharp, well-spaced frames of a video for SfM: the sharpest frame (variance of "
        "the Laplacian) of each window, near-duplicates dropped, count capped; JPEGs with EXIF "
        "and frames.json. `--set KEY=VALUE` sets any option of `fusion stages frames`.",
    )
    p.add_argument("video", help="the video file (anything OpenCV decodes)")
    p.add_argument("--out", required=True, help="output folder of frames (replaced when done)")
    p.add_argument(
        "--spacing",
        default=argparse.SUPPRESS,
        type=int,
        help="window length in frames (option default 10)",
    )
    p.add_argument(
        "--max-frames",
        default=argparse.SUPPRESS,
        type=int,
        help="most frames written (option default 300)",
    )
    p.add_argument(
        "--focal-35mm",
        default=argparse.SUPPRESS,
        type=float,
        help="35 mm-equivalent focal length for EXIF",
    )
    p.add_argument(
        "--set", action="append", metavar="KEY=VALUE", default=[], help="any frames option"
    )

    p = add(
        "sfm",
        _cmd_sfm,
        "Structure-from-Motion (pycolmap, CPU): COLMAP model, photo_cloud.ply, cameras.json "
        "and sfm_summary.json in OUT (written to a temporary folder, renamed when complete). "
        "`--set KEY=VALUE` sets any option of `fusion stages sfm`.",
    )
    p.add_argument("images", help="folder of photos or video frames")
    p.add_argument("--out", required=True, help="output folder (replaced when complete)")
    p.add_argument(
        "--downscale",
        default=argparse.SUPPRESS,
        type=float,
        help="feature image reduction factor (option default 4)",
    )
    p.add_argument(
        "--max-image-size",
        default=argparse.SUPPRESS,
        type=int,
        help="cap on the longer side, pixels",
    )
    p.add_argument(
        "--matching",
        choices=["auto", "exhaustive", "sequential", "spatial"],
        default=argparse.SUPPRESS,
        help="pairing",
    )
    p.add_argument(
        "--mapper",
        default=argparse.SUPPRESS,
        choices=["incremental", "global"],
        help="mapping method",
    )
    p.add_argument("--threads", default=argparse.SUPPRESS, type=int, help="CPU threads (-1: all)")
    p.add_argument(
        "--camera-model",
        choices=["SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"],
        default=argparse.SUPPRESS,
        help="COLMAP camera model",
    )
    p.add_argument(
        "--target-crs",
        default=argparse.SUPPRESS,
        help="CRS (EPSG:…, WKT or a LAS/LAZ file) for GPS alignment",
    )
    p.add_argument(
        "--dense",
        action="store_const",
        const=True,
        default=argparse.SUPPRESS,
        help="dense stereo (needs CUDA; else sparse)",
    )
    p.add_argument("--seed", type=int, default=0, help="mapper random seed")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[], help="any sfm option")

    p = add(
        "metrics",
        _cmd_metrics,
        "Quality metrics of a cloud: kNN distances, eigenvalue "
        "features; with --reference cloud-to-cloud distances and precision/recall/F; with "
        "--truth (a synthetic scene's truth.json) object sizes against the true ones.",
    )
    p.add_argument("cloud", help="the cloud to evaluate (LAS/LAZ streamed)")
    p.add_argument("--reference", help="reference cloud for cloud-to-cloud figures")
    p.add_argument("--truth", help="truth.json of a synthetic scene (object sizes)")
    p.add_argument(
        "--registration", help="registration.json to check against the truth's T_lidar_photo"
    )
    p.add_argument(
        "--alignment",
        help="yaw.json of the axis alignment, when the registration's target "
        "was the axis-aligned LiDAR",
    )
    p.add_argument("--k", type=int, default=50, help="neighbours of the kNN statistics")
    p.add_argument(
        "--tau",
        type=float,
        help="threshold of precision/recall/F (cloud units; "
        "default 5 × the reference's median spacing)",
    )
    p.add_argument(
        "--max-points",
        type=int,
        default=500_000,
        help="evaluate a random subset of at most this many points (0 = all)",
    )
    p.add_argument("--out", help="write all figures to this JSON file")

    p = add(
        "report", _cmd_report, "Write the HTML accuracy report (and report.md) of a run directory."
    )
    p.add_argument("run_dir", help="a run directory (holding manifest.json)")
    p.add_argument(
        "--cloud",
        help="a cloud to show in the picture, the views and the 3D view (default: the one the "
        "run's report stage shows, else the run's best cloud: fused, clipped, registered, ...)",
    )
    p.add_argument(
        "--reference", help="colour a view of --cloud by its distance to this reference cloud"
    )
    p.add_argument(
        "--view-points",
        type=int,
        default=None,
        help="points drawn in the views (default: the run's report stage's view_points)",
    )
    p.add_argument("--out", help="output folder (default: the run's report stage folder)")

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
    p = add(
        "register",
        _cmd_register,
        "Register a photogrammetry cloud (SOURCE, any scale) onto a LiDAR cloud (TARGET): "
        "scale search, FPFH + RANSAC, fine chain, quality checks (exit code 4 when refused). "
        "Writes registration.json, registered.ply and residuals.png into --out.",
    )
    p.add_argument("source", help="photogrammetry cloud (PLY/PCD/E57/LAS/LAZ)")
    p.add_argument("target", help="LiDAR cloud; LAS/LAZ streamed and subsampled as needed")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--config",
        help="YAML with the registration options (preprocess, hints, coarse, fine, checks; "
        "see `fusion stages register`)",
    )
    p.add_argument(
        "--coarse",
        help="coarse registrator type (ransac_fpfh, fgr_fpfh; deepgmr with the learned extra) "
        "or 'none'; `fusion stages register` lists every type's options",
    )
    p.add_argument("--fine", help="comma-separated fine chain, e.g. icp_point_to_point,gicp")
    p.add_argument("--init", help="text file with a 4x4 initial T_target_source")
    p.add_argument("--seed", type=int, default=0, help="seed of the random sampling")

    p = add(
        "clip",
        _cmd_clip,
        "Keep the points of CLOUD inside a region: the 3D convex hull of --hull-of (its "
        "outliers removed, grown by --margin), or with --cameras the 2D hull of the camera "
        "centres (camera_hull) or their frustums (camera_plane). LAS/LAZ streamed in chunks.",
    )
    p.add_argument("cloud", help="cloud to clip (LAS/LAZ streamed; PLY/PCD/E57 read whole)")
    p.add_argument("--hull-of", help="reference cloud of the convex hull (same frame as CLOUD)")
    p.add_argument("--cameras", help="cameras.json (with --registration) or a synthetic truth.json")
    p.add_argument("--registration", help="registration.json or truth.json: SfM → LiDAR frame")
    p.add_argument(
        "--map-reference",
        action="store_true",
        help="--hull-of is in the SfM frame: map it with --registration",
    )
    p.add_argument("--type", choices=["convex_hull", "camera_hull", "camera_plane"], help="method")
    p.add_argument("--margin", type=float, help="grow the hull by this many metres")
    p.add_argument("--out", required=True, help="output cloud (written atomically)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (0: inline)")
    p.add_argument("--chunk-points", type=int, default=2_000_000, help="points per chunk")

    p = add(
        "fuse",
        _cmd_fuse,
        "Fuse clouds (same frame) into weighted voxel centroids with per-voxel counts, weight "
        "and mean colour; uncoloured voxels coloured from the nearest coloured ones or, with "
        "--cameras, from the photos (occlusion-tested). LAS/LAZ inputs streamed in chunks.",
    )
    p.add_argument("clouds", nargs="+", help="clouds to fuse (first: LiDAR, then photo clouds)")
    p.add_argument("--out", required=True, help="fused.las / .laz / .ply (written atomically)")
    p.add_argument("--voxel-size", type=float, default=0.01, help="voxel edge, m")
    p.add_argument("--weights", type=float, nargs="+", help="weight per cloud (default 1 each)")
    p.add_argument("--coarse-factor", type=int, default=1, help="adaptive coarse cell, voxels")
    p.add_argument("--dense-min-points", type=int, default=8, help="points per source for dense")
    p.add_argument(
        "--colour",
        choices=["none", "nearest", "projection", "auto"],
        default="auto",
        help="colour onto geometry",
    )
    p.add_argument("--cameras", help="cameras.json (with --registration) or truth.json")
    p.add_argument("--registration", help="registration.json or truth.json: SfM → LiDAR frame")
    p.add_argument("--photos", help="folder of the photos (default: from the cameras file)")
    p.add_argument("--workers", type=int, default=2, help="worker processes")
    p.add_argument("--chunk-points", type=int, default=2_000_000, help="points per chunk")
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
    except BrokenPipeError:  # the reader went away (`fusion stages | head`): not an error of ours
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes at exit
        return 0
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
