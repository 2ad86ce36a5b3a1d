"""The CUDA path: pycolmap's PatchMatch stereo and stereo fusion (needs pycolmap built with
CUDA; never replaced silently by the CPU path)."""

from __future__ import annotations

import logging
from pathlib import Path

from fusion.dense.inputs import SfmScene
from fusion.dense.options import DenseOptions
from fusion.errors import MissingDependency
from fusion.io import read_cloud
from fusion.optional import optional_import
from fusion.types import Cloud

log = logging.getLogger(__name__)


def require_cuda_pycolmap() -> None:
    """Raise MissingDependency unless pycolmap is importable and built with CUDA."""
    pycolmap = optional_import("pycolmap", "sfm", "the dense 'cuda' path")
    if not bool(getattr(pycolmap, "has_cuda", False)):
        raise MissingDependency(
            "pycolmap (a CUDA build)", "cuda", "the dense 'cuda' path (PatchMatch stereo)"
        )


def run_cuda(scene: SfmScene, options: DenseOptions, work: Path) -> Cloud:
    """Undistort the images, run PatchMatch stereo with geometric consistency and fuse.

    Returns:
        The fused cloud (xyz, rgb, normals) in the SfM frame.
    """
    require_cuda_pycolmap()
    import pycolmap

    mvs = work / "mvs"
    mvs.mkdir(parents=True, exist_ok=True)
    und = pycolmap.UndistortCameraOptions()
    und.max_image_size = options.max_image_size
    pycolmap.undistort_images(
        mvs,
        scene.model_dir,
        scene.images_dir,
        num_patch_match_src_images=options.num_source_views,
        undistort_options=und,
    )
    pm = pycolmap.PatchMatchOptions()
    pm.max_image_size = options.max_image_size
    pm.window_radius = options.window_px // 2
    pm.geom_consistency = True
    pm.min_triangulation_angle = options.min_triangulation_angle_deg
    pycolmap.patch_match_stereo(mvs, options=pm)
    fo = pycolmap.StereoFusionOptions()
    fo.min_num_pixels = options.min_consistent_views + 1
    fo.max_reproj_error = options.max_reprojection_error_px
    fo.max_depth_error = options.max_relative_depth_error
    fo.max_normal_error = options.max_normal_angle_deg
    out = work / "fused.ply"
    pycolmap.stereo_fusion(out, mvs, input_type="geometric", options=fo, output_type="PLY")
    cloud = read_cloud(out)
    cloud.meta["frame"] = "sfm"
    return cloud
