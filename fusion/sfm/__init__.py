"""Photogrammetry: video frames, Structure-from-Motion through pycolmap, cameras and a cloud.

``extract_frames(video, out_dir)`` picks sharp, well-spaced frames from a video;
``reconstruct(images_dir, out_dir)`` runs SfM and writes the COLMAP model, ``photo_cloud.ply``,
``cameras.json`` and ``sfm_summary.json`` (atomically: a temporary folder renamed when done).
"""

from __future__ import annotations

from fusion.sfm.export import load_cameras
from fusion.sfm.frames import FramesResult, extract_frames
from fusion.sfm.images import ImageInfo, list_images
from fusion.sfm.options import FramesOptions, SfmOptions
from fusion.sfm.reconstruct import SfmResult, reconstruct

__all__ = [
    "FramesOptions",
    "FramesResult",
    "ImageInfo",
    "SfmOptions",
    "SfmResult",
    "extract_frames",
    "list_images",
    "load_cameras",
    "reconstruct",
]
