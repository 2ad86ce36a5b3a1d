"""Write a pycolmap reconstruction as fusion artefacts: model folder, cloud PLY, cameras.json."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fusion.atomic import write_json_atomic
from fusion.io import write_cloud
from fusion.io.colmap import ColmapCameraView, read_colmap_cameras, read_colmap_cloud
from fusion.types import CameraView


def colmap_to_view(view: CameraView) -> dict[str, Any]:
    """JSON form of one registered image in fusion's pixel convention.

    COLMAP puts the centre of the top-left pixel at (0.5, 0.5); :class:`CameraView` puts it at
    (0, 0), so the principal point is moved by −0.5 px. Poses are world → camera (x_cam =
    R_cam_world @ x_world + t_cam_world) in the SfM frame's units.
    """
    K = view.K.copy()
    K[0, 2] -= 0.5
    K[1, 2] -= 0.5
    out = CameraView(
        name=view.name,
        K=K,
        width=view.width,
        height=view.height,
        R_cam_world=view.R_cam_world,
        t_cam_world=view.t_cam_world,
    ).to_dict()
    if isinstance(view, ColmapCameraView):
        out.update(
            model=view.model,
            distortion=list(view.distortion),
            camera_id=view.camera_id,
            image_id=view.image_id,
        )
    return out


def export_model(rec: Any, out_dir: Path, images_dir: Path) -> None:
    """Write ``rec`` (a pycolmap.Reconstruction) into ``out_dir``: ``sparse/``,
    ``photo_cloud.ply`` (xyz, rgb, track_length, reprojection_error) and ``cameras.json``."""
    sparse = out_dir / "sparse"
    sparse.mkdir()
    rec.write(sparse)
    cloud = read_colmap_cloud(sparse)
    write_cloud(out_dir / "photo_cloud.ply", cloud)
    views = read_colmap_cameras(sparse)
    write_json_atomic(
        out_dir / "cameras.json",
        {
            "images_dir": str(images_dir),
            "pixel_convention": "pixel centres at integer coordinates (COLMAP's cx, cy − 0.5)",
            "pose_convention": "x_cam = R_cam_world @ x_world + t_cam_world (x right, y down, "
            "z forward)",
            "cameras": [colmap_to_view(v) for v in views],
        },
    )


def load_cameras(path: str | Path) -> list[CameraView]:
    """The views of a ``cameras.json`` written by :func:`export_model`."""
    import json

    data = json.loads(Path(path).read_text())
    return [CameraView.from_dict(c) for c in data["cameras"]]
