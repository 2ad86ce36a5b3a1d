"""``run_dense``: an SfM folder → a dense coloured cloud with normals, in the SfM frame.

Steps: check the SfM folder → undistort and resize the images → per reference image choose
source views and depth ranges → depth maps (one task per image through the executor, each
cached on disk) → geometric consistency and fusion → write ``dense_cloud.ply``,
``cameras.json`` and ``dense_summary.json`` (each atomically).
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from fusion.atomic import write_json_atomic
from fusion.config import ExecutorConfig
from fusion.dense.cache import load_depth, save_depth, task_key
from fusion.dense.fuse import ConsistencyParams, FusionView, fuse_depth_maps
from fusion.dense.inputs import SfmScene, load_sfm, read_image
from fusion.dense.options import DenseOptions
from fusion.dense.stereo import StereoParams, StereoView, depth_normals, estimate_depth
from fusion.dense.undistort import dense_size, undistort_resize
from fusion.dense.views import (
    SourceChoice,
    depth_range,
    dominant_plane,
    plane_families,
    select_sources,
)
from fusion.io import write_cloud
from fusion.parallel import Executor, LocalExecutor, make_executor
from fusion.progress import track
from fusion.types import F64, Cloud

log = logging.getLogger(__name__)

CLOUD_NAME = "dense_cloud.ply"
SUMMARY_NAME = "dense_summary.json"
CAMERAS_NAME = "cameras.json"


@dataclass
class DenseResult:
    """What :func:`run_dense` wrote.

    Attributes:
        out_dir: the output folder.
        cloud: ``dense_cloud.ply`` (SfM frame).
        cameras: ``cameras.json`` (the SfM's cameras, as the sfm stage writes them).
        summary_path: ``dense_summary.json``.
        depth_dir: the folder of per-image depth maps (the resume cache).
        summary: the summary's content.
    """

    out_dir: Path
    cloud: Path
    cameras: Path
    summary_path: Path
    depth_dir: Path
    summary: dict[str, Any] = field(default_factory=dict)


@dataclass
class PreparedView:
    """A view at the dense resolution: its undistorted image file, the same image's grey
    intensities as stereo reads them (``.npy``, uint8: decoded once here rather than in each
    of the depth maps that use the view) and its pinhole camera."""

    image: Path
    K: F64
    R_cam_world: F64
    t_cam_world: F64
    grey: Path


@dataclass
class DepthTask:
    """One reference image's depth map job (picklable: runs in a worker).

    Attributes:
        index: the reference view's index.
        name: its image name.
        key: the cache key (inputs and options the map depends on).
        out: where the map is written.
        views: the reference first, then its sources.
        families: plane families (normal in the reference frame, offsets).
        params: stereo parameters.
        single_thread: run OpenCV single-threaded (one task per worker process).
    """

    index: int
    name: str
    key: str
    out: Path
    views: list[PreparedView]
    families: list[tuple[F64, F64]]
    params: StereoParams
    single_thread: bool = False


def stereo_params(options: DenseOptions) -> StereoParams:
    """The stereo parameters of the options."""
    return StereoParams(
        num_depths=options.num_depths,
        window_px=options.window_px | 1,
        best_k=options.best_k,
        levels=options.pyramid_levels,
        refine_steps=options.refine_steps,
        refine_passes=options.refine_passes,
        full_size_passes=options.full_size_passes,
        full_size_steps=options.full_size_steps,
        # Depth maps are cached uncut: max_cost is applied when they are fused, so changing it
        # reuses every cached map.
        max_cost=2.0,
    )


def _grey(path: Path) -> np.ndarray:
    """(H, W) float32 intensities 0..1 of a prepared view's grey ``.npy``."""
    return np.load(path).astype(np.float32) / np.float32(255.0)


def compute_depth(task: DepthTask) -> dict[str, Any]:
    """Estimate, and cache, one reference image's depth and normal maps; returns its stats."""
    if task.single_thread:
        cv2.setNumThreads(1)
    t0, c0 = time.perf_counter(), time.process_time()
    stereo = [StereoView(_grey(v.grey), v.K, v.R_cam_world, v.t_cam_world) for v in task.views]
    dm = estimate_depth(stereo[0], stereo[1:], task.families, task.params)
    normal = depth_normals(dm.depth, task.views[0].K)
    save_depth(task.out, task.key, dm.depth, dm.cost, normal)
    return {
        "name": task.name,
        "valid_fraction": float((dm.depth > 0).mean()),
        "time_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        "steps_cpu_s": dm.cpu_s,
        "cached": False,
    }


@dataclass
class _PrepareJob:
    """One view's undistortion and resizing (picklable: runs in a worker)."""

    source: Path
    K: F64
    distortion: F64
    size: tuple[int, int]
    out: Path
    R_cam_world: F64
    t_cam_world: F64
    single_thread: bool = False


def _prepare_one(job: _PrepareJob) -> tuple[PreparedView, float]:
    """The prepared view and the CPU seconds it took."""
    from fusion.atomic import atomic_path

    c0 = time.process_time()
    if job.single_thread:
        cv2.setNumThreads(1)
    rgb, K = undistort_resize(read_image(job.source), job.K, job.distortion, job.size)
    with atomic_path(job.out) as tmp:
        if not cv2.imwrite(str(tmp), rgb[:, :, ::-1]):
            raise OSError(f"cannot write {tmp}")
    grey = cv2.imread(str(job.out), cv2.IMREAD_GRAYSCALE)  # as decoding the image gives it
    if grey is None:
        raise OSError(f"cannot read the undistorted image {job.out}")
    grey_path = job.out.with_suffix(".grey.npy")
    with atomic_path(grey_path) as tmp, tmp.open("wb") as f:
        np.save(f, grey)
    view = PreparedView(job.out, K, job.R_cam_world, job.t_cam_world, grey_path)
    return view, time.process_time() - c0


def prepare_images(
    scene: SfmScene,
    options: DenseOptions,
    folder: Path,
    progress: bool = True,
    executor: Executor | None = None,
) -> list[PreparedView]:
    """Undistort and resize every view's image into ``folder`` (PNG, written atomically); one
    task per view through ``executor`` when given, else one after the other here."""
    return _prepare(scene, options, folder, progress, executor)[0]


def _prepare(
    scene: SfmScene,
    options: DenseOptions,
    folder: Path,
    progress: bool,
    executor: Executor | None,
) -> tuple[list[PreparedView], float]:
    """:func:`prepare_images` and the CPU seconds its tasks took."""
    folder.mkdir(parents=True, exist_ok=True)
    jobs = []
    for i, view in enumerate(scene.views):
        size = dense_size(view.width, view.height, options.max_image_size, options.downscale)
        out = folder / f"{i:05d}.png"
        jobs.append(
            _PrepareJob(
                scene.image_path(i),
                view.K,
                scene.distortion[i],
                size,
                out,
                view.R_cam_world,
                view.t_cam_world,
                single_thread=executor is not None,
            )
        )
    results: Iterable[tuple[PreparedView, float]] = (
        executor.map(_prepare_one, jobs, describe=lambda j: f"undistortion of {j.source}")
        if executor is not None
        else map(_prepare_one, jobs)
    )
    if progress:
        results = track(results, desc="undistort", total=len(jobs), unit="img")
    done = list(results)
    return [v for v, _ in done], sum(c for _, c in done)


def plan_tasks(
    scene: SfmScene, prepared: Sequence[PreparedView], options: DenseOptions, depth_dir: Path
) -> tuple[list[DepthTask], list[SourceChoice]]:
    """One task per reference image that has source views and sparse points to range on."""
    params = stereo_params(options)
    plane = dominant_plane(scene.points) if options.plane_families != "fronto" else None
    tasks, choices = [], []
    for i, view in enumerate(scene.views):
        choice = select_sources(
            scene, i, options.num_source_views, options.min_triangulation_angle_deg
        )
        choices.append(choice)
        near_far = depth_range(scene, i, options.depth_margin)
        if not choice.sources or near_far is None:
            log.warning("%s: no source views or sparse points; no depth map", view.name)
            continue
        families = plane_families(
            scene,
            i,
            near_far,
            options.num_depths,
            options.depth_margin,
            plane,
            options.num_plane_offsets,
        )
        views = [prepared[i]] + [prepared[j] for j in choice.sources]
        key = task_key(
            {
                "params": params.__dict__,
                "families": families,
                "views": [(v.K, v.R_cam_world, v.t_cam_world) for v in views],
                "images": [scene.views[j].name for j in (i, *choice.sources)],
                "hash": [_file_digest(v.image) for v in views],
            }
        )
        out = depth_dir / f"{i:05d}.npz"
        tasks.append(DepthTask(i, view.name, key, out, views, families, params))
    return tasks, choices


def _file_digest(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def dense_executor(config: ExecutorConfig) -> tuple[Executor, bool]:
    """The executor of the per-image work and whether it runs tasks in other processes (then
    each task runs OpenCV single-threaded). One local worker computes in this process."""
    if config.type == "local" and config.start_method == "auto":
        # Workers run OpenCV, whose thread pool does not survive a fork of a process that
        # has used it (the child can hang): start them from a fork server instead, which
        # imports the stereo code once for all of them.
        config = config.model_copy(update={"start_method": "forkserver"})
    parallel = config.type == "dask" or config.workers > 1
    if not parallel:
        return LocalExecutor(0), False
    return make_executor(config, preload=("numpy", "cv2", "fusion.dense.run")), True


def compute_depth_maps(
    tasks: Sequence[DepthTask], ex: Executor, parallel: bool, progress: bool
) -> list[dict[str, Any]]:
    """Run the tasks whose cached map is missing or stale through ``ex`` (``parallel``: in
    other processes); stats of every task."""
    stats: dict[int, dict[str, Any]] = {}
    pending = []
    for t in tasks[:1]:
        for stale in t.out.parent.glob(".*.tmp-*"):  # cut short by a killed run
            stale.unlink(missing_ok=True)
    for t in tasks:
        if load_depth(t.out, t.key) is not None:
            stats[t.index] = {"name": t.name, "cached": True}
        else:
            pending.append(t)
    log.info("dense: %d depth maps to compute, %d cached", len(pending), len(stats))
    for t in pending:
        t.single_thread = parallel
    results = ex.map(compute_depth, pending, describe=lambda t: f"depth map of {t.name}")
    it = track(results, desc="depth maps", total=len(pending), unit="img")
    for t, s in zip(pending, it if progress else results):
        stats[t.index] = s
    return [stats[t.index] for t in tasks]


def _fusion_views(
    scene: SfmScene,
    prepared: Sequence[PreparedView],
    tasks: Sequence[DepthTask],
    max_cost: float,
) -> list[FusionView | None]:
    """The cached depth maps as fusion reads them; pixels costing more than ``max_cost`` have
    no depth."""
    views: list[FusionView | None] = [None] * len(scene.views)
    for t in tasks:
        loaded = load_depth(t.out, t.key)
        if loaded is None:
            raise OSError(f"depth map {t.out} vanished during the run")
        depth, cost, normal = loaded
        depth = np.where(cost <= max_cost, depth, 0.0).astype(np.float32)
        p = prepared[t.index]
        rgb = read_image(p.image)
        views[t.index] = FusionView(p.K, p.R_cam_world, p.t_cam_world, depth, normal, cost, rgb)
    return views


def consistency_params(options: DenseOptions) -> ConsistencyParams:
    """The consistency bounds of the options."""
    return ConsistencyParams(
        options.min_consistent_views,
        options.max_reprojection_error_px,
        options.max_relative_depth_error,
        options.max_normal_angle_deg,
        options.free_space_margin,
        options.max_seen_through,
    )


def run_dense(
    sfm_dir: str | Path,
    out_dir: str | Path,
    options: DenseOptions | None = None,
    *,
    images_dir: str | Path | None = None,
    executor: ExecutorConfig | None = None,
    cache_dir: str | Path | None = None,
    progress: bool = True,
) -> DenseResult:
    """Dense reconstruction of an SfM folder into ``out_dir``.

    Args:
        sfm_dir: the sfm stage's output (``sparse/``, ``cameras.json``), or its model folder.
        out_dir: output folder (created; existing outputs are replaced atomically).
        options: dense options (defaults when None).
        images_dir: the images, when not where ``cameras.json`` says.
        executor: where depth maps are computed (local processes by default).
        cache_dir: the per-image depth maps (default ``out_dir/depth_maps``); maps made with
            the same inputs and options are reused, so a killed run resumes.
        progress: show progress bars.

    Raises:
        InputError: a bad SfM folder or images (see :func:`fusion.dense.inputs.load_sfm`).
        MissingDependency: ``path: cuda`` without a CUDA build of pycolmap.
    """
    opts = options or DenseOptions()
    t0 = time.perf_counter()
    if opts.path == "cuda":
        from fusion.dense.cuda import require_cuda_pycolmap

        require_cuda_pycolmap()
    scene = load_sfm(sfm_dir, images_dir)
    out = Path(out_dir)
    depth_dir = Path(cache_dir) if cache_dir is not None else out / "depth_maps"
    depth_dir.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    if opts.path == "cuda":
        from fusion.dense.cuda import run_cuda

        cloud = run_cuda(scene, opts, depth_dir)
        per_image: list[dict[str, Any]] = []
        timings["cuda"] = time.perf_counter() - t0
    else:
        cloud, per_image = _run_cpu(scene, opts, depth_dir, executor, progress, timings)
    return _write_outputs(scene, out, depth_dir, cloud, opts, per_image, timings, t0)


def _run_cpu(
    scene: SfmScene,
    opts: DenseOptions,
    depth_dir: Path,
    executor: ExecutorConfig | None,
    progress: bool,
    timings: dict[str, float],
) -> tuple[Cloud, list[dict[str, Any]]]:
    ex, parallel = dense_executor(executor or ExecutorConfig())
    try:
        t = time.perf_counter()
        prepared, timings["prepare_cpu"] = _prepare(
            scene, opts, depth_dir / "images", progress, ex if parallel else None
        )
        tasks, choices = plan_tasks(scene, prepared, opts, depth_dir)
        timings["prepare"] = time.perf_counter() - t
        t = time.perf_counter()
        stats = compute_depth_maps(tasks, ex, parallel, progress)
        timings["depth_maps"] = time.perf_counter() - t
    finally:
        ex.close()
    t = time.perf_counter()
    views = _fusion_views(scene, prepared, tasks, opts.max_cost)
    neighbours = [list(c.sources) for c in choices]
    cloud = fuse_depth_maps(views, neighbours, consistency_params(opts))
    timings["fusion"] = time.perf_counter() - t
    for s, task in zip(stats, tasks):
        c = choices[task.index]
        s["sources"] = [scene.views[j].name for j in c.sources]
        s["median_angles_deg"] = [round(a, 2) for a in c.median_angles_deg]
    return cloud, stats


def _write_outputs(
    scene: SfmScene,
    out: Path,
    depth_dir: Path,
    cloud: Cloud,
    opts: DenseOptions,
    per_image: list[dict[str, Any]],
    timings: dict[str, float],
    t0: float,
) -> DenseResult:
    from fusion.atomic import atomic_path

    out.mkdir(parents=True, exist_ok=True)
    cloud_path = write_cloud(out / CLOUD_NAME, cloud)
    cameras = out / CAMERAS_NAME
    with atomic_path(cameras) as tmp:
        shutil.copyfile(scene.folder / CAMERAS_NAME, tmp)
    summary = {
        "path": opts.path,
        "images": len(per_image) if opts.path == "cpu" else len(scene.views),
        "images_registered": len(scene.views),
        "points": len(cloud),
        "time_s": time.perf_counter() - t0,
        "timings_s": timings,
        "frame": "sfm",
        "sfm_dir": str(scene.folder),
        "images_dir": str(scene.images_dir),
        "options": opts.model_dump(mode="json"),
        "per_image": per_image,
    }
    path = write_json_atomic(out / SUMMARY_NAME, summary)
    return DenseResult(out, cloud_path, cameras, path, depth_dir, summary)
