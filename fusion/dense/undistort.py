"""Undistorted, resized images for stereo: a pinhole image at the dense resolution."""

from __future__ import annotations

import cv2
import numpy as np

from fusion.types import F64


def dense_size(width: int, height: int, max_image_size: int, downscale: float) -> tuple[int, int]:
    """(width, height) at which depth is estimated: the longest side at most
    ``max_image_size``, then divided by ``downscale``."""
    s = min(1.0, max_image_size / max(width, height)) / downscale
    return max(8, round(width * s)), max(8, round(height * s))


def scale_intrinsics(K: F64, size: tuple[int, int], new_size: tuple[int, int]) -> F64:
    """``K`` (pixel centres at integers) for the image resized from ``size`` to ``new_size``."""
    sx = new_size[0] / size[0]
    sy = new_size[1] / size[1]
    out = K.copy()
    out[0, 0] *= sx
    out[1, 1] *= sy
    out[0, 1] *= sx
    out[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    out[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return out


def undistort_resize(
    rgb: np.ndarray, K: F64, distortion: F64, size: tuple[int, int]
) -> tuple[np.ndarray, F64]:
    """The image without lens distortion (same pinhole ``K``), then resized to ``size`` by
    area averaging.

    Args:
        rgb: (H, W, 3) uint8 image.
        K: (3, 3) intrinsics of ``rgb`` (pixel centres at integers).
        distortion: OpenCV (k1, k2, p1, p2).
        size: output (width, height).

    Returns:
        (image (h, w, 3) uint8, its pinhole intrinsics (3, 3)).
    """
    h, w = rgb.shape[:2]
    if np.any(np.asarray(distortion) != 0):
        mx, my = cv2.initUndistortRectifyMap(
            K, np.asarray(distortion, dtype=np.float64), None, K, (w, h), cv2.CV_32FC1
        )
        rgb = cv2.remap(rgb, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if (w, h) != size:
        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(rgb), scale_intrinsics(K, (w, h), size)
