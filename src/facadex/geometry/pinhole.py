"""A perspective (pinhole) camera, for perspective crops and the paper's baseline.

facadex itself never needs a pinhole model: an equirectangular pixel is already a ray
(:mod:`facadex.geometry.spherical`). The pinhole camera exists for the *reference method*
(Ma et al.), which crops a perspective view out of the panorama and estimates ``K, R, t``
for it, and for FRDS, which re-projects openings into such a view.

Conventions (OpenCV's, and the paper's Eq. 1):

* camera frame: x right, y down, z forward (the optical axis);
* ``x_cam = R_cam_from_local · X_local + t``;
* pixel ``(x, y) = (col, row)``, pixel centres at integers, so an image of ``W × H`` pixels
  spans ``[-0.5, W - 0.5] × [-0.5, H - 0.5]``::

      x = fx · X_c / Z_c + cx,        y = fy · Y_c / Z_c + cy

* the camera centre in the local frame is ``C = -R_cam_from_localᵀ · t``.

Every function is vectorised over leading axes; coordinates sit on the last axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from facadex.errors import GeometryError, InputError
from facadex.geometry.checks import as_points

UP = np.array([0.0, 0.0, 1.0])


def intrinsics(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """The intrinsic matrix ``K`` (no skew).

    >>> intrinsics(100.0, 100.0, 511.5, 383.5)[0].tolist()
    [100.0, 0.0, 511.5]
    """
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)


def look_at_rotation(forward, up=UP) -> np.ndarray:
    """``R_cam_from_local`` of a camera looking along ``forward`` with no roll.

    The camera's x axis is horizontal (``forward × up``, to the right), y points down in
    the vertical plane through the optical axis, z is ``forward``.

    Parameters
    ----------
    forward : (3,) array
        Viewing direction in the local frame (any length > 0).
    up : (3,) array
        World up (default +z).

    Returns
    -------
    (3, 3) float64, rows = camera axes in the local frame.

    Raises
    ------
    GeometryError
        If ``forward`` is zero or parallel to ``up`` (roll is then undefined).

    Examples
    --------
    >>> R = look_at_rotation([0.0, 1.0, 0.0])      # looking north, level
    >>> R.tolist()
    [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
    """
    f = as_points(forward, 3, "forward").reshape(3)
    up = as_points(up, 3, "up").reshape(3)
    nf = np.linalg.norm(f)
    if nf == 0:
        raise GeometryError("a zero viewing direction has no camera orientation")
    z = f / nf
    x = np.cross(z, up)
    nx = np.linalg.norm(x)
    if nx < 1e-12:
        raise GeometryError("viewing direction is parallel to up: roll is undefined")
    x = x / nx
    y = np.cross(z, x)
    return np.stack([x, y, z])


def intersect_rays_plane(origin, directions, plane_point, plane_normal, *, eps: float = 1e-12) -> np.ndarray:
    """Points where rays meet a plane, refusing rays that cannot meet it.

    Parameters
    ----------
    origin : (3,) or (..., 3)
        Ray origins (local frame).
    directions : (..., 3)
        Ray directions (any length > 0).
    plane_point, plane_normal : (3,)
        A point on the plane and its normal (any length > 0).
    eps : float
        A ray whose unit direction has ``|d · n̂| <= eps`` counts as parallel.

    Returns
    -------
    (..., 3) float64 points.

    Raises
    ------
    GeometryError
        If any ray is parallel to the plane, or meets it behind its origin (or at it).
        No silent fallback: the message says how many rays failed.

    Examples
    --------
    >>> intersect_rays_plane([0, 0, 0], [[0, 1, 0.5]], [0, 10, 0], [0, -1, 0]).tolist()
    [[0.0, 10.0, 5.0]]
    """
    o = as_points(origin, 3, "origin")
    d = as_points(directions, 3, "directions")
    p0 = as_points(plane_point, 3, "plane_point").reshape(3)
    n = as_points(plane_normal, 3, "plane_normal").reshape(3)
    nn = np.linalg.norm(n)
    if nn == 0:
        raise GeometryError("plane normal has zero length")
    n = n / nn
    dn = np.linalg.norm(d, axis=-1)
    if np.any(dn == 0):
        raise GeometryError(f"{int(np.sum(dn == 0))} ray(s) have a zero direction")
    denom = d @ n
    parallel = np.abs(denom) <= eps * dn
    if np.any(parallel):
        raise GeometryError(f"{int(np.sum(parallel))} ray(s) run parallel to the plane and never meet it")
    s = ((p0 - o) @ n) / denom
    behind = ~(s > 0)
    if np.any(behind):
        raise GeometryError(f"{int(np.sum(behind))} ray(s) point away from the plane (it lies behind the camera)")
    return o + s[..., None] * d


@dataclass(frozen=True)
class PinholeCamera:
    """A perspective camera placed in the local frame (see the module docstring).

    Attributes
    ----------
    K : (3, 3) float64
        Intrinsics ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``.
    R_cam_from_local : (3, 3) float64
        Orthonormal rotation, determinant +1.
    t : (3,) float64
        Translation, ``x_cam = R · X + t``.
    width, height : int
        Image size in pixels.
    """

    K: np.ndarray
    R_cam_from_local: np.ndarray
    t: np.ndarray
    width: int
    height: int
    _K_inv: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        K = np.asarray(self.K, dtype=np.float64)
        R = np.asarray(self.R_cam_from_local, dtype=np.float64)
        t = as_points(self.t, 3, "t").reshape(3)
        if K.shape != (3, 3) or R.shape != (3, 3):
            raise InputError(f"K and R_cam_from_local must be (3, 3); got {K.shape} and {R.shape}")
        if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0 or K[0, 0] == 0 or K[1, 1] == 0:
            raise InputError(f"K must be upper triangular with K[2] = (0, 0, 1) and fx, fy != 0; got {K.tolist()}")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise InputError("R_cam_from_local must be a rotation (orthonormal, det +1)")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise InputError(f"image size must be positive; got {self.width} × {self.height}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "R_cam_from_local", R)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "_K_inv", np.linalg.inv(K))

    @classmethod
    def from_center(cls, K, R_cam_from_local, center, width: int, height: int) -> PinholeCamera:
        """Build from the camera centre ``C`` instead of ``t`` (``t = -R · C``)."""
        R = np.asarray(R_cam_from_local, dtype=np.float64)
        C = as_points(center, 3, "center").reshape(3)
        return cls(K, R, -R @ C, width, height)

    @property
    def center(self) -> np.ndarray:
        """Camera centre in the local frame, ``(3,)``."""
        return -self.R_cam_from_local.T @ self.t

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``, as an image array's first two axes."""
        return self.height, self.width

    def to_cam(self, points) -> np.ndarray:
        """Local-frame points → camera-frame points, ``(..., 3)``."""
        return as_points(points, 3, "points") @ self.R_cam_from_local.T + self.t

    def project(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Local-frame points → (pixels ``(..., 2)`` as (x=col, y=row), depth ``Z_c``).

        Points at or behind the camera (``Z_c <= 0``) get NaN pixels; the depth says which.
        """
        pc = self.to_cam(points)
        z = pc[..., 2]
        safe = np.where(z > 0, z, 1.0)
        h = pc @ self.K.T
        xy = h[..., :2] / safe[..., None]
        xy = np.where((z > 0)[..., None], xy, np.nan)
        return xy, z

    def pixel_to_ray(self, xy) -> np.ndarray:
        """Pixels ``(x=col, y=row)`` → unit ray directions in the local frame, ``(..., 3)``.

        Rays start at :attr:`center`.
        """
        xy = as_points(xy, 2, "xy")
        h = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        d_cam = h @ self._K_inv.T
        d = d_cam @ self.R_cam_from_local  # = (Rᵀ d_cam) on the last axis
        return d / np.linalg.norm(d, axis=-1, keepdims=True)
