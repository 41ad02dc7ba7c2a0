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

The ``brown`` model (OpenSfM's Brown–Conrady, Mapillary ``camera_type`` "brown",
``camera_parameters = [fx, fy, cx, cy, k1, k2, p1, p2, k3]``; :class:`BrownIntrinsics`) adds
a third radial term, tangential distortion and its own focal lengths and principal point,
all normalised by ``s`` with the principal point relative to the image centre::

    d  = 1 + k1 r² + k2 r⁴ + k3 r⁶
    xd = d · x_n + 2 p1 x_n y_n + p2 (r² + 2 x_n²)
    yd = d · y_n + p1 (r² + 2 y_n²) + 2 p2 x_n y_n
    col = s · (fx · xd + cx) + (W − 1) / 2,   row = s · (fy · yd + cy) + (H − 1) / 2

Its inverse is Newton's method on the two equations (the 2 × 2 Jacobian per pixel) from
``(x_n, y_n) = (xd, yd)``; points beyond the radius where the radial part folds back are
outside the image, as above.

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

#: Projections of :class:`RadialIntrinsics` (OpenSfM's names); :class:`BrownIntrinsics` is "brown".
PROJECTIONS = ("perspective", "fisheye")
BROWN = "brown"

__all__ = ["BROWN", "PROJECTIONS", "BrownIntrinsics", "Intrinsics", "PerspectiveCamera", "RadialIntrinsics",
           "brown_distort", "distortion_limit", "undistort_brown", "undistort_radius"]

#: optical (x right, y down, z forward) ← panorama cam frame (x right, y forward, z up)
_OPT_FROM_CAM = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def distortion_limit(k1: float, k2: float, k3: float = 0.0) -> float:
    """The normalised radius up to which ``r · (1 + k1 r² + k2 r⁴ + k3 r⁶)`` increases (inf if always).

    >>> distortion_limit(0.0, 0.0), round(distortion_limit(-0.3, 0.0), 4)
    (inf, 1.0541)
    """
    # d/dr [r + k1 r³ + k2 r⁵ + k3 r⁷] = 1 + 3 k1 t + 5 k2 t² + 7 k3 t³, t = r² (np.roots drops leading zeros)
    roots = np.roots([7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0])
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


def brown_distort(x, y, k1: float, k2: float, k3: float, p1: float, p2: float) -> tuple[np.ndarray, np.ndarray]:
    """Brown–Conrady distortion of normalised image coordinates (OpenSfM's ``brown``).

    >>> [float(v) for v in brown_distort(0.1, -0.2, 0.0, 0.0, 0.0, 0.0, 0.0)]
    [0.1, -0.2]
    """
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    r2 = x * x + y * y
    d = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return (d * x + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            d * y + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)


def undistort_brown(xd, yd, k1: float, k2: float, k3: float, p1: float, p2: float,
                    iterations: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Invert :func:`brown_distort` by Newton's method from ``(x, y) = (xd, yd)``."""
    xd, yd = np.asarray(xd, dtype=np.float64), np.asarray(yd, dtype=np.float64)
    x, y = xd.copy(), yd.copy()
    for _ in range(iterations):
        fx, fy = brown_distort(x, y, k1, k2, k3, p1, p2)
        fx, fy = fx - xd, fy - yd
        r2 = x * x + y * y
        d = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        g = 2.0 * k1 + r2 * (4.0 * k2 + 6.0 * k3 * r2)  # ∂d/∂x = g·x, ∂d/∂y = g·y
        a = d + g * x * x + 2.0 * p1 * y + 6.0 * p2 * x  # ∂xd/∂x
        b = g * x * y + 2.0 * p1 * x + 2.0 * p2 * y      # ∂xd/∂y = ∂yd/∂x
        c = d + g * y * y + 6.0 * p1 * y + 2.0 * p2 * x  # ∂yd/∂y
        det = a * c - b * b
        det = np.where(np.abs(det) > 1e-12, det, 1e-12)
        x, y = x - (c * fx - b * fy) / det, y - (a * fy - b * fx) / det
    return x, y


@dataclass(frozen=True)
class BrownIntrinsics:
    """OpenSfM's ``brown`` camera: focal lengths and principal point normalised by ``max(W, H)``.

    ``cx``, ``cy`` are the principal point's offset from the image centre (0 = centred);
    distortion ``k1, k2, k3`` (radial) and ``p1, p2`` (tangential), formulas in the module
    docstring.
    """

    fx: float
    fy: float
    width: int
    height: int
    cx: float = 0.0
    cy: float = 0.0
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0

    def __post_init__(self):
        if not all(np.isfinite(f) and f > 0 for f in (self.fx, self.fy)):
            raise InputError(f"fx, fy must be positive numbers (normalised by the larger image side); "
                             f"got {self.fx}, {self.fy}")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise InputError(f"image size must be positive; got {self.width} × {self.height}")
        if not all(np.isfinite(v) for v in (self.cx, self.cy, self.k1, self.k2, self.p1, self.p2, self.k3)):
            raise InputError("cx, cy, k1, k2, p1, p2, k3 must be finite")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @classmethod
    def from_mapillary(cls, camera_parameters: Sequence[float], width: int, height: int) -> BrownIntrinsics:
        """From ``camera_parameters`` ``[fx, fy, cx, cy, k1, k2, p1, p2, k3]`` (OpenSfM's order).

        >>> BrownIntrinsics.from_mapillary([0.8, 0.81, 0.01, -0.02, -0.1, 0.02, 0.001, 0.002, 0.0], 400, 300).fy
        0.81
        """
        p = [float(x) for x in camera_parameters]
        if len(p) != 9:
            raise InputError(f"brown camera_parameters must be [fx, fy, cx, cy, k1, k2, p1, p2, k3]; "
                             f"got {list(camera_parameters)}")
        fx, fy, cx, cy, k1, k2, p1, p2, k3 = p
        return cls(fx, fy, int(width), int(height), cx, cy, k1, k2, p1, p2, k3)

    @property
    def projection(self) -> str:
        return BROWN

    @property
    def focal(self) -> float:
        """The mean of ``fx`` and ``fy`` (for field-of-view and resolution estimates)."""
        return 0.5 * (self.fx + self.fy)

    @property
    def scale(self) -> int:
        return max(self.width, self.height)

    def with_size(self, width: int, height: int) -> BrownIntrinsics:
        """The same optics for the image decoded at another size (normalised values hold)."""
        return BrownIntrinsics(self.fx, self.fy, width, height, self.cx, self.cy, self.k1, self.k2, self.p1, self.p2,
                               self.k3)


#: A photo's camera: the radial (perspective / fisheye) or the Brown model.
Intrinsics = RadialIntrinsics | BrownIntrinsics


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
    intrinsics : RadialIntrinsics or BrownIntrinsics
    """

    position: np.ndarray
    R_local_from_cam: np.ndarray
    intrinsics: Intrinsics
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
        k = self.intrinsics
        object.__setattr__(self, "_r_max", distortion_limit(k.k1, k.k2, k.k3 if isinstance(k, BrownIntrinsics) else 0.0))

    @classmethod
    def from_pose(cls, position, heading_deg: float, pitch_deg: float, roll_deg: float,
                  intrinsics: Intrinsics) -> PerspectiveCamera:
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
        if isinstance(k, BrownIntrinsics):
            ok &= r2 < self._r_max**2
            xd, yd = brown_distort(xn, yn, k.k1, k.k2, k.k3, k.p1, k.p2)
            col = np.where(ok, k.scale * (k.fx * xd + k.cx) + (k.width - 1) / 2.0, np.nan)
            row = np.where(ok, k.scale * (k.fy * yd + k.cy) + (k.height - 1) / 2.0, np.nan)
            return col, row, z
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
        if isinstance(k, BrownIntrinsics):
            xb = ((np.asarray(col, float) - (k.width - 1) / 2.0) / k.scale - k.cx) / k.fx
            yb = ((np.asarray(row, float) - (k.height - 1) / 2.0) / k.scale - k.cy) / k.fy
            xn, yn = undistort_brown(xb, yb, k.k1, k.k2, k.k3, k.p1, k.p2)
            return self._to_local(np.stack([xn, yn, np.ones_like(xn)], axis=-1))
        f = k.scale * k.focal
        xd = (np.asarray(col, float) - (k.width - 1) / 2.0) / f
        yd = (np.asarray(row, float) - (k.height - 1) / 2.0) / f
        rd = np.hypot(xd, yd)
        r = undistort_radius(rd, k.k1, k.k2)
        if k.projection == "fisheye":  # r is the angle θ from the axis: tan θ on the z = 1 plane
            r = np.tan(np.minimum(r, 0.5 * np.pi - 1e-9))
        ratio = np.where(rd > 0, r / np.where(rd > 0, rd, 1.0), 1.0)
        return self._to_local(np.stack([xd * ratio, yd * ratio, np.ones_like(xd)], axis=-1))

    def _to_local(self, d_opt: np.ndarray) -> np.ndarray:
        """Optical-frame directions → unit directions in the local frame."""
        d = d_opt @ self._R_opt_from_local  # the rotation's transpose on the last axis
        return d / np.linalg.norm(d, axis=-1, keepdims=True)
