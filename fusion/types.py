"""Core types shared by every stage: :class:`Cloud`, :class:`Sim3`, :class:`RegistrationResult`.

Frames are named in variables: ``T_lidar_photo`` maps photo-frame coordinates into the LiDAR
frame, ``x_lidar = T_lidar_photo.apply(x_photo)``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]
F32 = NDArray[np.float32]


@dataclass
class Cloud:
    """A point cloud that fits in memory. Very large clouds are streams of Cloud chunks.

    Attributes:
        xyz: (N, 3) float64 coordinates in metres (or the source's own unit for unscaled
            photogrammetry), in the frame the producer names.
        rgb: optional (N, 3) uint8 colours.
        normals: optional (N, 3) float32 unit normals.
        attributes: per-point arrays of shape (N,), e.g. ``intensity``, ``source``, ``weight``,
            LAS dimensions (``classification``, ``gps_time``) and LAS extra dimensions.
        crs: the coordinate reference system as WKT, if known (carried from LAS).
        offset: (3,) float64 coordinate offset of the source file (LAS header offset), if any.
        scale: (3,) float64 coordinate quantum of the source file (LAS header scale), if any.
        meta: reader-specific metadata carried through a round-trip (LAS point format, VLRs).
    """

    xyz: F64
    rgb: U8 | None = None
    normals: F32 | None = None
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    crs: str | None = None
    offset: F64 | None = None
    scale: F64 | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.xyz = np.ascontiguousarray(self.xyz, dtype=np.float64)
        if self.xyz.ndim != 2 or self.xyz.shape[1] != 3:
            raise ValueError(f"Cloud.xyz must have shape (N, 3), got {self.xyz.shape}")
        n = len(self.xyz)
        if self.rgb is not None:
            self.rgb = np.ascontiguousarray(self.rgb, dtype=np.uint8)
            if self.rgb.shape != (n, 3):
                raise ValueError(f"Cloud.rgb must have shape ({n}, 3), got {self.rgb.shape}")
        if self.normals is not None:
            self.normals = np.ascontiguousarray(self.normals, dtype=np.float32)
            if self.normals.shape != (n, 3):
                raise ValueError(
                    f"Cloud.normals must have shape ({n}, 3), got {self.normals.shape}"
                )
        for name, values in self.attributes.items():
            if np.shape(values) != (n,):
                raise ValueError(
                    f"Cloud.attributes[{name!r}] must have shape ({n},), got {np.shape(values)}"
                )
        if self.offset is not None:
            self.offset = np.asarray(self.offset, dtype=np.float64).reshape(3)
        if self.scale is not None:
            self.scale = np.asarray(self.scale, dtype=np.float64).reshape(3)

    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def has_colors(self) -> bool:
        """True when the cloud carries per-point colours."""
        return self.rgb is not None

    def select(self, index: ArrayLike) -> Cloud:
        """A new Cloud with the points picked by a boolean mask or an integer index array."""
        idx = np.asarray(index)
        return Cloud(
            xyz=self.xyz[idx],
            rgb=None if self.rgb is None else self.rgb[idx],
            normals=None if self.normals is None else self.normals[idx],
            attributes={k: np.asarray(v)[idx] for k, v in self.attributes.items()},
            crs=self.crs,
            offset=self.offset,
            scale=self.scale,
            meta=dict(self.meta),
        )

    def transformed(self, T_new_old: Sim3) -> Cloud:
        """This cloud mapped by ``T_new_old`` (normals rotated, everything else kept)."""
        normals = None
        if self.normals is not None:
            normals = (self.normals.astype(np.float64) @ T_new_old.R.T).astype(np.float32)
        return Cloud(
            xyz=T_new_old.apply(self.xyz),
            rgb=self.rgb,
            normals=normals,
            attributes=dict(self.attributes),
            crs=self.crs,
            offset=self.offset,
            scale=self.scale,
            meta=dict(self.meta),
        )

    @staticmethod
    def concat(clouds: Iterable[Cloud]) -> Cloud:
        """Stack clouds. Colours/normals/attributes are kept only when every part has them."""
        parts = list(clouds)
        if not parts:
            return Cloud(xyz=np.empty((0, 3)))
        first = parts[0]
        rgb = (
            np.concatenate([p.rgb for p in parts if p.rgb is not None])
            if all(p.rgb is not None for p in parts)
            else None
        )
        normals = (
            np.concatenate([p.normals for p in parts if p.normals is not None])
            if all(p.normals is not None for p in parts)
            else None
        )
        common = set(first.attributes)
        for p in parts[1:]:
            common &= set(p.attributes)
        attributes = {
            k: np.concatenate([p.attributes[k] for p in parts])
            for k in first.attributes
            if k in common
        }
        return Cloud(
            xyz=np.concatenate([p.xyz for p in parts]),
            rgb=rgb,
            normals=normals,
            attributes=attributes,
            crs=first.crs,
            offset=first.offset,
            scale=first.scale,
            meta=dict(first.meta),
        )


ROTATION_TOLERANCE = 1e-6
"""Largest ``|R^T R - I|`` entry a :class:`Sim3` accepts: float64 round-off of composed
rotations stays far below it, a wrong matrix (a scale or shear folded in) far above."""


def _as_rotation(R: ArrayLike) -> F64:
    """``R`` as a (3, 3) float64 rotation, or a ValueError saying what is wrong with it."""
    Rm = np.asarray(R, dtype=np.float64)
    if Rm.shape != (3, 3):
        raise ValueError(f"Sim3.R: a rotation must be (3, 3), got {Rm.shape}")
    if not np.all(np.isfinite(Rm)):
        raise ValueError(f"Sim3.R: entries must be finite, got {Rm.tolist()}")
    error = float(np.abs(Rm.T @ Rm - np.eye(3)).max())
    if error > ROTATION_TOLERANCE:
        raise ValueError(
            f"Sim3.R is not orthonormal: max |R^T R - I| = {error:.3g} > {ROTATION_TOLERANCE:g} "
            "(a scale or shear inside R?); use Sim3.nearest for a numerically drifted rotation"
        )
    det = float(np.linalg.det(Rm))
    if det < 0:
        raise ValueError(f"Sim3.R must have det +1 (a rotation), got {det:.6g} (a reflection)")
    return Rm


def nearest_rotation(M: ArrayLike) -> F64:
    """The rotation closest to a (3, 3) matrix in the Frobenius norm (SVD projection).

    Raises:
        ValueError: ``M`` is not (3, 3), not finite, or is nearest to a reflection (det < 0).
    """
    Mm = np.asarray(M, dtype=np.float64)
    if Mm.shape != (3, 3) or not np.all(np.isfinite(Mm)):
        raise ValueError(f"Sim3.R: expected a finite (3, 3) matrix, got shape {Mm.shape}")
    U, _, Vt = np.linalg.svd(Mm)
    if np.linalg.det(U @ Vt) < 0:
        raise ValueError("Sim3.R: the matrix is nearest to a reflection (det < 0), not a rotation")
    return np.asarray(U @ Vt, dtype=np.float64)


@dataclass(frozen=True)
class Sim3:
    """A similarity transform ``x' = scale * R @ x + t``.

    Attributes:
        scale: positive scalar, unitless ratio (target units per source unit).
        R: (3, 3) rotation matrix (orthonormal, det +1).
        t: (3,) translation in target units.
    """

    scale: float
    R: F64
    t: F64

    def __post_init__(self) -> None:
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "R", _as_rotation(self.R))
        object.__setattr__(self, "t", np.asarray(self.t, dtype=np.float64).reshape(3))
        if not np.isfinite(self.scale) or self.scale <= 0:
            raise ValueError(f"Sim3.scale must be positive and finite, got {self.scale}")
        if not np.all(np.isfinite(self.t)):
            raise ValueError(f"Sim3.t must be finite, got {self.t.tolist()}")

    @staticmethod
    def nearest(scale: float, R: ArrayLike, t: ArrayLike) -> Sim3:
        """A Sim3 whose rotation is the nearest rotation to ``R`` (SVD), for matrices composed
        numerically (e.g. in float32) that have drifted from orthonormal."""
        return Sim3(scale, nearest_rotation(R), np.asarray(t, dtype=np.float64))

    @staticmethod
    def identity() -> Sim3:
        """The identity transform."""
        return Sim3(1.0, np.eye(3), np.zeros(3))

    @staticmethod
    def from_matrix(M: ArrayLike) -> Sim3:
        """From a 4x4 matrix ``[[s R, t], [0, 1]]``; the scale is the cube root of det(sR)."""
        Mm = np.asarray(M, dtype=np.float64)
        if Mm.shape != (4, 4):
            raise ValueError(f"a Sim3 matrix must be 4x4, got {Mm.shape}")
        if not np.allclose(Mm[3], [0, 0, 0, 1], atol=1e-9):
            raise ValueError(f"the last row of a Sim3 matrix must be [0 0 0 1], got {Mm[3]}")
        sR = Mm[:3, :3]
        det = np.linalg.det(sR)
        if det <= 0:
            raise ValueError(f"a Sim3 matrix must have det(sR) > 0, got {det}")
        s = float(np.cbrt(det))
        R = nearest_rotation(sR / s)  # absorbs the round-off of a matrix read from text
        if not np.allclose(R * s, sR, atol=1e-6 * max(1.0, s)):
            raise ValueError("the 3x3 block of the matrix is not a scaled rotation")
        return Sim3(s, R, Mm[:3, 3])

    @staticmethod
    def from_yaw(yaw_rad: float, pivot: ArrayLike = (0.0, 0.0, 0.0)) -> Sim3:
        """A rotation by ``yaw_rad`` about the z axis through ``pivot`` (3,)."""
        c, s = np.cos(yaw_rad), np.sin(yaw_rad)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        p = np.asarray(pivot, dtype=np.float64).reshape(3)
        return Sim3(1.0, R, p - R @ p)

    @property
    def matrix(self) -> F64:
        """The 4x4 homogeneous matrix."""
        M = np.eye(4)
        M[:3, :3] = self.scale * self.R
        M[:3, 3] = self.t
        return M

    def apply(self, xyz: ArrayLike) -> F64:
        """Map (N, 3) or (3,) points from the source frame into the target frame."""
        p = np.asarray(xyz, dtype=np.float64)
        out = p @ (self.scale * self.R).T  # one pass over the points (memory-bound), not three
        out += self.t
        return out

    def inverse(self) -> Sim3:
        """The inverse similarity: ``T.inverse() @ T == identity``."""
        Rt = self.R.T
        inv_s = 1.0 / self.scale
        return Sim3(inv_s, Rt, -inv_s * (Rt @ self.t))

    def __matmul__(self, other: Sim3) -> Sim3:
        """Composition: ``(T_a_b @ T_b_c).apply(x) == T_a_b.apply(T_b_c.apply(x))``."""
        if not isinstance(other, Sim3):
            return NotImplemented
        return Sim3(
            self.scale * other.scale,
            self.R @ other.R,
            self.scale * (self.R @ other.t) + self.t,
        )

    def rotation_angle_deg(self) -> float:
        """The angle of the rotation part, in degrees (0..180)."""
        c = (np.trace(self.R) - 1.0) / 2.0
        return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: 4x4 matrix plus scale / rotation / translation."""
        return {
            "matrix": self.matrix.tolist(),
            "scale": self.scale,
            "rotation": self.R.tolist(),
            "translation": self.t.tolist(),
        }

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> Sim3:
        """Inverse of :meth:`to_dict` (uses scale/rotation/translation when present)."""
        if "scale" in d and "rotation" in d and "translation" in d:
            return Sim3(float(d["scale"]), np.asarray(d["rotation"]), np.asarray(d["translation"]))
        return Sim3.from_matrix(np.asarray(d["matrix"]))


@dataclass
class RegistrationResult:
    """What every registrator returns.

    Attributes:
        T_target_source: the similarity mapping source coordinates into the target frame.
        converged: whether the method's own convergence criterion was met.
        iterations: iterations run (0 for closed-form methods).
        fitness: share of source points with a target neighbour within the inlier distance.
        inlier_rmse: RMS distance of those inliers, in target units.
        runtime_s: wall time of the registration in seconds.
        diagnostics: method-specific extra information (JSON-serialisable).
    """

    T_target_source: Sim3
    converged: bool
    iterations: int
    fitness: float
    inlier_rmse: float
    runtime_s: float
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "T_target_source": self.T_target_source.to_dict(),
            "converged": self.converged,
            "iterations": self.iterations,
            "fitness": self.fitness,
            "inlier_rmse": self.inlier_rmse,
            "runtime_s": self.runtime_s,
            "diagnostics": self.diagnostics,
        }


@dataclass
class CameraView:
    """One calibrated image: pinhole intrinsics and a world-to-camera pose (COLMAP convention).

    Camera axes: x right, y down, z forward (into the scene). ``x_cam = R_cam_world @ x_world +
    t_cam_world``; pixel ``u = fx * x/z + cx``, ``v = fy * y/z + cy`` with (0, 0) the centre of
    the top-left pixel's corner at (-0.5, -0.5).

    Attributes:
        name: image file name (relative to the image folder).
        K: (3, 3) intrinsic matrix in pixels.
        width: image width in pixels.
        height: image height in pixels.
        R_cam_world: (3, 3) rotation world → camera.
        t_cam_world: (3,) translation world → camera, in world units.
    """

    name: str
    K: F64
    width: int
    height: int
    R_cam_world: F64
    t_cam_world: F64

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        self.R_cam_world = np.asarray(self.R_cam_world, dtype=np.float64).reshape(3, 3)
        self.t_cam_world = np.asarray(self.t_cam_world, dtype=np.float64).reshape(3)

    @property
    def T_cam_world(self) -> Sim3:
        """The world → camera rigid transform."""
        return Sim3(1.0, self.R_cam_world, self.t_cam_world)

    @property
    def centre_world(self) -> F64:
        """(3,) camera centre in world coordinates."""
        return -self.R_cam_world.T @ self.t_cam_world

    def project(self, xyz_world: ArrayLike) -> tuple[F64, F64]:
        """Project (N, 3) world points: returns (N, 2) pixel coordinates and (N,) depths."""
        p = np.asarray(xyz_world, dtype=np.float64) @ self.R_cam_world.T + self.t_cam_world
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (p[:, :2] / z[:, None]) * np.diag(self.K)[:2] + self.K[:2, 2]
        return uv, z

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (as written to ``cameras.json`` and ``truth.json``)."""
        return {
            "name": self.name,
            "K": self.K.tolist(),
            "width": self.width,
            "height": self.height,
            "R_cam_world": self.R_cam_world.tolist(),
            "t_cam_world": self.t_cam_world.tolist(),
            "centre_world": self.centre_world.tolist(),
        }

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> CameraView:
        """Inverse of :meth:`to_dict`."""
        return CameraView(
            name=str(d["name"]),
            K=np.asarray(d["K"]),
            width=int(d["width"]),
            height=int(d["height"]),
            R_cam_world=np.asarray(d["R_cam_world"]),
            t_cam_world=np.asarray(d["t_cam_world"]),
        )
