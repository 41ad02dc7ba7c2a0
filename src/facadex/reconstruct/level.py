"""How level a panorama is: the true vertical measured from its vertical edges.

A "levelled" panorama (north-centred, horizon straight: City of Amsterdam, Google) is
levelled by its capture system's inertial unit, to a few tenths of a degree. At street
distances that does not matter (0.2° at 10 m is 3 cm on a wall); at 70 m it is 0.25 m,
enough to move every rectified window off its true place. The image itself says how far
off it is: the vertical edges of buildings, lamp posts and sign poles are vertical lines in
the world, and in an equirectangular panorama a vertical line lies on a great circle
through the zenith. Each such edge fixes its great circle's normal ``n`` (the cross
product of the rays through its two ends), and the true up direction ``u`` (in the camera
frame) is perpendicular to all of them: ``n · u = 0``.

:func:`measure_tilt` finds the near-vertical line segments (OpenCV's LSD, searching at
:func:`detector_scale` of the image: :data:`LEVEL_SEARCH_SCALE`, never below
:data:`LEVEL_MIN_SEARCH_WIDTH` px across) in the band of elevations where buildings stand, refines each segment's lean to sub-pixel precision (the
peak of the horizontal gradient across it at nine points, a straight line through them:
LSD's own end points are quantised and bias a tilt of a few tenths of a degree towards
zero), and solves ``n · (tx, ty, 1) = 0`` for the tilt ``(tx, ty)`` by iteratively
reweighted least squares (segments weighed by their length², Cauchy weights: a leaning
pole or a tree trunk weighs almost nothing), with the standard error from the fit.

With the camera convention ``R_local_from_cam = Rz(−heading) · Rx(pitch) · Ry(roll)``
(docs/conventions.md) the camera-frame up vector is ``Rᵀ e_z = (−sin roll · cos pitch,
sin pitch, cos pitch cos roll)``, independent of the heading: ``pitch = asin(u_y)``,
``roll = atan2(−u_x, u_z)``.

What a tilt does to a façade at bearing ``φ`` (clockwise from north, in the camera frame)
and distance ``d``: its elevation in the image changes by ``−(u · h(φ))`` with
``h = (sin φ, cos φ, 0)``, so the rectified openings move by about ``d · tan(u · h)`` up the
wall when the tilt is ignored (:meth:`Tilt.wall_shift_m`).

**Use in the pipeline.** The pose fit of a panorama that serves façades far enough for an
unmeasured tilt to matter (:func:`level_worth_measuring`) and whose given pose does not
already fit the model's outline measures its levelling at :data:`LEVEL_WIDTH` px; a tilt
that differs from the table's pitch and roll by more than three standard errors
(:meth:`Tilt.differs_from`) is tried, and applied only where the model's held-out outline
confirms it (``facadex.reconstruct.pose.refine_pose(level=...)``). The rescue of a refused
pose fit measures it again at the fit's width (≈ 2000 px, so the detector searches at 0.8)
and levels the camera only where it is also
grossly off (:data:`facadex.reconstruct.pose.GROSS_TILT_DEG`) and the held-out outline
does not clearly contradict it (:data:`facadex.reconstruct.pose.LEVEL_VETO_PX`). The standard error is
the fit's: it does not hold the bias of leaning walls and poles, which on the shared
Amsterdam panoramas is as large as the tilts (000215: 0.64° at 4000 px, 0.56° at 8000 px,
and the outline does not confirm either).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from facadex.errors import ImageError, InputError
from facadex.geometry.rotation import R_local_from_cam
from facadex.geometry.spherical import pixel_to_vector

__all__ = ["LEVEL_ACCURACY_DEG", "LEVEL_MIN_SEARCH_WIDTH", "LEVEL_SEARCH_SCALE", "LEVEL_TOLERANCE_M", "LEVEL_WIDTH",
           "TILT_MIN_SIGMAS", "Tilt", "detector_scale", "level_worth_measuring", "measure_tilt"]


#: Width at which a panorama's levelling is measured for use: the tilt needs long edges in
#: pixels (at 2000 px the City of Amsterdam panoramas give 0.11-0.32°, 0.29° for one that
#: is 0.52-0.68° off at 4000-8000 px).
LEVEL_WIDTH = 4000
#: Scale at which the line detector looks for the vertical edges (OpenCV's LSD ``scale``;
#: its own default is 0.8), at most: see :data:`LEVEL_MIN_SEARCH_WIDTH` and
#: :func:`detector_scale`. It only finds them: each edge's lean is then measured at the
#: image's full resolution (sub-pixel), which is what the precision rests on — the shared
#: Amsterdam panoramas decoded at 8000 px give the same tilts within 0.07° searched at 0.8
#: or 0.4. At 4000 px, 0.6 halves the detector's cost (0.22 s CPU a panorama instead of
#: 0.42) and keeps the tilts as close to the 8000-px ones as 0.8 does (within 0.10°, 0.8:
#: 0.13°), with the same decisions (:meth:`Tilt.differs_from`) on those four panoramas and
#: the synthetic streets; 0.4 (a quarter of the cost) moves one of them 0.23° away.
LEVEL_SEARCH_SCALE = 0.6
#: Fewest pixels across at which the line detector searches (:func:`detector_scale`): the
#: shortest edge taken (``min_length_deg``, 2.5°) must stay about 11 px long in the
#: detector's image. Narrower, it loses the short edges: the shared panoramas at 2000 px
#: searched at 0.6 (1200 px) give 93-240 edges instead of 112-278 and put 000215 1.05° off
#: level (0.29° at 1600 px, 0.64° at 4000 px), past the pose rescue's gross limit on a pose
#: that is right. At 4000 px the rule gives :data:`LEVEL_SEARCH_SCALE` (2400 px across), at
#: 2000 px 0.8 (the rescue's measurement at the pose fit's width).
LEVEL_MIN_SEARCH_WIDTH = 1600
#: How level a "levelled" capture is assumed to be without a measurement (degrees): the
#: inertial units of street-level rigs, and what the shared panoramas measure (0.11-0.68°).
LEVEL_ACCURACY_DEG = 0.3
#: Movement of the openings on a wall (m) that an unmeasured tilt may cause before it is
#: worth measuring: well inside a window's frame.
LEVEL_TOLERANCE_M = 0.1
#: Standard errors by which a measured vertical must be off a camera's given pitch and roll
#: to be offered instead of them (:meth:`Tilt.differs_from`): the pipeline's measurement
#: and the pose rescue (:func:`facadex.reconstruct.pose.refine_pose`) both use it.
TILT_MIN_SIGMAS = 3.0


def detector_scale(width: int) -> float:
    """The line detector's scale for a panorama ``width`` pixels wide:
    :data:`LEVEL_SEARCH_SCALE`, raised so that it searches at least
    :data:`LEVEL_MIN_SEARCH_WIDTH` px across (1 at most).

    >>> detector_scale(4000), detector_scale(2000), detector_scale(1024)
    (0.6, 0.8, 1.0)
    """
    return float(min(1.0, max(LEVEL_SEARCH_SCALE, LEVEL_MIN_SEARCH_WIDTH / max(int(width), 1))))


def level_worth_measuring(distance_m: float, *, accuracy_deg: float = LEVEL_ACCURACY_DEG,
                          tolerance_m: float = LEVEL_TOLERANCE_M) -> bool:
    """Whether a tilt of ``accuracy_deg`` would move openings ``distance_m`` away by more
    than ``tolerance_m``: beyond about 19 m with the defaults. Nearer, the measurement costs
    more (a 4000-px decode and the line detector, ≈ 0.3 s CPU) than it can change.

    >>> level_worth_measuring(10.0), level_worth_measuring(73.0)
    (False, True)
    """
    return bool(distance_m * np.tan(np.radians(accuracy_deg)) > tolerance_m)


@dataclass(frozen=True)
class Tilt:
    """The true vertical of a panorama, measured from its vertical edges.

    Attributes
    ----------
    up_cam : (3,) float64
        The true up direction in the camera frame (unit).
    pitch_deg, roll_deg : float
        The camera's pitch and roll that make ``up_cam`` vertical (docs/conventions.md).
    se_deg : float
        Standard error of the tilt (the larger of its two components), degrees.
    n_edges : int
        Vertical edges that took part.
    width : int
        Width of the image it was measured on.
    """

    up_cam: np.ndarray
    pitch_deg: float
    roll_deg: float
    se_deg: float
    n_edges: int
    width: int

    @property
    def tilt_deg(self) -> float:
        """Angle between the camera's z axis and the true vertical."""
        return float(np.degrees(np.arccos(np.clip(self.up_cam[2], -1.0, 1.0))))

    def elevation_error_deg(self, bearing_cam_deg: float) -> float:
        """How much higher than level a thing at this bearing (camera frame, clockwise from
        the image's centre column) appears in the image, degrees."""
        b = np.radians(bearing_cam_deg)
        return float(-np.degrees(np.arcsin(np.clip(self.up_cam[0] * np.sin(b) + self.up_cam[1] * np.cos(b), -1, 1))))

    def wall_shift_m(self, bearing_cam_deg: float, distance_m: float) -> float:
        """How far up a wall at this bearing and distance its openings move when the tilt is
        ignored (metres; negative: down)."""
        return float(distance_m * np.tan(np.radians(self.elevation_error_deg(bearing_cam_deg))))

    def off_deg(self, pitch_deg: float, roll_deg: float) -> float:
        """Angle (degrees) between this true vertical and the one a camera's given pitch and
        roll imply."""
        given_up = R_local_from_cam(0.0, pitch_deg, roll_deg).T @ np.array([0.0, 0.0, 1.0])
        return float(np.degrees(np.arccos(np.clip(float(given_up @ self.up_cam), -1.0, 1.0))))

    def differs_from(self, pitch_deg: float, roll_deg: float, min_sigmas: float = TILT_MIN_SIGMAS) -> bool:
        """Whether the camera's given pitch and roll are off the measured true vertical by
        more than ``min_sigmas`` standard errors (:meth:`off_deg`): the measurement is then
        to be offered."""
        return bool(self.off_deg(pitch_deg, roll_deg) > min_sigmas * max(self.se_deg, 1e-6))

    def note(self, image_id: str) -> str:
        return (f"levelling of {image_id} from {self.n_edges} vertical edges: pitch {self.pitch_deg:+.2f}°, "
                f"roll {self.roll_deg:+.2f}° (tilt {self.tilt_deg:.2f}° ± {self.se_deg:.2f}°, at {self.width} px)")


def _vertical_segments(gray: np.ndarray, row0: int, width: int, min_length_px: float, max_slope: float,
                       n_samples: int = 9, radius: int = 3, search_scale: float = LEVEL_SEARCH_SCALE):
    """Great-circle normals ``(N, 3)`` and angular lengths ``(N,)`` of the near-vertical
    segments of ``gray`` (rows ``row0 …`` of a panorama ``width`` wide), found by LSD at
    ``search_scale`` (its end points come back in ``gray``'s pixels) and refined to
    sub-pixel at full resolution."""
    lines = cv2.createLineSegmentDetector(cv2.LSD_REFINE_STD, float(search_scale)).detect(gray)[0]
    if lines is None:
        return np.zeros((0, 3)), np.zeros(0)
    x1, y1, x2, y2 = np.asarray(lines, np.float64).reshape(-1, 4).T
    length = np.hypot(x2 - x1, y2 - y1)
    keep = (np.abs(x2 - x1) < max_slope * np.abs(y2 - y1)) & (length >= min_length_px)
    x1, y1, x2, y2 = x1[keep], y1[keep], x2[keep], y2[keep]
    if x1.size == 0:
        return np.zeros((0, 3)), np.zeros(0)
    gx = cv2.Sobel(cv2.GaussianBlur(gray.astype(np.float32), (0, 0), 0.8), cv2.CV_32F, 1, 0, ksize=3)
    s = np.linspace(0.1, 0.9, n_samples)
    ys = y1[:, None] + s[None] * (y2 - y1)[:, None]
    xs = x1[:, None] + s[None] * (x2 - x1)[:, None]
    off = np.arange(-radius, radius + 1, dtype=np.float32)
    n = xs.shape[0]
    mx = (xs[:, :, None] + off).astype(np.float32).reshape(n, -1)
    my = np.repeat(ys, off.size, axis=1).astype(np.float32)
    prof = np.abs(cv2.remap(gx, mx, my, cv2.INTER_LINEAR)).reshape(n, n_samples, -1)
    k = np.clip(np.argmax(prof, axis=2), 1, 2 * radius - 1)
    a, b, c = (np.take_along_axis(prof, (k + d)[..., None], 2)[..., 0] for d in (-1, 0, 1))
    den = a - 2.0 * b + c
    sub = np.where(den < 0, 0.5 * (a - c) / np.where(den < 0, den, -1.0), 0.0)
    xr = xs + (k - radius) + np.clip(sub, -0.5, 0.5)
    ym, xm = ys.mean(axis=1, keepdims=True), xr.mean(axis=1, keepdims=True)
    slope = ((ys - ym) * (xr - xm)).sum(axis=1) / np.maximum(((ys - ym) ** 2).sum(axis=1), 1e-9)
    straight = np.sqrt(((xr - xm - slope[:, None] * (ys - ym)) ** 2).mean(axis=1)) < 0.5  # one edge, not two
    top = xm[:, 0] + slope * (ys[:, 0] - ym[:, 0])
    bottom = xm[:, 0] + slope * (ys[:, -1] - ym[:, 0])
    d1 = pixel_to_vector(top[straight], ys[straight, 0] + row0, width)
    d2 = pixel_to_vector(bottom[straight], ys[straight, -1] + row0, width)
    nrm = np.cross(d1, d2)
    ang = np.linalg.norm(nrm, axis=1)
    return nrm / np.maximum(ang, 1e-12)[:, None], ang


def measure_tilt(image: np.ndarray, *, elevation_range_deg: tuple[float, float] = (-30.0, 60.0),
                 min_length_deg: float = 2.5, max_slope: float = 0.1, scale_deg: float = 0.3,
                 min_edges: int = 20, search_scale: float | None = None) -> Tilt | None:
    """The true vertical of an equirectangular panorama from its vertical edges.

    Parameters
    ----------
    image : (H, 2H, 3) or (H, 2H) uint8
        The panorama (RGB or grey). Precision grows with the width: about 0.03–0.05° of
        standard error at 4000 px on a street; at 2000 px few edges are long enough in
        pixels and the estimate is not to be trusted on real images (module docstring).
    elevation_range_deg : (float, float)
        Band of elevations searched (above the recording car, below the zenith's distortion).
    min_length_deg : float
        Shortest segment taken, degrees of arc.
    max_slope : float
        Largest lean (columns per row) of a segment taken as near-vertical.
    scale_deg : float
        Scale of the Cauchy weights, degrees of residual.
    min_edges : int
        Fewest vertical edges for an answer.
    search_scale : float, optional
        Scale (0, 1] at which the line detector searches for the edges; by default
        :func:`detector_scale` of the image's width (0.6 at 4000 px, 0.8 at 2000 px; 0.8 is
        OpenCV's own default, about twice the cost of 0.6).

    Returns
    -------
    Tilt or None
        None when fewer than ``min_edges`` vertical edges were found.

    Raises
    ------
    ImageError
        When ``image`` is not an equirectangular uint8 array.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or img.shape[1] != 2 * img.shape[0]:
        raise ImageError(f"panorama must be (H, 2H[, 3]) uint8; got {img.shape} {img.dtype}")
    if search_scale is None:
        search_scale = detector_scale(img.shape[1])
    if not 0.0 < search_scale <= 1.0:
        raise InputError(f"search_scale must lie in (0, 1]; got {search_scale}")
    width, height = img.shape[1], img.shape[0]
    lo, hi = elevation_range_deg
    row0, row1 = int((90.0 - hi) / 180.0 * height), int(np.ceil((90.0 - lo) / 180.0 * height))
    band = img[row0:row1]
    gray = cv2.cvtColor(band, cv2.COLOR_RGB2GRAY) if band.ndim == 3 else band
    nrm, ang = _vertical_segments(gray, row0, width, min_length_deg / 360.0 * width, max_slope,
                                  search_scale=search_scale)
    if nrm.shape[0] < min_edges:
        return None
    A, b = nrm[:, :2], nrm[:, 2]
    base = ang**2  # a segment's lean is known to (pixel noise / length): weigh by length²
    t = np.zeros(2)
    sigma = np.radians(scale_deg)
    for _ in range(10):
        r = A @ t + b
        wt = base / (1.0 + (r / sigma) ** 2)
        M = A.T @ (A * wt[:, None])
        t = np.linalg.solve(M, -A.T @ (wt * b))
    r = A @ t + b
    cov = np.sum(wt * r**2) / max(r.size - 2, 1) * np.linalg.inv(M)
    up = np.array([t[0], t[1], 1.0])
    up /= np.linalg.norm(up)
    return Tilt(up, float(np.degrees(np.arcsin(up[1]))), float(np.degrees(np.arctan2(-up[0], up[2]))),
                float(np.degrees(np.sqrt(np.max(np.diag(cov))))), int(r.size), int(width))
