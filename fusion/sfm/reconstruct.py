"""Structure-from-Motion through pycolmap: features, matching, mapping, into a folder atomically.

:func:`reconstruct` writes, into a temporary sibling of the output folder that is renamed only
when everything is complete:

    sparse/            the COLMAP model (cameras, images, points3D, rigs, frames; binary)
    photo_cloud.ply    the sparse points: xyz, rgb, track_length, reprojection_error
    cameras.json       intrinsics, world → camera poses, centres and names of registered images
    sfm_summary.json   images given / registered, points, errors, track lengths, time per step

The model is in the photos' own arbitrary frame (unscaled), unless the images carry EXIF GPS
and ``gps_alignment`` is on: then it is moved and scaled onto the GPS positions.
"""

from __future__ import annotations

import contextlib
import logging
import shutil
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fusion.atomic import atomic_folder
from fusion.errors import InputError, StageFailed
from fusion.optional import optional_import
from fusion.progress import track
from fusion.sfm.frames import frames_sidecar
from fusion.sfm.images import ImageInfo, list_images
from fusion.sfm.options import SfmOptions

log = logging.getLogger(__name__)


@dataclass
class SfmResult:
    """What :func:`reconstruct` wrote and measured.

    Attributes:
        out_dir: the output folder.
        model_dir: the COLMAP model folder (``sparse/``).
        photo_cloud: the sparse cloud PLY.
        cameras: ``cameras.json``.
        summary_path: ``sfm_summary.json``.
        summary: its content.
    """

    out_dir: Path
    model_dir: Path
    photo_cloud: Path
    cameras: Path
    summary_path: Path
    summary: dict[str, Any] = field(default_factory=dict)


def require_pycolmap() -> None:
    """Raise :class:`MissingDependency` naming the `sfm` extra when pycolmap is missing."""
    optional_import("pycolmap", "sfm", "Structure-from-Motion")


def feature_image_size(infos: Sequence[ImageInfo], options: SfmOptions) -> int:
    """The longer image side features are extracted at, pixels (never above the originals)."""
    longest = max(max(i.width, i.height) for i in infos)
    size = max(options.min_image_size, round(longest / options.downscale))
    if options.max_image_size is not None:
        size = min(size, options.max_image_size)
    return int(min(size, longest))


def _shared_camera(infos: Sequence[ImageInfo], options: SfmOptions, is_video: bool) -> bool:
    if options.shared_camera is not None:
        return options.shared_camera
    if is_video:
        return True
    keys = {(i.width, i.height, i.camera, i.focal_mm, i.focal_35mm) for i in infos}
    return len(keys) == 1


def _matching_mode(infos: Sequence[ImageInfo], options: SfmOptions, is_video: bool) -> str:
    if options.matching != "auto":
        return options.matching
    if is_video:
        return "sequential"
    if len(infos) > options.exhaustive_max_images and all(i.gps for i in infos):
        return "spatial"
    return "exhaustive"


def _camera_params(model: str, info: ImageInfo) -> str:
    """Initial intrinsics (original pixels, COLMAP convention) from the EXIF focal length."""
    f = info.focal_px
    if f is None:
        return ""
    cx, cy = info.width / 2.0, info.height / 2.0
    values = {
        "SIMPLE_PINHOLE": [f, cx, cy],
        "PINHOLE": [f, f, cx, cy],
        "SIMPLE_RADIAL": [f, cx, cy, 0.0],
        "RADIAL": [f, cx, cy, 0.0, 0.0],
        "OPENCV": [f, f, cx, cy, 0.0, 0.0, 0.0, 0.0],
    }[model]
    return ",".join(f"{v:.6f}" for v in values)


def sequential_pairs(names: Sequence[str], overlap: int, loop_stride: int) -> list[tuple[str, str]]:
    """Image pairs for ordered frames: each with the next ``overlap`` ones, and every
    ``loop_stride``-th frame with every other such frame (loop closure); names in order."""
    pairs: set[tuple[int, int]] = set()
    n = len(names)
    for i in range(n):
        for k in range(1, overlap + 1):
            if i + k < n:
                pairs.add((i, i + k))
    if loop_stride > 0:
        keys = list(range(0, n, loop_stride))
        for a, i in enumerate(keys):
            for j in keys[a + 1 :]:
                pairs.add((i, j))
    return [(names[i], names[j]) for i, j in sorted(pairs)]


@contextlib.contextmanager
def _quiet_colmap() -> Iterator[None]:
    """COLMAP logs every step at INFO through glog; show only its warnings unless debugging."""
    import pycolmap

    before = pycolmap.logging.minloglevel
    if not log.isEnabledFor(logging.DEBUG):
        pycolmap.logging.minloglevel = max(before, 1)
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = before


def reconstruct(
    images_dir: str | Path,
    out_dir: str | Path,
    options: SfmOptions | None = None,
    *,
    seed: int = 0,
    progress: bool = True,
) -> SfmResult:
    """Run SfM on the images of ``images_dir`` and write the results into ``out_dir``.

    Args:
        images_dir: folder of photos or frames (non-images are skipped with a warning).
        out_dir: output folder; replaced only when the reconstruction is complete.
        options: SfM options (defaults: :class:`SfmOptions`).
        seed: random seed of the mapper unless ``options.seed`` is set.
        progress: show a progress bar over the steps.

    Raises:
        InputError: a missing or empty folder, fewer than 2 images, an absurdly large image.
        StageFailed: too few images registered (the message names those left out).
        MissingDependency: pycolmap is not installed (`pip install 'fusion[sfm]'`).
    """
    opts = options or SfmOptions()
    require_pycolmap()
    images_dir = Path(images_dir)
    infos = list_images(images_dir, max_pixels=opts.max_image_pixels)
    if len(infos) < 2:
        raise InputError(
            images_dir,
            f"holds only one image ({infos[0].name})",
            expected="at least 2 overlapping images",
        )
    final = Path(out_dir)
    with _quiet_colmap(), atomic_folder(final, final / "sfm_summary.json") as tmp:
        summary = _run(
            images_dir, infos, tmp, opts, opts.seed if opts.seed is not None else seed, progress
        )
    return SfmResult(
        out_dir=final,
        model_dir=final / "sparse",
        photo_cloud=final / "photo_cloud.ply",
        cameras=final / "cameras.json",
        summary_path=final / "sfm_summary.json",
        summary=summary,
    )


def _run(
    images_dir: Path,
    infos: list[ImageInfo],
    tmp: Path,
    opts: SfmOptions,
    seed: int,
    progress: bool,
) -> dict[str, Any]:
    from fusion.atomic import write_json_atomic
    from fusion.sfm.export import export_model

    is_video = frames_sidecar(images_dir).is_file()
    names = [i.name for i in infos]
    shared = _shared_camera(infos, opts, is_video)
    matching = _matching_mode(infos, opts, is_video)
    size = feature_image_size(infos, opts)
    work = tmp / ".work"
    work.mkdir()
    db = work / "database.db"
    timings: dict[str, float] = {}
    steps = ["extraction", "matching", "mapping"]
    recs: dict[int, Any] = {}
    for step in track(steps, desc="sfm", unit="step") if progress else steps:
        t0 = time.perf_counter()
        if step == "extraction":
            _extract(db, images_dir, names, infos, opts, shared, size)
        elif step == "matching":
            _match(db, work, names, opts, matching)
        else:
            recs = _map(db, images_dir, work, opts, seed)
        timings[step] = time.perf_counter() - t0
        log.info("sfm %s: %.2f s", step, timings[step])
    rec = _best(recs, images_dir, names, opts)
    if opts.robust_refinement_px is not None:
        t0 = time.perf_counter()
        robust_refinement(rec, opts.robust_refinement_px, opts.num_threads)
        timings["refinement"] = time.perf_counter() - t0
    georef: dict[str, Any] = {"frame": "arbitrary (unscaled SfM frame)"}
    if opts.gps_alignment and any(i.gps for i in infos):
        from fusion.sfm.gps import align_to_gps

        t0 = time.perf_counter()
        georef = align_to_gps(rec, infos, opts.target_crs)
        timings["gps_alignment"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    export_model(rec, tmp, images_dir)
    timings["export"] = time.perf_counter() - t0
    shutil.rmtree(work, ignore_errors=True)
    summary = _summary(rec, images_dir, names, opts, georef, timings)
    summary.update(
        feature_image_size_px=size, matching=matching, shared_camera=shared, options=opts_json(opts)
    )
    write_json_atomic(tmp / "sfm_summary.json", summary)
    return summary


def opts_json(opts: SfmOptions) -> dict[str, Any]:
    """The options as plain JSON data (recorded in the summary)."""
    return opts.model_dump(mode="json")


def _summary(
    rec: Any,
    images_dir: Path,
    names: list[str],
    opts: SfmOptions,
    georef: dict[str, Any],
    timings: dict[str, float],
) -> dict[str, Any]:
    registered = sorted(rec.images[i].name for i in rec.reg_image_ids())
    return {
        "images_dir": str(images_dir),
        "images_given": len(names),
        "images_registered": len(registered),
        "unregistered": sorted(set(names) - set(registered)),
        "points": int(rec.num_points3D()),
        "mean_reprojection_error_px": float(rec.compute_mean_reprojection_error()),
        "mean_track_length": float(rec.compute_mean_track_length()),
        "cameras": int(rec.num_cameras()),
        "mapper": opts.mapper,
        "camera_model": opts.camera_model,
        "georeference": georef,
        "timings_s": timings,
    }


def _extract(
    db: Path,
    images_dir: Path,
    names: list[str],
    infos: list[ImageInfo],
    opts: SfmOptions,
    shared: bool,
    size: int,
) -> None:
    import pycolmap

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = opts.camera_model
    if shared:
        reader.camera_params = _camera_params(opts.camera_model, infos[0])
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.max_image_size = size
    extraction.num_threads = opts.num_threads
    extraction.use_gpu = False
    extraction.sift.max_num_features = opts.max_num_features
    extraction.sift.estimate_affine_shape = opts.affine_shape
    pycolmap.extract_features(
        db,
        images_dir,
        image_names=names,
        camera_mode=pycolmap.CameraMode.SINGLE if shared else pycolmap.CameraMode.PER_IMAGE,
        reader_options=reader,
        extraction_options=extraction,
        device=pycolmap.Device.cpu,
    )


def _match(db: Path, work: Path, names: list[str], opts: SfmOptions, mode: str) -> None:
    import pycolmap

    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = opts.num_threads
    matching.use_gpu = False
    cpu = pycolmap.Device.cpu
    if mode == "exhaustive":
        pycolmap.match_exhaustive(db, matching_options=matching, device=cpu)
    elif mode == "sequential":
        pairs_file = work / "pairs.txt"
        pairs = sequential_pairs(names, opts.sequential_overlap, opts.loop_closure_stride)
        pairs_file.write_text("".join(f"{a} {b}\n" for a, b in pairs))
        pairing = pycolmap.ImportedPairingOptions()
        pairing.match_list_path = str(pairs_file)
        pycolmap.match_image_pairs(
            db, matching_options=matching, pairing_options=pairing, device=cpu
        )
    else:
        spatial = pycolmap.SpatialPairingOptions()
        spatial.max_num_neighbors = opts.spatial_neighbours
        pycolmap.match_spatial(db, matching_options=matching, pairing_options=spatial, device=cpu)


def _map(db: Path, images_dir: Path, work: Path, opts: SfmOptions, seed: int) -> dict[int, Any]:
    import pycolmap

    models = work / "models"
    models.mkdir()
    if opts.mapper == "incremental":
        inc = pycolmap.IncrementalPipelineOptions()
        inc.num_threads = opts.num_threads
        inc.random_seed = seed
        return dict(pycolmap.incremental_mapping(db, images_dir, models, options=inc))
    glob = pycolmap.GlobalPipelineOptions()
    glob.num_threads = opts.num_threads
    glob.random_seed = seed
    return dict(pycolmap.global_mapping(db, images_dir, models, options=glob))


def _best(recs: dict[int, Any], images_dir: Path, names: list[str], opts: SfmOptions) -> Any:
    """The largest model; fails when it holds too few of the images."""
    n = len(names)
    if not recs:
        raise StageFailed(
            f"{images_dir}: SfM registered 0 of {n} images (no overlapping pair could be "
            "reconstructed; do the images show the same scene with enough overlap and texture?)"
        )
    rec = max(recs.values(), key=lambda r: (r.num_reg_images(), r.num_points3D()))
    registered = sorted(rec.images[i].name for i in rec.reg_image_ids())
    missing = sorted(set(names) - set(registered))
    extra = f"; {len(recs)} separate models were found" if len(recs) > 1 else ""
    if len(registered) < opts.min_registered_fraction * n:
        raise StageFailed(
            f"{images_dir}: SfM registered only {len(registered)} of {n} images "
            f"({', '.join(registered)}); not registered: {', '.join(missing)}{extra} "
            f"(need at least {opts.min_registered_fraction:.0%}: the images do not overlap enough)"
        )
    if missing:
        log.warning(
            "%s: %d of %d images not registered: %s%s",
            images_dir,
            len(missing),
            n,
            ", ".join(missing),
            extra,
        )
    return rec


ROBUST_REFINEMENT_ITERATIONS = 25
"""Most solver iterations of :func:`robust_refinement` (it starts from a converged model)."""


def robust_refinement(rec: Any, loss_scale_px: float, num_threads: int) -> None:
    """Bundle-adjust ``rec`` (a pycolmap.Reconstruction, in place) once more with a Cauchy loss
    of scale ``loss_scale_px`` on the reprojection errors, pixels.

    The mapper's adjustments use a plain least-squares cost, so the few observations that are
    still off (mismatches within the filter's 4 px) pull on the poses; the robust cost gives
    them little weight. Intrinsics are refined as in the mapper (focal length, distortion)."""
    import pycolmap

    ba = pycolmap.BundleAdjustmentOptions()
    ba.print_summary = False
    ba.ceres.loss_function_type = pycolmap.LossFunctionType.CAUCHY
    ba.ceres.loss_function_scale = loss_scale_px
    ba.ceres.solver_options.max_num_iterations = ROBUST_REFINEMENT_ITERATIONS
    ba.ceres.solver_options.num_threads = num_threads
    pycolmap.bundle_adjustment(rec, ba)
