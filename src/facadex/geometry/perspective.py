"""Perspective photos with radial distortion: Mapillary's (OpenSfM's) ``perspective`` camera.

Mapillary publishes, per image, ``camera_type`` and ``camera_parameters = [focal, k1, k2]``
with the focal length **normalised by the larger image side** (OpenSfM's convention). For a
camera-frame point (OpenCV axes: x right, y down, z forward along the optical axis)::

    x_n = X / Z,  y_n = Y / Z,  r² = x_n² + y_n²
    d   = 1 + k1 · r² + k2 · r⁴
    col = s · focal · d · x_n + (W − 1) / 2,   row = s · focal · d · y_n + (H − 1) / 2,   s = max(W, H)

pixel centres at integers (the image spans ``[-0.5, W − 0.5] × [-0.5, H − 0.5]``). The
``fisheye`` model (OpenSfM's, Mapillary ``camera_type`` "fisheye") distorts the angle from the
axis instead: ``θ = atan2(√(X² + Y²), Z)``, ``d = 1 + k1 θ² + k2 θ⁴`` and the point lands at
radius ``s · focal · θ · d`` along ``(X, Y)``. Beyond the
radius where ``r · d(r)`` stops growing the model folds back on itself; points there are
treated as outside the image (NaN), never mapped onto a wrong pixel. The inverse (pixel → ray)
solves ``r · d(r) = r_d`` by Newton's method from ``r = r_d``.

Orientation follows the panoramas' convention (:mod:`facadex.geometry.rotation`): heading
(grid bearing of the optical axis — Mapillary's ``computed_compass_angle``, corrected to grid
north like a panorama's), pitch and roll; the optical frame is the panorama frame's
``(x, −z, y)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from facadex.errors import InputError
from facadex.geometry.checks import as_points
from facadex.geometry.rotation import R_local_from_cam

#: Projections of :class:`RadialIntrinsics` (OpenSfM's names).
PROJECTIONS = ("perspective", "fisheye")

__all__ = ["PROJECTIONS", "PerspectiveCamera", "RadialIntrinsics", "distortion_limit", "undistort_radius"]

#: optical (x right, y down, z forward) ← panorama cam frame (x right, y forward, z up)
_OPT_FROM_CAM = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def distortion_limit(k1: float, k2: float) -> float:
    """The normalised radius up to which ``r · (1 + k1 r² + k2 r⁴)`` increases (inf if always).

    >>> distortion_limit(0.0, 0.0), round(distortion_limit(-0.3, 0.0), 4)
    (inf, 1.0541)
    """
    # d/dr [r + k1 r³ + k2 r⁵] = 1 + 3 k1 t + 5 k2 t², t = r²
    roots: np.ndarray | list = np.roots([5.0 * k2, 3.0 * k1, 1.0]) if k2 != 0 else (np.array([-1.0 / (3.0 * k1)]) if k1 != 0 else [])
    t = [float(np.real(x)) for x in np.atleast_1d(roots) if abs(np.imag(x)) < 1e-12 and np.real(x) > 0]
    return float(np.sqrt(min(t))) if t else float("inf")


def undistort_radius(rd, k1: float, k2: float, iterations: int = 20) -> np.ndarray:
    """Solve ``r (1 + k1 r² + k2 r⁴) = rd`` for ``r ≥ 0`` (Newton from ``r = rd``).

    >>> r = np.array([0.0, 0.2, 0.5])
    >>> rd = r * (1 - 0.2 * r**2 + 0.05 * r**4)
    >>> np.allclose(undistort_radius(rd, -0.2, 0.05), r)
    True
    """
    rd = np.asarray(rd, dtype=np.float64)
    r = rd.copy()
    for _ in range(iterations):
        r2 = r * r
        f = r * (1.0 + k1 * r2 + k2 * r2 * r2) - rd
        df = 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2
        r = r - f / np.where(np.abs(df) > 1e-12, df, 1e-12)
    return r


@dataclass(frozen=True)
class RadialIntrinsics:
    """Focal length (normalised by ``max(width, height)``), k1, k2 and the image size."""

    focal: float
    width: int
    height: int
    k1: float = 0.0
    k2: float = 0.0
    projection: str = "perspective"

    def __post_init__(self):
        if self.projection not in PROJECTIONS:
            raise InputError(f"projection must be one of {', '.join(PROJECTIONS)}; got {self.projection!r}")
        if not (np.isfinite(self.focal) and self.focal > 0):
            raise InputError(f"focal must be a positive number (normalised by the larger image side); got {self.focal}")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise InputError(f"image size must be positive; got {self.width} × {self.height}")
        if not (np.isfinite(self.k1) and np.isfinite(self.k2)):
            raise InputError(f"k1, k2 must be finite; got {self.k1}, {self.k2}")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @classmethod
    def from_mapillary(cls, camera_parameters: Sequence[float], width: int, height: int,
                       projection: str = "perspective") -> RadialIntrinsics:
        """From Mapillary's ``camera_parameters`` ``[focal, k1, k2]`` (``[focal]`` alone: no distortion).

        >>> RadialIntrinsics.from_mapillary([0.8, -0.1, 0.02], 4000, 3000)
        RadialIntrinsics(focal=0.8, width=4000, height=3000, k1=-0.1, k2=0.02, projection='perspective')
        """
        p = [float(x) for x in camera_parameters]
        if not 1 <= len(p) <= 3:
            raise InputError(f"camera_parameters must be [focal, k1, k2]; got {list(camera_parameters)}")
        p += [0.0] * (3 - len(p))
        return cls(p[0], int(width), int(height), p[1], p[2], projection)

    @property
    def scale(self) -> int:
        return max(self.width, self.height)

    def with_size(self, width: int, height: int) -> RadialIntrinsics:
        """The same optics for the image decoded at another size (the normalised focal holds)."""
        return RadialIntrinsics(self.focal, width, height, self.k1, self.k2, self.projection)


@dataclass(frozen=True)
class PerspectiveCamera:
    """A perspective photo placed in the local frame (formulas in the module docstring).

    Attributes
    ----------
    position : (3,) float64
        Camera centre, local frame (metres).
    R_local_from_cam : (3, 3) float64
        As for panoramas (:func:`facadex.geometry.rotation.R_local_from_cam`), forward =
        the optical axis.
    intrinsics : RadialIntrinsics
    """

    position: np.ndarray
    R_local_from_cam: np.ndarray
    intrinsics: RadialIntrinsics
    _R_opt_from_local: np.ndarray = field(init=False, repr=False, compare=False)
    _r_max: float = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        pos = as_points(self.position, 3, "position").reshape(3)
        R = np.asarray(self.R_local_from_cam, dtype=np.float64)
        if R.shape != (3, 3):
            raise InputError(f"R_local_from_cam must be (3, 3); got {R.shape}")
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "R_local_from_cam", R)
        object.__setattr__(self, "_R_opt_from_local", _OPT_FROM_CAM @ R.T)
        object.__setattr__(self, "_r_max", distortion_limit(self.intrinsics.k1, self.intrinsics.k2))

    @classmethod
    def from_pose(cls, position, heading_deg: float, pitch_deg: float, roll_deg: float,
                  intrinsics: RadialIntrinsics) -> PerspectiveCamera:
        """From a position and the optical axis' grid heading, pitch and roll (degrees)."""
        return cls(np.asarray(position, float), R_local_from_cam(heading_deg, pitch_deg, roll_deg), intrinsics)

    @property
    def width(self) -> int:
        return self.intrinsics.width

    @property
    def height(self) -> int:
        return self.intrinsics.height

    def with_size(self, width: int, height: int) -> PerspectiveCamera:
        return PerspectiveCamera(self.position, self.R_local_from_cam, self.intrinsics.with_size(width, height))

    def project(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local-frame points → (col, row, depth along the optical axis).

        NaN pixels for points at or behind the camera and beyond the distortion's valid
        radius; pixels may lie outside the image (see :meth:`in_image`).
        """
        k = self.intrinsics
        pc = (as_points(points, 3, "points") - self.position) @ self._R_opt_from_local.T
        z = pc[..., 2]
        ok = z > 0
        safe = np.where(ok, z, 1.0)
        xn, yn = pc[..., 0] / safe, pc[..., 1] / safe
        r2 = xn * xn + yn * yn
        if k.projection == "fisheye":  # distort θ, then put the point at radius θ·d along (x, y)
            r = np.sqrt(r2)
            theta = np.arctan(r)
            t2 = theta * theta
            ok &= theta < self._r_max
            d = (1.0 + k.k1 * t2 + k.k2 * t2 * t2) * np.where(r > 0, theta / np.where(r > 0, r, 1.0), 1.0)
        else:
            ok &= r2 < self._r_max**2
            d = 1.0 + k.k1 * r2 + k.k2 * r2 * r2
        f = k.scale * k.focal * d
        col = np.where(ok, f * xn + (k.width - 1) / 2.0, np.nan)
        row = np.where(ok, f * yn + (k.height - 1) / 2.0, np.nan)
        return col, row, z

    def in_image(self, col, row) -> np.ndarray:
        """Pixels inside the image's area ``[-0.5, W − 0.5] × [-0.5, H − 0.5]`` (NaN → False)."""
        col, row = np.asarray(col, float), np.asarray(row, float)
        with np.errstate(invalid="ignore"):
            return (col >= -0.5) & (col <= self.width - 0.5) & (row >= -0.5) & (row <= self.height - 0.5)

    def pixel_to_ray(self, col, row) -> np.ndarray:
        """Pixels → unit ray directions in the local frame, ``(..., 3)``."""
        k = self.intrinsics
        f = k.scale * k.focal
        xd = (np.asarray(col, float) - (k.width - 1) / 2.0) / f
        yd = (np.asarray(row, float) - (k.height - 1) / 2.0) / f
        rd = np.hypot(xd, yd)
        r = undistort_radius(rd, k.k1, k.k2)
        if k.projection == "fisheye":  # r is the angle θ from the axis: tan θ on the z = 1 plane
            r = np.tan(np.minimum(r, 0.5 * np.pi - 1e-9))
        ratio = np.where(rd > 0, r / np.where(rd > 0, rd, 1.0), 1.0)
        d_opt = np.stack([xd * ratio, yd * ratio, np.ones_like(xd)], axis=-1)
        d = d_opt @ self._R_opt_from_local  # optical → local (the rotation's transpose on the last axis)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)
