"""The exact equirectangular (spherical) camera.

An equirectangular pixel is a ray; nothing needs to be estimated. Conventions (pinned by
tests, written out with formulas in docs/conventions.md):

* image array ``(H, W[, C])`` with ``W == 2 H``; pixel centres at integer ``(col, row)``,
  so ``col`` in ``[0, W)`` and ``row`` in ``[0, H)`` (continuous);
* azimuth ``az`` in radians, clockwise from the image's centre column,
  ``az = (col / W - 0.5) * 2π``, in ``[-π, π)``;
* elevation ``el`` in radians, up from the horizon, ``el = (0.5 - row / H) * π``, in
  ``(-π/2, π/2]``;
* camera-frame unit vector ``d = (cos el · sin az, cos el · cos az, sin el)``
  (x right, y forward, z up).

Every function is vectorised over leading axes; coordinates sit on the last axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from facadex.errors import GeometryError, InputError
from facadex.geometry.checks import as_points
from facadex.geometry.rotation import R_local_from_cam

TWO_PI = 2.0 * np.pi


def pixel_to_angles(col, row, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates → (azimuth, elevation) in radians, camera frame.

    ``height`` is ``width / 2``. Azimuth in [-π, π) for ``col`` in [0, W), elevation in
    (-π/2, π/2] for ``row`` in [0, H).

    >>> az, el = pixel_to_angles(4000, 2000, 8000)
    >>> float(az), float(el)
    (0.0, 0.0)
    """
    col = np.asarray(col, dtype=np.float64)
    row = np.asarray(row, dtype=np.float64)
    height = width / 2.0
    return (col / width - 0.5) * TWO_PI, (0.5 - row / height) * np.pi


def angles_to_pixel(az, el, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(azimuth, elevation) in radians → continuous pixel coordinates (col, row).

    Azimuth is wrapped so that ``col`` lies in [0, W).

    >>> col, row = angles_to_pixel(np.pi / 2, 0.0, 8000)
    >>> float(col), float(row)
    (6000.0, 2000.0)
    """
    az = np.asarray(az, dtype=np.float64)
    el = np.asarray(el, dtype=np.float64)
    height = width / 2.0
    col = np.mod(az / TWO_PI + 0.5, 1.0) * width
    row = (0.5 - el / np.pi) * height
    return col, row


def angles_to_vector(az, el) -> np.ndarray:
    """(azimuth, elevation) → unit vectors in the camera frame, shape ``(..., 3)``."""
    az = np.asarray(az, dtype=np.float64)
    el = np.asarray(el, dtype=np.float64)
    ce = np.cos(el)
    return np.stack([ce * np.sin(az), ce * np.cos(az), np.sin(el)], axis=-1)


def vector_to_angles(d) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame vectors (any length > 0) → (azimuth, elevation) in radians."""
    d = as_points(d, 3, "d")
    norm = np.linalg.norm(d, axis=-1)
    if np.any(norm == 0):
        raise GeometryError("a zero-length direction has no azimuth or elevation")
    az = np.arctan2(d[..., 0], d[..., 1])
    el = np.arcsin(np.clip(d[..., 2] / norm, -1.0, 1.0))
    return az, el


def pixel_to_vector(col, row, width: int) -> np.ndarray:
    """Pixel coordinates → unit vectors in the camera frame, ``(..., 3)``."""
    return angles_to_vector(*pixel_to_angles(col, row, width))


def vector_to_pixel(d, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame vectors → continuous pixel coordinates (col, row)."""
    return angles_to_pixel(*vector_to_angles(d), width)


@dataclass(frozen=True)
class SphericalCamera:
    """An equirectangular panorama placed in the local frame.

    Attributes
    ----------
    position : (3,) float64
        Camera centre in the local frame (metres).
    R_local_from_cam : (3, 3) float64
        Orientation, see :func:`facadex.geometry.rotation.R_local_from_cam`.
    width : int
        Image width in pixels (height is ``width // 2``).
    """

    position: np.ndarray
    R_local_from_cam: np.ndarray
    width: int
    _R_cam_from_local: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        pos = as_points(self.position, 3, "position").reshape(3)
        R = np.asarray(self.R_local_from_cam, dtype=np.float64)
        if R.shape != (3, 3):
            raise InputError(f"R_local_from_cam must be (3, 3); got {R.shape}")
        if int(self.width) <= 0 or int(self.width) % 2:
            raise InputError(f"panorama width must be a positive even number; got {self.width}")
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "R_local_from_cam", R)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "_R_cam_from_local", R.T.copy())

    @classmethod
    def from_pose(cls, position, heading_deg: float, pitch_deg: float, roll_deg: float, width: int):
        """Build from a position and heading/pitch/roll in degrees (grid heading)."""
        return cls(np.asarray(position, float), R_local_from_cam(heading_deg, pitch_deg, roll_deg), width)

    @property
    def height(self) -> int:
        return self.width // 2

    def with_width(self, width: int) -> SphericalCamera:
        """The same camera for an image decoded at another resolution."""
        return SphericalCamera(self.position, self.R_local_from_cam, width)

    def pixel_to_ray(self, col, row) -> np.ndarray:
        """Pixels → unit ray directions in the local frame, ``(..., 3)``."""
        return pixel_to_vector(col, row, self.width) @ self.R_local_from_cam.T

    def project(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local-frame points → (col, row, range_m).

        Every point has an image position (the sphere sees all directions); the range
        tells how far it is, 0 for the camera centre itself (whose pixel is undefined
        and returned as NaN).
        """
        p = as_points(points, 3, "points")
        d = (p - self.position) @ self._R_cam_from_local.T
        x, y, z = d[..., 0], d[..., 1], d[..., 2]
        # the same sums as np.linalg.norm(d, axis=-1) in the same order, without numpy's
        # slow reduction over a length-3 axis (rectification projects ~10⁵ points a view)
        rng = np.sqrt(x * x + y * y + z * z)
        centre = rng == 0
        if centre.any():
            x, y, z = np.where(centre, 0.0, x), np.where(centre, 1.0, y), np.where(centre, 0.0, z)
            norm = np.where(centre, 1.0, rng)
        else:
            norm = rng
        # vector_to_pixel, with the range computed once
        col, row = angles_to_pixel(np.arctan2(x, y), np.arcsin(np.clip(z / norm, -1.0, 1.0)), self.width)
        if centre.any():
            col = np.where(centre, np.nan, col)
            row = np.where(centre, np.nan, row)
        return col, row, rng

    def project_columns(self, base, axes, v, *, around: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`project` of the grid of points ``base[j] + v[i] · axes[j]``, ``(len(v), len(base))``.

        A rectified façade is such a grid: each column a vertical line of its wall (``base``
        its point at ``v = 0``, ``axes`` its up direction). The points are taken into the
        camera frame per column (``(base − C) Rᵀ`` and ``axes Rᵀ``, then ``+ v ·`` per
        pixel) instead of per pixel; where the columns' axes are vertical in the camera
        frame too (a level camera, upright walls), each column's azimuth and horizontal
        range are computed once. The same values as :meth:`project` of the points to within
        rounding (1e-9 px and m; tested).

        Parameters
        ----------
        base, axes : (W, 3)
            Per column: a point (local frame) and a direction.
        v : (H,)
            Offsets along ``axes``.
        around : float, optional
            Unwrap ``col`` to within half a width of this column
            (``around + ((col − around + W/2) mod W) − W/2``: a façade seen across the
            panorama's seam keeps continuous columns); None: ``col`` in ``[0, W)``.

        Returns
        -------
        (col, row, range_m) : (H, W) float64 each, as :meth:`project`.

        Raises
        ------
        InputError
            When ``base`` and ``axes`` differ in shape or ``v`` is not 1-D.
        GeometryError
            When a grid point is the camera centre (its pixel is undefined).
        """
        base = as_points(base, 3, "base").reshape(-1, 3)
        axes = as_points(axes, 3, "axes").reshape(-1, 3)
        v = np.asarray(v, dtype=np.float64)
        if base.shape != axes.shape or v.ndim != 1:
            raise InputError(f"project_columns needs one axis per base point and a 1-D v; got base {base.shape}, "
                                f"axes {axes.shape}, v {v.shape}")
        v = v.reshape(-1, 1)
        a = (base - self.position) @ self._R_cam_from_local.T  # (W, 3), camera frame
        b = axes @ self._R_cam_from_local.T
        z = a[:, 2] + v * b[:, 2]
        if not (b[:, 0].any() or b[:, 1].any()):  # x and y constant down each column
            rng = np.sqrt((a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1]) + z * z)
            col, _ = angles_to_pixel(np.arctan2(a[:, 0], a[:, 1]), 0.0, self.width)
            col = np.repeat(self._unwrapped(col, around)[None, :], z.shape[0], axis=0)
        else:
            x = a[:, 0] + v * b[:, 0]
            y = a[:, 1] + v * b[:, 1]
            rng = np.sqrt(x * x + y * y + z * z)
            col = self._unwrapped(angles_to_pixel(np.arctan2(x, y), 0.0, self.width)[0], around)
        if np.any(rng == 0):
            raise GeometryError("a grid point lies at the camera centre: it has no pixel")
        _, row = angles_to_pixel(0.0, np.arcsin(np.clip(z / rng, -1.0, 1.0)), self.width)
        return col, row, rng

    def _unwrapped(self, col: np.ndarray, around: float | None) -> np.ndarray:
        if around is None:
            return col
        half = self.width / 2.0
        return around + np.mod(col - around + half, self.width) - half
