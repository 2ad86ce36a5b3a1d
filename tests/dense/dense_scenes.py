"""Small synthetic stereo scenes with analytically known depth, rendered by ray casting."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fusion.dense.stereo import StereoView


def texture(size: int = 512, seed: int = 0) -> np.ndarray:
    """(size, size) float32 texture: smoothed noise at two scales, values 0..1."""
    import cv2

    rng = np.random.default_rng(seed)
    fine = cv2.GaussianBlur(rng.random((size, size)).astype(np.float32), (0, 0), 1.2)
    coarse = cv2.resize(rng.random((size // 16, size // 16)).astype(np.float32), (size, size))
    img = 0.6 * fine + 0.4 * coarse
    return ((img - img.min()) / (img.max() - img.min())).astype(np.float32)


def look_at(centre: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R_cam_world, t_cam_world) of a camera at ``centre`` looking at ``target`` (y down)."""
    z = target - centre
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, -1.0, 0.0])
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ centre


def render_plane(
    K: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    size: tuple[int, int],
    normal: np.ndarray,
    offset: float,
    tex: np.ndarray,
    tex_scale: float = 30.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(grey (H, W) float32, depth (H, W) float64) of the plane ``normal · x = offset`` (world)
    textured by ``tex`` at ``tex_scale`` texels per world unit."""
    import cv2

    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays_cam = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T
    centre = -R.T @ t
    rays_w = rays_cam @ R  # (R^T r) for each ray
    lam = (offset - normal @ centre) / (rays_w @ normal)
    X = centre + rays_w * lam[..., None]
    depth = lam  # rays have z = 1 in the camera frame, so lam is the depth
    a = np.cross(normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(a) < 1e-6:
        a = np.cross(normal, [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    tu = (X @ a) * tex_scale + tex.shape[1] / 2
    tv = (X @ b) * tex_scale + tex.shape[0] / 2
    grey = cv2.remap(
        tex, tu.astype(np.float32), tv.astype(np.float32), cv2.INTER_LINEAR, cv2.BORDER_REFLECT
    )
    return grey, depth


def plane_views(
    n_views: int = 2, size: tuple[int, int] = (160, 120), baseline: float = 0.6
) -> tuple[list[StereoView], np.ndarray, np.ndarray, float]:
    """Views of a slanted textured plane about 4 units away: (views, true depth of view 0,
    the plane's normal, offset) in the world frame."""
    w, h = size
    K = np.array([[150.0, 0, (w - 1) / 2], [0, 150.0, (h - 1) / 2], [0, 0, 1]])
    normal = np.array([0.0, -0.35, -1.0])
    normal /= np.linalg.norm(normal)
    target = np.array([0.0, 0.0, 4.0])
    offset = float(normal @ target)
    tex = texture()
    views: list[StereoView] = []
    depth0 = np.zeros((h, w))
    for i in range(n_views):
        centre = np.array([baseline * (i - (n_views - 1) / 2), 0.1 * i, 0.0])
        R, t = look_at(centre, target)
        grey, depth = render_plane(K, R, t, size, normal, offset, tex)
        if i == 0:
            depth0 = depth
        views.append(StereoView(grey, K, R, t))
    return views, depth0, normal, offset


def _quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return float(w), float(x), float(y), float(z)


def write_text_model(
    folder: Path,
    views: list[StereoView],
    names: list[str],
    points: np.ndarray,
    model: str = "PINHOLE",
) -> None:
    """A COLMAP text model of ``views`` (all sharing one camera) observing ``points``."""
    folder.mkdir(parents=True)
    h, w = views[0].grey.shape
    K = views[0].K
    params = [K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5]
    if model == "OPENCV_FISHEYE":
        params += [0.0, 0.0, 0.0, 0.0]
    (folder / "cameras.txt").write_text(f"1 {model} {w} {h} " + " ".join(map(str, params)) + "\n")
    tracks: list[list[tuple[int, int]]] = [[] for _ in points]
    lines = []
    for i, (v, name) in enumerate(zip(views, names)):
        q = _quaternion(v.R_cam_world)
        t = v.t_cam_world
        lines.append(f"{i + 1} {' '.join(map(str, q))} {' '.join(map(str, t))} 1 {name}")
        P = points @ v.R_cam_world.T + t
        uv = P[:, :2] / P[:, 2:] * np.diag(K)[:2] + K[:2, 2] + 0.5
        obs = []
        for j, (a, b) in enumerate(uv):
            if 0 <= a < w and 0 <= b < h and P[j, 2] > 0:
                tracks[j].append((i + 1, len(obs)))
                obs.append(f"{a} {b} {j + 1}")
        lines.append(" ".join(obs))
    (folder / "images.txt").write_text("\n".join(lines) + "\n")
    pts = []
    P0 = points @ views[0].R_cam_world.T + views[0].t_cam_world
    uv0 = P0[:, :2] / P0[:, 2:] * np.diag(K)[:2] + K[:2, 2]
    for j, p in enumerate(points):
        u0 = int(np.clip(round(uv0[j, 0]), 0, w - 1))
        v0 = int(np.clip(round(uv0[j, 1]), 0, h - 1))
        g = int(np.clip(views[0].grey[v0, u0] * 255, 0, 255))
        track = " ".join(f"{i} {k}" for i, k in tracks[j])
        pts.append(f"{j + 1} {p[0]} {p[1]} {p[2]} {g} {g} {g} 0.5 {track}")
    (folder / "points3D.txt").write_text("\n".join(pts) + "\n")


def make_sfm_folder(root: Path, n_views: int = 4, size: tuple[int, int] = (160, 120)) -> Path:
    """An SfM folder as the sfm stage writes it (sparse/, cameras.json) with its images in
    ``root/images``: views of a textured slanted plane with sparse points on it."""
    import cv2
    import pycolmap

    from fusion.sfm.export import export_model

    views, _, normal, offset = plane_views(n_views, size=size, baseline=1.2)
    images = root / "images"
    images.mkdir(parents=True)
    names = [f"view_{i}.png" for i in range(n_views)]
    for v, name in zip(views, names):
        g = np.clip(v.grey * 255, 0, 255).astype(np.uint8)
        cv2.imwrite(str(images / name), np.dstack([g, g, g]))
    rng = np.random.default_rng(1)
    a = np.cross(normal, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    uv = rng.uniform(-0.8, 0.8, size=(200, 2))
    points = normal * offset + uv[:, :1] * a + uv[:, 1:] * b
    text = root / "text_model"
    write_text_model(text, views, names, points)
    rec = pycolmap.Reconstruction(str(text))
    sfm = root / "sfm"
    sfm.mkdir()
    export_model(rec, sfm, images)
    return sfm
