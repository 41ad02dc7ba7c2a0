"""The reference method's camera (Ma et al.), kept as a baseline.

The paper crops a perspective view of the façade out of the panorama and then *estimates*
a pinhole camera ``K, R, t`` for that crop from three assumptions (Section 3.3.2):

1. ``R`` comes from the target façade's normal: the optical axis ``Z_C`` looks into the
   façade, level, no roll (``R = R_x · R_y · R_z`` with the angle β of the normal, Fig. 5);
2. the crop's centre pixel ``(c_x, c_y)`` is the façade's centre → ``t`` (Eq. 3), with an
   initial ``f_x = f_y = 100`` that cancels out (Section 4.1);
3. the crop's bottom-left corner ``(u_1, v_1)`` is the façade's bottom-left corner →
   ``f_x = (u_1 - c_x) / X_C1``, ``f_y = (v_1 - c_y) / Y_C1`` (Eq. 4).

Detected corners are then back-projected with Eq. 2. Because Eq. 3 gives
``K⁻¹ (c_x, c_y, 1)ᵀ = (0, 0, 1)ᵀ``, the façade centre sits at depth 1 in the camera frame;
with ``R`` from the normal the whole façade plane is the plane ``Z_C = 1``, so Eq. 2 is
exactly "intersect the pixel's ray with the façade plane" for a pinhole 1 m in front of the
façade centre whose focal length is the crop's pixels per metre. Every reading of the paper
that this module makes is listed, with quotes, in docs/paper-baseline.md.

The module provides

* :func:`frame_facade` / :func:`perspective_crop`: the crop "as a person would" frame it,
  with its TRUE virtual camera (which the paper never knows);
* :func:`estimate_paper_camera`: ``K, R, t`` exactly as the paper estimates them, reading
  only the crop's size, the façade and (for ``rotation="view"``) the panorama position;
* :func:`backproject`, :func:`openings_from_crop`: crop pixels → façade ``(u, v)`` through
  either camera, so the difference shows what the paper's assumptions cost;
* :func:`reconstruct_with_paper_camera`: crop → detector → openings, the whole baseline;
* :func:`corner_error_study`: that difference on a synthetic wall over distances and angles.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from facadex.citymodel.facade import Facade, FacadeSegment
from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.detect.base import Detection
from facadex.errors import GeometryError, ImageError, InputError
from facadex.geometry.checks import as_points
from facadex.geometry.pinhole import PinholeCamera, intersect_rays_plane, intrinsics, look_at_rotation
from facadex.geometry.polygon import fill_polygons
from facadex.geometry.rotation import rot_x, rot_z
from facadex.geometry.spherical import SphericalCamera, angles_to_pixel

Rotation = Literal["normal", "view"]
F_INIT_PAPER = 100.0  # "Initial values of f_x and f_y in intrinsic matrix K in Eq. (3) is 100"


# --------------------------------------------------------------------------------------
# The perspective crop
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PerspectiveCrop:
    """A perspective view of one façade cut out of a panorama.

    Attributes
    ----------
    image : (H, W, 3) uint8
        RGB.
    valid : (H, W) bool
        True where the sample came from a usable panorama pixel (all True when no
        panorama validity mask was given).
    facade_mask : (H, W) bool
        True inside the façade's projected outline.
    camera : PinholeCamera
        The TRUE virtual camera: centre = the panorama centre, looking at the façade
        centre, no roll. The paper does not know it; tests and FRDS do.
    facade_id : str
    panorama_id : str or None
    """

    image: np.ndarray
    valid: np.ndarray
    facade_mask: np.ndarray
    camera: PinholeCamera
    facade_id: str
    panorama_id: str | None = None

    def __post_init__(self):
        if not isinstance(self.camera, PinholeCamera):
            raise InputError(f"camera must be a PinholeCamera; got {type(self.camera).__name__}")
        hw = self.camera.shape
        img, valid, fm = np.asarray(self.image), np.asarray(self.valid), np.asarray(self.facade_mask)
        if img.shape != (*hw, 3) or valid.shape != hw or fm.shape != hw:
            raise InputError(
                f"crop arrays must match the camera's {hw}: image {img.shape}, valid {valid.shape}, "
                f"facade_mask {fm.shape}"
            )

    @property
    def K(self) -> np.ndarray:
        return self.camera.K

    @property
    def R_cam_from_local(self) -> np.ndarray:
        return self.camera.R_cam_from_local

    @property
    def position(self) -> np.ndarray:
        """The panorama centre (= the virtual camera's centre), local frame."""
        return self.camera.center

    @property
    def width(self) -> int:
        return self.camera.width

    @property
    def height(self) -> int:
        return self.camera.height

    @property
    def shape(self) -> tuple[int, int]:
        return self.camera.shape


def densify_uv(polygon_uv, step_m: float) -> np.ndarray:
    """Insert points along each edge of a closed (u, v) polygon, at most ``step_m`` apart.

    Needed where straight (u, v) edges do not stay straight in the image (a chained
    façade; an equirectangular panorama).

    >>> densify_uv([[0, 0], [1, 0], [1, 1]], 0.5).shape
    (7, 2)
    """
    p = as_points(polygon_uv, 2, "polygon_uv")
    if p.ndim != 2 or len(p) < 2:
        raise InputError(f"polygon_uv must be (N>=2, 2); got {p.shape}")
    if not step_m > 0:
        raise InputError(f"step_m must be > 0; got {step_m}")
    q = np.roll(p, -1, axis=0)
    n = np.maximum(1, np.ceil(np.linalg.norm(q - p, axis=1) / step_m).astype(int))
    edge = np.repeat(np.arange(len(p)), n)
    frac = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    frac = frac / np.repeat(n, n)
    return p[edge] + frac[:, None] * (q[edge] - p[edge])


def _outline_local(facade: Facade, step_m: float = 0.25) -> np.ndarray:
    poly = facade.polygon_uv if facade.is_planar else densify_uv(facade.polygon_uv, step_m)
    return facade.to_local(poly)


Framing = Literal["centred", "tight"]


def frame_facade(
    camera: SphericalCamera,
    facade: Facade,
    *,
    margin: float = 0.05,
    fov_max_deg: float = 120.0,
    out_width: int = 1024,
    framing: Framing = "centred",
    max_side: int = 4096,
) -> PinholeCamera:
    """The virtual pinhole camera of a crop that frames ``facade`` "as a person would".

    The camera sits at the panorama centre and looks at the façade's centre
    (:attr:`Facade.centroid_local`: yaw and pitch toward it, roll 0); pixels are square.
    Let ``(x_n, y_n) = (X_c / Z_c, Y_c / Z_c)`` over the façade's outline.

    * ``framing="centred"`` (default): the principal point is the image centre, so the
      façade centre lands exactly on the crop's centre pixel; the half field of view on
      each axis is ``max |x_n|`` (resp. ``max |y_n|``) times ``1 + margin``.
    * ``framing="tight"``: the crop is the bounding box of the projected façade, grown by
      ``margin`` of its half-size on each side (the box a person would draw around the
      façade in a view aimed at it); the principal point is then off the crop centre, and
      at oblique views the crop centre is no longer the façade centre.

    The width is ``out_width``; the height follows from the aspect, ``H = max(1,
    round(W · extent_y / extent_x))``, so the bottom edge sits within half a pixel of the
    extent. Where that height would exceed ``max_side`` (a tall, narrow façade), the
    width shrinks instead so that ``H <= max_side``.

    A chained (curved) façade is framed by its densified 3D outline; only
    :func:`estimate_paper_camera` and :func:`backproject` need a plane.

    Raises
    ------
    GeometryError
        The camera is behind the façade (on its inner side), part of the façade lies behind
        the camera, or the view needs more than ``fov_max_deg`` on either axis.
    """
    if not margin >= 0:
        raise InputError(f"margin must be >= 0; got {margin}")
    if not 0 < fov_max_deg < 180:
        raise InputError(f"fov_max_deg must be in (0, 180); got {fov_max_deg}")
    if int(out_width) < 2 or int(max_side) < 2:
        raise InputError(f"out_width and max_side must be >= 2; got {out_width}, {max_side}")
    if framing not in ("centred", "tight"):
        raise InputError(f"framing must be 'centred' or 'tight'; got {framing!r}")
    W = int(out_width)
    C = camera.position
    centre = facade.centroid_local
    n_c = facade.normal_at(np.mean(facade.u_range))
    if float((C - centre) @ n_c) <= 0:
        raise GeometryError(f"panorama is behind façade {facade.facade_id} (on its inner side)")
    R = look_at_rotation(centre - C)
    pc = (_outline_local(facade) - C) @ R.T
    if np.any(pc[:, 2] <= 1e-9):
        raise GeometryError(f"part of façade {facade.facade_id} lies behind the panorama's viewing plane")
    xn, yn = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    if framing == "centred":
        a_x, a_y = float(np.max(np.abs(xn))), float(np.max(np.abs(yn)))
        lo = np.array([-a_x, -a_y]) * (1.0 + margin)
        hi = -lo
    else:
        lo0, hi0 = np.array([xn.min(), yn.min()]), np.array([xn.max(), yn.max()])
        mid, half = (lo0 + hi0) / 2, (hi0 - lo0) / 2 * (1.0 + margin)
        lo, hi = mid - half, mid + half
    ext = hi - lo
    if np.any(ext <= 0):
        raise GeometryError(f"façade {facade.facade_id} projects to a line: nothing to frame")
    fov = np.degrees(np.arctan(hi) - np.arctan(lo))
    if fov.max() > fov_max_deg:
        raise GeometryError(
            f"framing façade {facade.facade_id} needs a {fov[0]:.0f}° × {fov[1]:.0f}° view, "
            f"more than fov_max_deg = {fov_max_deg:g}°"
        )
    if W * ext[1] / ext[0] > max_side:
        W = max(2, int(np.floor(max_side * ext[0] / ext[1])))
    H = max(1, int(round(W * ext[1] / ext[0])))
    f = W / ext[0]
    # pixel x = f · x_n + c_x, with the crop's left edge (x = -0.5) at x_n = lo[0]
    cx, cy = -0.5 - f * lo[0], -0.5 - f * lo[1]
    if framing == "centred":
        cx, cy = (W - 1) / 2.0, (H - 1) / 2.0  # exact centre (lo[1] = -H/2f up to rounding)
    K = intrinsics(f, f, cx, cy)
    return PinholeCamera.from_center(K, R, C, W, H)


def _check_panorama(image: np.ndarray) -> None:
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        got = getattr(image, "shape", type(image).__name__), getattr(image, "dtype", None)
        raise ImageError(f"panorama must be an (H, W, 3) uint8 RGB array; got {got}")
    if image.shape[1] != 2 * image.shape[0]:
        raise ImageError(f"an equirectangular panorama has W = 2 H; got {image.shape[:2]}")


def perspective_crop(
    panorama_image: np.ndarray,
    camera: SphericalCamera,
    facade: Facade,
    *,
    margin: float = 0.05,
    fov_max_deg: float = 120.0,
    out_width: int = 1024,
    framing: Framing = "centred",
    max_side: int = 4096,
    panorama_valid: np.ndarray | None = None,
    panorama_id: str | None = None,
) -> PerspectiveCrop:
    """Cut a perspective view of ``facade`` out of an equirectangular panorama.

    The view is :func:`frame_facade`'s camera; every crop pixel's ray is mapped to the
    panorama through the exact spherical camera and sampled with one bilinear
    ``cv2.remap`` (wrapping across the panorama's left/right seam).

    Parameters
    ----------
    panorama_image : (Hp, Wp, 3) uint8 RGB, ``Wp == 2 Hp``
        The panorama, decoded at any resolution (``camera`` is rescaled to it).
    camera : SphericalCamera
    facade : Facade
    margin, fov_max_deg, out_width, framing, max_side
        See :func:`frame_facade`.
    panorama_valid : (Hp, Wp) bool, optional
        Usable panorama pixels (e.g. False on the car mask); sampled nearest.
    panorama_id : str, optional
        Kept on the crop for provenance.

    Returns
    -------
    PerspectiveCrop
    """
    _check_panorama(panorama_image)
    Hp, Wp = panorama_image.shape[:2]
    cam = camera if camera.width == Wp else camera.with_width(Wp)
    pin = frame_facade(
        cam, facade, margin=margin, fov_max_deg=fov_max_deg, out_width=out_width, framing=framing, max_side=max_side
    )
    # crop pixel (x, y, 1) → panorama-camera direction in one 3 × 3 product (not unit length:
    # azimuth and elevation do not need it): d = R_pano_cam_from_local · R_pinᵀ · K⁻¹ · (x, y, 1)
    M = cam.R_local_from_cam.T @ pin.R_cam_from_local.T @ np.linalg.inv(pin.K)
    xs = np.arange(pin.width, dtype=np.float64)
    ys = np.arange(pin.height, dtype=np.float64)[:, None]
    dx = M[0, 0] * xs + M[0, 1] * ys + M[0, 2]
    dy = M[1, 0] * xs + M[1, 1] * ys + M[1, 2]
    dz = M[2, 0] * xs + M[2, 1] * ys + M[2, 2]
    az = np.arctan2(dx, dy)
    el = np.arctan2(dz, np.hypot(dx, dy))
    col, row = angles_to_pixel(az, el, Wp)
    map_x = col.astype(np.float32)
    map_y = np.clip(row, 0.0, Hp - 1.0).astype(np.float32)
    image = cv2.remap(panorama_image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    if panorama_valid is None:
        valid = np.ones(pin.shape, dtype=bool)
    else:
        pv = np.asarray(panorama_valid)
        if pv.shape != (Hp, Wp):
            raise InputError(f"panorama_valid must be {(Hp, Wp)}; got {pv.shape}")
        valid = cv2.remap(pv.astype(np.uint8), map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_WRAP) > 0
    xy, _ = pin.project(_outline_local(facade))
    facade_mask = fill_polygons([xy], pin.shape)
    return PerspectiveCrop(image, valid, facade_mask, pin, facade.facade_id, panorama_id)


# --------------------------------------------------------------------------------------
# The paper's estimated camera
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PaperCamera:
    """``K, R, t`` estimated as Ma et al. do (Section 3.3.2, Eq. 3–4).

    Attributes
    ----------
    camera : PinholeCamera
        The estimated camera; its centre is 1 m in front of the façade centre along the
        optical axis (a consequence of Eq. 3, see the module docstring).
    rotation : {"normal", "view"}
        Which direction gave ``R`` (see :func:`estimate_paper_camera`).
    beta_rad : float
        The paper's β: counter-clockwise angle from ``+Y_w`` to the horizontal direction
        the rotation was built from (the façade normal, or the view vector).
    f_init : float
        The initial focal length used in Eq. 3 (it cancels out).
    center_local, corner_local : (3,) float64
        ``(X_w0, Y_w0, Z_w0)``, the façade centre, and ``(X_w1, Y_w1, Z_w1)``, its
        bottom-left corner, both in the local frame.
    center_px, corner_px : (2,) float64
        ``(c_x, c_y)`` and ``(u_1, v_1)`` in crop pixels.
    """

    camera: PinholeCamera
    rotation: Rotation
    beta_rad: float
    f_init: float
    center_local: np.ndarray
    corner_local: np.ndarray
    center_px: np.ndarray
    corner_px: np.ndarray

    @property
    def K(self) -> np.ndarray:
        return self.camera.K

    @property
    def R(self) -> np.ndarray:
        return self.camera.R_cam_from_local

    @property
    def t(self) -> np.ndarray:
        return self.camera.t


def paper_rotation(beta_rad: float) -> np.ndarray:
    """The paper's ``R = R_x · R_y · R_z`` for a horizontal direction at angle β.

    ``R_z`` turns the world about ``Z_w`` so that the direction (at β counter-clockwise
    from ``+Y_w``) points to ``-Y_w``; ``R_y`` is the identity (no roll); ``R_x`` is the
    90° turn about ``X_C`` that the paper describes ("After rotating CCS 90°
    counter-clockwise around the X_C axis"). The camera then looks along the *opposite*
    of that direction (``Z_C`` into the façade), level, with ``X_C`` to the right and
    ``Y_C`` down.

    >>> np.round(paper_rotation(np.pi), 12).tolist()   # façade facing -Y_w (south)
    [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
    """
    return rot_x(np.pi / 2) @ np.eye(3) @ rot_z(np.pi - beta_rad)


def _beta(direction) -> float:
    d = np.asarray(direction, dtype=np.float64)
    if np.hypot(d[0], d[1]) < 1e-12:
        raise GeometryError("a vertical direction has no angle β (the façade must be a wall, not a roof)")
    return float(np.arctan2(-d[0], d[1]))


def _crop_size(crop) -> tuple[int, int]:
    if isinstance(crop, (PerspectiveCrop, PinholeCamera)):
        return crop.width, crop.height
    raise InputError(f"crop must be a PerspectiveCrop or a PinholeCamera; got {type(crop).__name__}")


def _planar_segment(facade: Facade) -> FacadeSegment:
    if not facade.is_planar:
        raise GeometryError(
            f"façade {facade.facade_id} is a chain of {len(facade.segments)} segments; the paper's "
            "camera assumes a planar façade (Section 3.1: 'the target façade is largely planar')"
        )
    return facade.segments[0]


def estimate_paper_camera(
    crop: PerspectiveCrop | PinholeCamera,
    facade: Facade,
    *,
    rotation: Rotation = "normal",
    f_init: float = F_INIT_PAPER,
) -> PaperCamera:
    """Estimate ``K, R, t`` for a crop the way the paper does (Eq. 3–4).

    Only the crop's size (and, for ``rotation="view"``, the panorama position, which the
    paper has from the metadata) is read; the crop's true ``K`` and ``R`` are not.

    * ``R``: ``rotation="normal"`` (default) builds it from the façade's outward normal,
      horizontal part, at angle β (Fig. 5): the optical axis is ``-n``. ``"view"`` builds
      it from the horizontal view vector (façade centre → panorama), the other reading of
      "the direction of the Z_C axis is opposite to that of the view vector".
    * ``t = K₀⁻¹ (c_x, c_y, 1)ᵀ - R X_w0`` with ``K₀`` = focal ``f_init``,
      ``(c_x, c_y) = ((W - 1) / 2, (H - 1) / 2)`` the centre pixel and ``X_w0`` the centre
      of the façade's (u, v) bounding box (Eq. 3).
    * ``(X_C1, Y_C1, Z_C1) = R X_w1 + t`` for the façade's bottom-left corner
      ``X_w1 = X(u_min, v_min)`` (Eq. 4), then ``f_x = (u_1 - c_x) / X_C1`` and
      ``f_y = (v_1 - c_y) / Y_C1`` with ``(u_1, v_1) = (-0.5, H - 0.5)``, the crop's
      bottom-left corner (pixel centres at integers, so the image's corner).

    Raises
    ------
    GeometryError
        A chained façade (the paper assumes a plane), a vertical normal, or a corner that
        gives a zero or negative focal length.
    """
    if rotation not in ("normal", "view"):
        raise InputError(f"rotation must be 'normal' or 'view'; got {rotation!r}")
    if not (np.isfinite(f_init) and f_init > 0):
        raise InputError(f"f_init must be a positive number; got {f_init}")
    W, H = _crop_size(crop)
    seg = _planar_segment(facade)
    X0 = facade.centroid_local
    (u_min, _), (v_min, _) = facade.u_range, facade.v_range
    X1 = facade.to_local([u_min, v_min])
    if rotation == "normal":
        beta = _beta(seg.normal)
    else:
        position = crop.position if isinstance(crop, PerspectiveCrop) else crop.center
        beta = _beta(position - X0)  # view vector: from the building to the camera
    R = paper_rotation(beta)
    cx, cy = (W - 1) / 2.0, (H - 1) / 2.0
    K0 = intrinsics(f_init, f_init, cx, cy)
    t = np.linalg.solve(K0, np.array([cx, cy, 1.0])) - R @ X0  # Eq. (3)
    Xc1 = R @ X1 + t  # Eq. (4)
    u1, v1 = -0.5, H - 0.5
    with np.errstate(divide="ignore", invalid="ignore"):
        fx, fy = (u1 - cx) / Xc1[0], (v1 - cy) / Xc1[1]
    if not (np.isfinite(fx) and np.isfinite(fy) and fx > 0 and fy > 0):
        raise GeometryError(
            f"the paper's corner assumption gives no usable focal length for façade {facade.facade_id} "
            f"(X_C1 = {Xc1[0]:.3g}, Y_C1 = {Xc1[1]:.3g})"
        )
    cam = PinholeCamera(intrinsics(fx, fy, cx, cy), R, t, W, H)
    return PaperCamera(cam, rotation, beta, float(f_init), X0, X1, np.array([cx, cy]), np.array([u1, v1]))


def true_camera(crop: PerspectiveCrop) -> PinholeCamera:
    """The crop's exact virtual camera (what the paper would need but does not have)."""
    if not isinstance(crop, PerspectiveCrop):
        raise InputError(f"true_camera needs a PerspectiveCrop; got {type(crop).__name__}")
    return crop.camera


def as_pinhole(camera) -> PinholeCamera:
    """The pinhole camera inside a PinholeCamera, PaperCamera or PerspectiveCrop (its true one)."""
    if isinstance(camera, PinholeCamera):
        return camera
    inner = getattr(camera, "camera", None)
    if isinstance(inner, PinholeCamera):
        return inner
    raise InputError(f"expected a PinholeCamera, PaperCamera or PerspectiveCrop; got {type(camera).__name__}")


def eq2_backproject(points_px, paper_camera: PaperCamera) -> np.ndarray:
    """The paper's Eq. 2 taken literally: ``X_w = R⁻¹ K⁻¹ (u, v, 1)ᵀ - R⁻¹ t``.

    Gives local-frame points on the camera's plane ``Z_C = 1``. With
    ``rotation="normal"`` that plane is the façade plane and this equals
    :func:`backproject`; with ``rotation="view"`` it is not (the points leave the wall).
    """
    cam = as_pinhole(paper_camera)
    xy = as_points(points_px, 2, "points_px")
    h = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
    return (h @ np.linalg.inv(cam.K).T - cam.t) @ cam.R_cam_from_local


def backproject(points_px, camera: PaperCamera | PinholeCamera, facade: Facade) -> np.ndarray:
    """Crop pixels → façade ``(u, v)`` by intersecting the pixels' rays with the façade plane.

    Parameters
    ----------
    points_px : (..., 2)
        Crop pixel coordinates ``(x=col, y=row)``.
    camera : PaperCamera or PinholeCamera (or a PerspectiveCrop: its true camera)
    facade : Facade
        Must be planar.

    Raises
    ------
    GeometryError
        A chained façade, or a ray parallel to the façade plane or meeting it behind the
        camera: never a silent fallback.
    """
    cam = as_pinhole(camera)
    seg = _planar_segment(facade)
    X = intersect_rays_plane(cam.center, cam.pixel_to_ray(points_px), seg.origin, seg.normal)
    return facade.to_uv(X)


def _ccw(poly: np.ndarray) -> np.ndarray:
    x, y = poly[:, 0], poly[:, 1]
    signed = 0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    return poly if signed >= 0 else poly[::-1].copy()


def openings_from_crop(
    detections: Sequence[Detection],
    crop: PerspectiveCrop,
    facade: Facade,
    camera: PaperCamera | PinholeCamera,
    *,
    panorama_id: str | None = None,
    captured_at: str | None = None,
) -> list[Opening]:
    """Detections in crop pixels → openings in the façade's (u, v) frame.

    ``camera`` is the paper's estimate (:func:`estimate_paper_camera`) or the crop's true
    camera (:func:`true_camera`). Polygons come out counter-clockwise in (u, v) (the image's
    y axis points down, so orientation flips); ``panorama_id`` defaults to the crop's.

    Raises
    ------
    InputError
        The crop belongs to another façade, or the camera's image size is not the crop's.
    GeometryError
        See :func:`backproject`.
    """
    if not isinstance(crop, PerspectiveCrop):
        raise InputError(f"crop must be a PerspectiveCrop; got {type(crop).__name__}")
    if crop.facade_id != facade.facade_id:
        raise InputError(f"the crop shows façade {crop.facade_id}, not {facade.facade_id}")
    cam = as_pinhole(camera)
    if cam.shape != crop.shape:
        raise InputError(f"camera image size {cam.shape} differs from the crop's {crop.shape}")
    pid = panorama_id if panorama_id is not None else crop.panorama_id
    out = []
    for det in detections:
        uv = backproject(np.asarray(det.polygon_px, dtype=np.float64), cam, facade)
        out.append(Opening(facade.facade_id, det.kind, _ccw(uv), float(det.score), pid, captured_at))
    return out


@dataclass(frozen=True)
class PaperReconstruction:
    """The reference method end to end for one façade and one panorama.

    Attributes
    ----------
    openings : tuple of Opening
        In the façade's (u, v) frame, through the paper's camera.
    detections : tuple of Detection
        What the detector returned, in crop pixels.
    crop : PerspectiveCrop
    camera : PaperCamera
    """

    openings: tuple[Opening, ...]
    detections: tuple[Detection, ...]
    crop: PerspectiveCrop
    camera: PaperCamera


def reconstruct_with_paper_camera(
    panorama_image: np.ndarray,
    camera: SphericalCamera,
    facade: Facade,
    detector,
    *,
    margin: float = 0.05,
    fov_max_deg: float = 120.0,
    out_width: int = 1024,
    framing: Framing = "centred",
    panorama_valid: np.ndarray | None = None,
    panorama_id: str | None = None,
    captured_at: str | None = None,
) -> PaperReconstruction:
    """Crop, detect, estimate ``K, R, t`` and back-project, as the reference method does.

    ``detector`` follows :class:`facadex.detect.base.Detector`; it sees the crop image, the
    crop's ``valid & facade_mask`` and, as ``m_per_px``, the paper camera's own scale
    estimate ``2 / (f_x + f_y)`` (the crop has no single true scale). This is the
    ``--camera-model paper`` path of the pipeline.
    """
    crop = perspective_crop(
        panorama_image, camera, facade, margin=margin, fov_max_deg=fov_max_deg, out_width=out_width,
        framing=framing, panorama_valid=panorama_valid, panorama_id=panorama_id,
    )
    paper = estimate_paper_camera(crop, facade)
    m_per_px = 2.0 / (paper.K[0, 0] + paper.K[1, 1])
    dets = tuple(detector.detect(crop.image, crop.valid & crop.facade_mask, m_per_px))
    ops = openings_from_crop(dets, crop, facade, paper, captured_at=captured_at)
    return PaperReconstruction(tuple(ops), dets, crop, paper)


# --------------------------------------------------------------------------------------
# What the assumptions cost: a study on a synthetic wall
# --------------------------------------------------------------------------------------


def planar_facade(width_m: float, height_m: float, *, facade_id: str = "synthetic/0") -> Facade:
    """A rectangular wall in the plane ``y = 0`` facing ``-y`` (south), ``u`` = east.

    >>> f = planar_facade(12.0, 9.0)
    >>> f.u_range, f.v_range
    ((0.0, 12.0), (0.0, 9.0))
    """
    seg = FacadeSegment(
        origin=np.zeros(3),
        u_axis=np.array([1.0, 0.0, 0.0]),
        v_axis=np.array([0.0, 0.0, 1.0]),
        normal=np.array([0.0, -1.0, 0.0]),
        u_start=0.0,
        u_end=float(width_m),
    )
    bid = facade_id.split("/")[0]
    return Facade(facade_id, bid, (bid,), "2.2", (seg,), rectangle_uv(0.0, 0.0, float(width_m), float(height_m)))


def window_grid_uv(facade: Facade, *, floors: int = 3, bays: int = 4, size_m=(1.2, 1.5), sill_m: float = 1.0) -> np.ndarray:
    """Corners of a regular window grid, ``(floors · bays, 4, 2)`` in (u, v)."""
    (u0, u1), (v0, v1) = facade.u_range, facade.v_range
    w, h = size_m
    cu = u0 + (np.arange(bays) + 0.5) * (u1 - u0) / bays
    fl = (v1 - v0) / floors
    bv = v0 + np.arange(floors) * fl + min(sill_m, fl - h)
    cu, bv = np.meshgrid(cu, bv)
    lo = np.stack([cu.ravel() - w / 2, bv.ravel()], axis=-1)
    return np.stack([lo, lo + [w, 0.0], lo + [w, h], lo + [0.0, h]], axis=1)


def oblique_panorama(facade: Facade, distance_m: float, angle_deg: float, *, camera_height_m: float = 2.5, width: int = 8192) -> SphericalCamera:
    """A levelled panorama at horizontal ``distance_m`` from a planar façade's centre,
    ``angle_deg`` from its normal (positive toward ``+u``), ``camera_height_m`` above its base."""
    seg = _planar_segment(facade)
    c = facade.centroid_local
    a = np.radians(angle_deg)
    pos = c + distance_m * (np.cos(a) * seg.normal + np.sin(a) * seg.u_axis)
    pos[2] = facade.to_local([facade.u_range[0], facade.v_range[0]])[2] + camera_height_m
    heading = np.degrees(np.arctan2(*(c - pos)[:2]))
    return SphericalCamera.from_pose(pos, heading, 0.0, 0.0, width)


@dataclass(frozen=True)
class CornerErrorRow:
    """One cell pair of :func:`corner_error_study` (errors in metres, over all corners)."""

    distance_m: float
    angle_deg: float
    paper_median_m: float
    paper_max_m: float
    exact_max_m: float
    note: str = ""


def corner_error_study(
    distances_m: Sequence[float] = (10.0, 20.0, 30.0),
    angles_deg: Sequence[float] = (0.0, 30.0, 45.0, 60.0),
    *,
    facade_size_m=(12.0, 9.0),
    camera_height_m: float = 2.5,
    margin: float = 0.0,
    fov_max_deg: float = 120.0,
    out_width: int = 1024,
    framing: Framing = "centred",
) -> list[CornerErrorRow]:
    """Back-projection corner error of the paper's camera vs the exact crop camera.

    A ``facade_size_m`` wall with a 3 × 4 window grid (:func:`window_grid_uv`) is viewed
    from :func:`oblique_panorama` positions; the crop is framed by :func:`frame_facade`
    (``margin`` 0 by default: the tight crop the paper's corner assumption wants);
    the true window corners are projected with the crop's true camera (sub-pixel exact,
    no detector noise) and back-projected with each camera. Geometry only, no images.
    A configuration whose crop cannot be framed is returned with NaN errors and a note.
    """
    facade = planar_facade(*facade_size_m)
    corners = window_grid_uv(facade).reshape(-1, 2)
    pts = facade.to_local(corners)
    rows = []
    for d in distances_m:
        for a in angles_deg:
            pano = oblique_panorama(facade, d, a, camera_height_m=camera_height_m)
            try:
                pin = frame_facade(pano, facade, margin=margin, fov_max_deg=fov_max_deg, out_width=out_width, framing=framing)
            except GeometryError as exc:
                rows.append(CornerErrorRow(float(d), float(a), np.nan, np.nan, np.nan, str(exc)))
                continue
            xy, _ = pin.project(pts)
            paper = estimate_paper_camera(pin, facade)
            e_paper = np.linalg.norm(backproject(xy, paper, facade) - corners, axis=-1)
            e_exact = np.linalg.norm(backproject(xy, pin, facade) - corners, axis=-1)
            rows.append(CornerErrorRow(float(d), float(a), float(np.median(e_paper)), float(e_paper.max()), float(e_exact.max())))
    return rows


def corner_error_table(rows: Sequence[CornerErrorRow]) -> str:
    """A markdown table of :func:`corner_error_study` rows.

    Each cell: the paper camera's median / max corner error, and the exact camera's max,
    in metres (rounded so that the table is the same on every platform).
    """
    dists = sorted({r.distance_m for r in rows})
    angles = sorted({r.angle_deg for r in rows})
    cell = {(r.distance_m, r.angle_deg): r for r in rows}
    head = "| distance | " + " | ".join(f"{a:g}°" for a in angles) + " |"
    sep = "|---|" + "---|" * len(angles)
    lines = [head, sep]
    for d in dists:
        parts = []
        for a in angles:
            r = cell.get((d, a))
            if r is None or not np.isfinite(r.paper_median_m):
                parts.append("n/a")
            else:
                parts.append(f"{r.paper_median_m:.2f} / {r.paper_max_m:.2f} (exact {r.exact_max_m:.3f})")
        lines.append(f"| {d:g} m | " + " | ".join(parts) + " |")
    return "\n".join(lines)
