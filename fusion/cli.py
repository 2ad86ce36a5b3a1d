"""The ``fusion`` command: the only place that parses argv, prints, and maps errors to exit codes
(:data:`fusion.errors.EXIT_CODES`); tracebacks only with ``--debug``. The stage commands' options
are generated from the stages' config models (:mod:`fusion.cli_options`, :mod:`fusion.cli_stages`).

Start-up stays short: a command imports what it runs inside its handler, and only the invoked
command's options are generated (which imports that one stage's module).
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

from fusion.cli_options import add_config_options, build_model
from fusion.cli_stages import ALIASES, ARGUMENTS, COMMANDS
from fusion.config import ExecutorConfig, RunConfig, load_yaml, model_help
from fusion.errors import EXIT_CODES, ConfigError, FusionError
from fusion.pipeline import STAGES, execute, load_plan, resolved_yaml
from fusion.progress import set_progress

log = logging.getLogger("fusion")
Handler = Callable[[argparse.Namespace], int]


def _out(text: str) -> None:
    sys.stdout.write(text if text.endswith("\n") else text + "\n")


def _err(text: str) -> None:
    sys.stderr.write(text if text.endswith("\n") else text + "\n")


# --------------------------------------------------------------------------- commands


def _cmd_run(args: argparse.Namespace) -> int:
    from fusion.report import report_failed_run

    overrides = list(args.set or [])
    if args.max_memory is not None:
        overrides.append(f"executor.max_memory={args.max_memory}")
    plan = load_plan(args.config, overrides)
    run_dir = Path(args.out) if args.out else Path("runs") / plan.config.name
    kw = {"force": args.force, "progress": not args.quiet, "on_failure": report_failed_run}
    result = execute(plan, run_dir, **kw)
    for r in result.records:
        log.info(
            "%-14s %-10s %-7s %8.2f s %8.0f MiB", r.name, r.type, r.status, r.wall_s, r.peak_rss_mb
        )
    _out(f"run complete: {result.run_dir}")
    _out(f"  manifest: {result.run_dir / 'manifest.json'}")
    for rec in result.records:
        for name, rel in rec.artefacts.items():
            _out(f"  {rec.name}.{name}: {result.run_dir / rec.name / rel}")
    return 0


def _cmd_config_show(args: argparse.Namespace) -> int:
    plan = load_plan(args.config, args.set or [])
    if args.docs:
        for stage in plan.stages:
            _out(f"# stage {stage.name} (type {stage.cls.type_name}):")
            for line in model_help(stage.cls.Config, indent="#   "):
                _out(line)
    _out(resolved_yaml(plan))
    return 0


def _cmd_config_validate(args: argparse.Namespace) -> int:
    plan = load_plan(args.config, args.set or [])
    names = ", ".join(f"{s.name} ({s.cls.type_name})" for s in plan.stages) or "no stages"
    _out(f"{args.config}: valid; stages: {names}")
    for stage in plan.stages:
        for input_name, binding in stage.bindings.items():
            _out(f"  {stage.name}.inputs.{input_name} <- {binding.describe()}")
    return 0


def _cmd_stages(args: argparse.Namespace) -> int:
    from fusion.registration.base import REGISTRATORS
    from fusion.registration.config import RegistrationConfig

    for name in [args.type] if args.type else STAGES.names():
        cls = STAGES.lookup(name)
        _out(f"{name}: {cls.summary}")
        ins = ", ".join(f"{k}{'' if req else '?'}" for k, req in cls.inputs.items()) or "-"
        _out(f"  inputs: {ins}    outputs: {', '.join(cls.outputs) or '-'}")
        if args.type:
            _out("  options:")
            for line in model_help(cls.Config, indent="    "):
                _out(line)
            if issubclass(cls.Config, RegistrationConfig):
                _out("  registrator types (each `coarse:` / `fine:` entry is one, by `type`):")
                for entry in (REGISTRATORS[n] for n in REGISTRATORS.names()):
                    _out(f"    {entry.name}: {entry.summary}")
                    for line in model_help(entry.config, indent="      "):
                        _out(line)
    return 0


def _cmd_synth(args: argparse.Namespace) -> int:
    from fusion.synth import SceneSpec, generate_scene

    data = load_yaml(args.scene) if args.scene else {}
    seed = {} if args.seed is None else {"seed": args.seed}
    spec = build_model(SceneSpec, seed, base=data, file=args.scene)
    outputs = generate_scene(spec, Path(args.out), progress=not args.quiet)
    _out(f"scene written to {args.out}")
    for name, value in vars(outputs).items():
        if isinstance(value, Path):
            _out(f"  {name}: {value}")
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from fusion.io.tools import describe_cloud

    _out(json.dumps(describe_cloud(Path(args.file)), indent=2))
    return 0


def _cmd_convert(args: argparse.Namespace) -> int:
    from fusion.io.tools import convert_cloud

    _out(f"wrote {convert_cloud(Path(args.input), Path(args.output), args.chunk_points)}")
    return 0


# --------------------------------------------------------------------------- stage commands


def _cmd_stage(args: argparse.Namespace) -> int:
    result, paths = COMMANDS[args.command].run(args)
    for name, T in result.transforms.items():
        _out(
            f"{name}: scale {T.scale:.6g}, rotation {T.rotation_angle_deg():.3f}°, "
            f"translation {[round(float(v), 4) for v in T.t]}"
        )
    shown = {k: v for k, v in result.metrics.items() if isinstance(v, (int, float, str))}
    _out(
        ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in shown.items())
    )
    for name, path in paths.items():
        _out(f"  {name}: {path}")
    return 0


def _cmd_frames(args: argparse.Namespace) -> int:
    from fusion.sfm import FramesOptions, extract_frames

    opts = build_model(FramesOptions, args.generated.values(args).get("stage", {}), sets=args.set)
    out = extract_frames(Path(args.video), Path(args.out), opts, progress=not args.quiet)
    _out(f"wrote {len(out.frames)} frames ({out.summary['windows']} windows) to {out.out_dir}")
    return 0


def _cmd_sfm(args: argparse.Namespace) -> int:
    from fusion.sfm import SfmOptions, reconstruct

    given = args.generated.values(args)
    opts = build_model(SfmOptions, given.get("stage", {}), sets=args.set)
    seed = build_model(RunConfig, given.get("run", {})).seed
    out = reconstruct(Path(args.images), Path(args.out), opts, seed=seed, progress=not args.quiet)
    s = out.summary
    _out(
        f"registered {s['images_registered']} of {s['images_given']} images; {s['points']:,} "
        f"points, mean reprojection error {s['mean_reprojection_error_px']:.3f} px, mean track "
        f"length {s['mean_track_length']:.2f}"
    )
    _out("time: " + ", ".join(f"{k} {v:.1f} s" for k, v in s["timings_s"].items()))
    for path in (out.model_dir, out.photo_cloud, out.cameras, out.summary_path):
        _out(f"  {path}")
    return 0


def _cmd_metrics(args: argparse.Namespace) -> int:
    from fusion.atomic import write_json_atomic
    from fusion.metrics.evaluate import evaluate, summary
    from fusion.stages.metrics import MetricsConfig

    given = args.generated.values(args)
    cfg = build_model(MetricsConfig, given.get("stage", {}), sets=args.set)
    run = build_model(RunConfig, given.get("run", {}))
    names = ("reference", "truth", "registration", "alignment", "cameras")
    files = {k: Path(getattr(args, k)) for k in names if getattr(args, k)}
    result = evaluate(Path(args.cloud), cfg.options(run.seed, ExecutorConfig().workers), **files)
    _out(f"{args.cloud}: {result['points']:,} points ({result['evaluated_points']:,} evaluated)")
    c = result.get("c2c")
    if c:
        _out(f"  precision {c['precision']:.3f} / recall {c['recall']:.3f} / F {c['fscore']:.3f}")
    for obj in result.get("objects", []):
        _out(f"  {obj['name']}: " + ", ".join(f"{r['measured']:.3f} m" for r in obj["sizes"]))
    _out("  " + ", ".join(f"{k} {v:.5g}" for k, v in summary(result).items()))
    if args.out:
        _out(f"wrote {write_json_atomic(Path(args.out), result)}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from fusion.report import ReportOptions, report_run
    from fusion.report.make import options_of, report_stage_name
    from fusion.report.run import load_run

    run_dir = Path(args.run_dir)
    if not (run_dir / "manifest.json").is_file():
        raise ConfigError(f"{run_dir} is not a run directory (no manifest.json)")
    run = load_run(run_dir)  # options not given are those of the run's report stage
    base = options_of(run, report_stage_name(run)).model_dump()
    given = args.generated.values(args).get("stage", {})
    options = build_model(ReportOptions, given, base=base, sets=args.set)
    cloud, ref, out = (Path(v) if v else None for v in (args.cloud, args.reference, args.out))
    html_path, md_path = report_run(run_dir, out, options=options, cloud=cloud, reference=ref)
    _out(f"wrote {html_path} (open it in a browser) and {md_path}")
    return 0


# --------------------------------------------------------------------------- parser


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    pass


def _output_options(defaults: bool) -> argparse.ArgumentParser:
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


def _add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a config field, e.g. stages.scene.scene.seed=3 "
        "(the 'stages.' prefix may be left out); repeatable",
    )


def _add_run_commands(
    add: Callable[..., argparse.ArgumentParser], common: argparse.ArgumentParser
) -> None:
    p = add("run", _cmd_run, "Run the stages of a YAML config into a run directory.")
    p.add_argument("config", help="the run's YAML config (see configs/demo.yaml)")
    _add_set(p)
    p.add_argument("--out", help="run directory (default: runs/<name>)")
    p.add_argument("--force", action="store_true", help="recompute every stage, even if cached")
    p.add_argument(
        "--max-memory",
        metavar="SIZE",
        help="memory budget of chunked stages (overrides executor.max_memory; see "
        "`fusion config show --docs`); a stage that cannot fit is refused (exit code 7)",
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
        _add_set(cp)
        if name == "show":
            cp.add_argument("--docs", action="store_true", help="also print each option's help")
    p = add("stages", _cmd_stages, "List the stage types, or one type's options with their help.")
    p.add_argument("type", nargs="?", help="a stage type to describe in full")
    p = add("synth", _cmd_synth, "Generate a synthetic scene with known truth.")
    p.add_argument("scene", nargs="?", help="scene spec YAML (default: the built-in demo scene)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, help="override the scene's seed")
    p = add("info", _cmd_info, "Describe a point-cloud file (LAS headers without the points).")
    p.add_argument("file", help="LAS/LAZ/PLY/PCD/E57 file or COLMAP model folder")
    p = add("convert", _cmd_convert, "Convert a point cloud between formats (LAS/LAZ chunked).")
    p.add_argument("input", help="input point-cloud file")
    p.add_argument("output", help="output file; the extension picks the format")
    p.add_argument("--chunk-points", type=int, default=2_000_000, help="points per chunk")


_HANDLERS: dict[str, Handler] = {"frames": _cmd_frames, "sfm": _cmd_sfm, "metrics": _cmd_metrics}
_HANDLERS["report"] = _cmd_report  # the other stage commands run their stage (`_cmd_stage`)


def _add_stage_commands(add: Callable[..., argparse.ArgumentParser], only: str | None) -> None:
    for name, arguments in ARGUMENTS.items():
        handler = _HANDLERS.get(name, _cmd_stage)
        stage = COMMANDS[name].stage if name in COMMANDS else name
        full = only in (None, name)  # options (and the summary) need the stage's module
        summary = STAGES.lookup(stage).summary if full else f"see fusion {name} --help"
        p = add(name, handler, f"The {stage} stage on files: {summary}.")
        for flag, text, *required in arguments:
            if flag == "--analyse-only":
                p.add_argument(flag, action="store_true", help=text)
            elif flag == "output":
                p.add_argument(flag, nargs="?", help=text)
            elif flag.startswith("-"):
                p.add_argument(flag, help=text, required=bool(required))
            else:
                p.add_argument(flag, help=text)
        if not full:
            continue
        if name in COMMANDS:
            COMMANDS[name].add_options(p)
        else:
            run = ("run:seed",) if name == "metrics" else ()
            add_config_options(
                p, STAGES.lookup(stage).Config, stage, ALIASES.get(name, {}), (), run
            )


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser with every sub-command and its documented options (generated for
    ``command`` only, when given: the others' stages are not imported)."""
    from fusion import __version__

    common = _output_options(False)
    parser = argparse.ArgumentParser(
        prog="fusion",
        description="Fuse a LiDAR scan and photogrammetry into one metric, coloured point cloud, "
        "with accuracy figures.",
        epilog="Exit codes: " + ", ".join(f"{v} {k}" for k, v in EXIT_CODES.items()),
        formatter_class=_Formatter,
        parents=[_output_options(True)],
    )
    parser.add_argument("--version", action="version", version=f"fusion {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def add(name: str, handler: Handler, text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(
            name, help=text, description=text, parents=[common], formatter_class=_Formatter
        )
        p.set_defaults(handler=handler)
        return p

    _add_run_commands(add, common)
    _add_stage_commands(add, command)
    return parser


def _configure_logging(args: argparse.Namespace) -> None:
    quiet = logging.WARNING if args.quiet else logging.INFO
    level = logging.DEBUG if args.verbose or args.debug else quiet
    logging.basicConfig(
        level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr, force=True
    )
    for noisy in ("matplotlib", "PIL", "numba", "distributed", "asyncio"):
        logging.getLogger(noisy).setLevel(max(level, logging.WARNING))
    set_progress(not args.quiet)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fusion`` console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(next((a for a in argv if not a.startswith("-")), ""))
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
