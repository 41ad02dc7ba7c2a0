"""Rectification: sample a panorama straight onto a façade's metric (u, v) frame.

For every pixel of the rectified image (conventions in
:mod:`facadex.panorama.rectified`)::

    (col, row) → (u, v) → X = Facade.to_local(u, v) → SphericalCamera.project(X) → (col_p, row_p)

and the panorama is sampled there with **one** ``cv2.remap`` (bilinear). Chained (curved)
façades unroll: each pixel uses the segment that holds its ``u``. The panorama's 360° seam
is handled by unwrapping the source columns around the façade's centre column and
remapping from a column crop taken modulo the width, so there is no seam and no full-size
copy of the panorama.

The validity mask of a rectified pixel is the conjunction of

* inside the façade polygon (pixel centre);
* on the camera's side of the façade: ``n · (C − X) > 0``;
* inside the panorama's usable area (``usable`` mask, e.g. not the black car band),
  sampled with nearest neighbour;
* not hidden by a building (rays from the camera to a coarse grid of façade points, every
  ``occlusion_step_m``, upsampled bilinearly and thresholded at one half);
* optionally dense enough: the source resolution on the façade is at least
  ``min_px_per_m``.

``m_per_px_source`` is the metres on the façade covered by one source pixel along the
worst-resolved direction (the reciprocal of the smaller singular value of the Jacobian of
(u, v) ↦ (col, row)), computed in closed form (one pixel spans ``2π/W`` rad of elevation and ``2π/W`` rad of
azimuth, i.e. ``2π cos(el)/W`` rad of true angle horizontally) every 8 rectified pixels
and interpolated bilinearly in between (the field is smooth).

Nearest-neighbour sampling (usable mask, label images) picks the source pixel whose
centre is closest, ``floor(x + 0.5)``, with the same wrap.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from facadex.errors import GeometryError, ImageError, InputError
from facadex.geometry.spherical import SphericalCamera
from facadex.panorama.rectified import RectifiedFacade
from facadex.panorama.validity import close_notches, drop_small_self_occlusion

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class FacadeGrid:
    """The pixel grid of a rectified façade: ``shape = (H, W)`` at ``px_per_m``, top-left at ``(u_min, v_max)``."""

    px_per_m: float
    u_min: float
    v_max: float
    shape: tuple[int, int]

    def pixel_uv(self, rows=None, cols=None) -> np.ndarray:
        """(u, v) of pixel centres, ``(len(rows), len(cols), 2)``; all pixels by default."""
        h, w = self.shape
        rows = np.arange(h) if rows is None else np.asarray(rows)
        cols = np.arange(w) if cols is None else np.asarray(cols)
        u = self.u_min + (cols + 0.5) / self.px_per_m
        v = self.v_max - (rows + 0.5) / self.px_per_m
        uu, vv = np.meshgrid(u, v)
        return np.stack([uu, vv], axis=-1)


def facade_grid(facade, px_per_m: float = 20.0, max_size_px: int = 4096) -> FacadeGrid:
    """The rectified pixel grid covering the façade's (u, v) bounding box.

    When the longer side would exceed ``max_size_px`` the resolution is lowered so that
    it fits; the returned grid carries the ``px_per_m`` actually used.

    >>> from facadex.citymodel.facade import Facade, FacadeSegment
    >>> seg = FacadeSegment(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, -1.0, 0]), 0.0, 15.0)
    >>> f = Facade("b/0", "b", ("b",), "2.2", (seg,), np.array([[0, 0], [15, 0], [15, 12], [0, 12.0]]))
    >>> facade_grid(f).shape
    (240, 300)
    """
    if not px_per_m > 0:
        raise InputError(f"px_per_m must be > 0; got {px_per_m}")
    (u0, u1), (v0, v1) = facade.u_range, facade.v_range
    if not (u1 > u0 and v1 > v0):
        raise GeometryError(f"façade {facade.facade_id} has an empty (u, v) extent")
    ppm = float(px_per_m)
    longest = max(u1 - u0, v1 - v0)
    if longest * ppm > max_size_px:
        ppm = max_size_px / longest
    w = max(1, int(np.ceil((u1 - u0) * ppm - 1e-9)))
    h = max(1, int(np.ceil((v1 - v0) * ppm - 1e-9)))
    return FacadeGrid(ppm, float(u0), float(v1), (h, w))


@dataclass(frozen=True)
class FacadeSampling:
    """Where each rectified pixel comes from in one panorama (shared by image and label sampling).

    Attributes
    ----------
    facade_id : str
    grid : FacadeGrid
    width : int
        Panorama width the source coordinates refer to.
    col, row : (H, W) float64
        Source pixel coordinates; ``col`` unwrapped around the façade's centre column
        (may lie outside ``[0, width)``: take it modulo ``width``).
    column_points : (W, 3) float64
        Local 3D point of each column at ``v = 0`` (the wall's line there).
    v : (H,) float64
        Each row's height on the façade: the pixel centre ``(i, j)`` is
        ``column_points[j] + v[i] · v_axes[j]`` (:attr:`points`, :meth:`points_at`).
    inside : (H, W) bool
        Pixel centre inside the façade polygon.
    front : (H, W) bool
        The camera sees the façade's outer side there.
    camera : SphericalCamera
        The camera at ``width``.
    u_axes, v_axes : (W, 3) float64
        The façade's axes in each rectified column (its segment's).
    m_per_px_source : (H, W) float32
        Metres on the façade per source pixel (worst direction); computed on first use
        (the pipeline does not need it: a few ms a view).
    """

    facade_id: str
    grid: FacadeGrid
    width: int
    col: np.ndarray = field(repr=False)
    row: np.ndarray = field(repr=False)
    column_points: np.ndarray = field(repr=False)
    v: np.ndarray = field(repr=False)
    inside: np.ndarray = field(repr=False)
    front: np.ndarray = field(repr=False)
    camera: SphericalCamera = field(repr=False)
    u_axes: np.ndarray = field(repr=False)
    v_axes: np.ndarray = field(repr=False)

    def points_at(self, rows, cols) -> np.ndarray:
        """``(len(rows), len(cols), 3)``: the local 3D points of the pixel centres at
        ``rows × cols`` (``points[np.ix_(rows, cols)]``, the same floats, without making
        every pixel's: the occlusion rays and the source density need a coarse grid)."""
        rows, cols = np.asarray(rows), np.asarray(cols)
        return self.column_points[cols][None, :, :] + self.v[rows][:, None, None] * self.v_axes[cols][None, :, :]

    @cached_property
    def points(self) -> np.ndarray:
        """``(H, W, 3)`` float64: the local 3D point of each pixel centre."""
        return self.column_points[None, :, :] + self.v[:, None, None] * self.v_axes[None, :, :]

    @cached_property
    def m_per_px_source(self) -> np.ndarray:
        cam = self.camera
        return _smooth_field(
            lambda r, c: surface_m_per_px(self.points_at(r, c), cam.position, cam.R_local_from_cam, self.width,
                                          self.u_axes[c][None], self.v_axes[c][None]),
            self.grid.shape,
        )


def polygon_mask(facade, grid: FacadeGrid) -> np.ndarray:
    """Pixels of ``grid`` whose centre lies inside ``facade.polygon_uv``, its sliver notches
    closed (:func:`facadex.panorama.validity.close_notches`), by an exact even–odd scanline test.

    >>> from facadex.citymodel.facade import Facade, FacadeSegment
    >>> seg = FacadeSegment(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, -1.0, 0]), 0.0, 2.0)
    >>> f = Facade("b/0", "b", ("b",), "2.2", (seg,), np.array([[0, 0], [2, 0], [0, 2.0]]))
    >>> polygon_mask(f, facade_grid(f, 2.0)).astype(int).tolist()  # centres on u + v = 2 are out
    [[0, 0, 0, 0], [1, 0, 0, 0], [1, 1, 0, 0], [1, 1, 1, 0]]
    """
    h, w = grid.shape
    poly = close_notches(facade.polygon_uv)  # a sliver notch of the model is no hole in the wall
    x = (poly[:, 0] - grid.u_min) * grid.px_per_m - 0.5
    y = (grid.v_max - poly[:, 1]) * grid.px_per_m - 0.5
    x0, y0, x1, y1 = x, y, np.roll(x, -1), np.roll(y, -1)
    yc = np.arange(h, dtype=np.float64)[:, None]  # pixel-centre rows
    crosses = ((y0 <= yc) & (yc < y1)) | ((y1 <= yc) & (yc < y0))  # (h, edges), half-open: no double count
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x0 + (yc - y0) * (x1 - x0) / (y1 - y0)
    r, e = np.nonzero(crosses)
    k = np.clip(np.ceil(xc[r, e]), 0, w).astype(np.int64)  # first pixel centre right of the crossing
    toggles = np.zeros((h, w + 1), np.int64)
    np.add.at(toggles, (r, k), 1)
    return (np.cumsum(toggles, axis=1)[:, :w] % 2).astype(bool)


def surface_m_per_px(points, cam_position, R_local_from_cam, width, u_axis, v_axis) -> np.ndarray:
    """Metres on a surface per panorama pixel, along the surface's worst-resolved direction.

    Parameters
    ----------
    points : (..., 3)
        Surface points, local frame.
    cam_position : (..., 3)
    R_local_from_cam : (3, 3) or (..., 3, 3)
    width : int or (...) int
        Panorama width in pixels.
    u_axis, v_axis : (..., 3)
        Orthonormal axes spanning the surface at each point.

    Returns
    -------
    (...) float64 — ``1 / σ_min(J)`` with ``J`` the 2×2 Jacobian (pixels per metre) of the
    surface coordinates → (col, row). ``inf`` at the camera centre.

    >>> R = np.eye(3)
    >>> m = surface_m_per_px([0.0, 10.0, 0.0], [0.0, 0.0, 0.0], R, 8000, [1.0, 0, 0], [0, 0, 1.0])
    >>> round(float(m), 6) == round(10 * 2 * np.pi / 8000, 6)
    True
    """
    X = np.asarray(points, dtype=np.float64)
    C = np.asarray(cam_position, dtype=np.float64)
    R = np.asarray(R_local_from_cam, dtype=np.float64)
    Rt = np.swapaxes(R, -1, -2)
    w_local = X - C
    r = np.linalg.norm(w_local, axis=-1)
    to_cam = lambda a: np.einsum("...ij,...j->...i", Rt, np.asarray(a, dtype=np.float64))  # noqa: E731
    w = to_cam(w_local)
    ua = to_cam(u_axis)
    va = to_cam(v_axis)
    with np.errstate(divide="ignore", invalid="ignore"):
        az = np.arctan2(w[..., 0], w[..., 1])
        el = np.arcsin(np.clip(w[..., 2] / r, -1.0, 1.0))
        sa, ca, se, ce = np.sin(az), np.cos(az), np.sin(el), np.cos(el)
        e_az = np.stack([ca, -sa, np.zeros_like(ca)], axis=-1)
        e_el = np.stack([-se * sa, -se * ca, ce], axis=-1)
        k = np.asarray(width, dtype=np.float64) / TWO_PI / r
        a11 = k * np.sum(e_az * ua, -1) / np.maximum(ce, 1e-12)
        a12 = k * np.sum(e_az * va, -1) / np.maximum(ce, 1e-12)
        a21 = k * np.sum(e_el * ua, -1)
        a22 = k * np.sum(e_el * va, -1)
        # smaller singular value of [[a11, a12], [a21, a22]]
        s = a11**2 + a12**2 + a21**2 + a22**2
        det = np.abs(a11 * a22 - a12 * a21)
        smin2 = 0.5 * (s - np.sqrt(np.maximum(s * s - 4.0 * det * det, 0.0)))
        out = 1.0 / np.sqrt(smin2)
    return np.where(r > 0, out, np.inf)


def facade_sampling(facade, camera: SphericalCamera, *, px_per_m: float = 20.0, max_size_px: int = 4096) -> FacadeSampling:
    """Source coordinates, 3D points and geometric masks of every rectified pixel.

    Parameters
    ----------
    facade : Facade
    camera : SphericalCamera
        At the width of the image that will be sampled.
    px_per_m, max_size_px : see :func:`facade_grid`.
    """
    grid = facade_grid(facade, px_per_m, max_size_px)
    h, w = grid.shape
    u = grid.u_min + (np.arange(w) + 0.5) / grid.px_per_m
    v = grid.v_max - (np.arange(h) + 0.5) / grid.px_per_m
    # Facade.to_local, evaluated per column (u and hence the segment are constant along one):
    # X = o_k + (u - u_start_k) · u_k + v · v_k
    k = facade.segment_index(u)
    segs = facade.segments
    normals = np.stack([s.normal for s in segs])[k]  # (W, 3)
    u_axes = np.stack([s.u_axis for s in segs])[k]
    v_axes = np.stack([s.v_axis for s in segs])[k]
    origins = np.stack([s.origin for s in segs])[k]
    u0 = np.array([s.u_start for s in segs])[k]
    col_part = origins + (u - u0)[:, None] * u_axes  # (W, 3)
    C = camera.position
    # n · (C - X) = n · (C - col_part) - v (n · v_k)
    front = (np.einsum("wi,wi->w", C - col_part, normals)[None, :] - v[:, None] * np.einsum("wi,wi->w", normals, v_axes)[None, :]) > 0
    ref, _, _ = camera.project(facade.centroid_local)
    try:  # per column: the grid's columns are vertical lines of the wall
        col, row, _ = camera.project_columns(col_part, v_axes, v, around=float(ref))
    except GeometryError as exc:
        raise GeometryError(f"the camera centre lies on façade {facade.facade_id}") from exc
    return FacadeSampling(facade.facade_id, grid, camera.width, col, row, col_part, v, polygon_mask(facade, grid),
                          front, camera, u_axes, v_axes)


def _coarse_index(n: int, step: int) -> np.ndarray:
    """Every ``step``-th index from ``step // 2``, plus the first and last."""
    return np.unique(np.r_[0, np.arange(step // 2, n, step), n - 1])


def _upsample(coarse, rows, cols, shape) -> np.ndarray:
    """Bilinear interpolation of a field known at ``rows × cols`` onto every pixel (float32)."""
    h, w = shape
    fi = np.interp(np.arange(w), cols, np.arange(cols.size)).astype(np.float32)
    fj = np.interp(np.arange(h), rows, np.arange(rows.size)).astype(np.float32)
    mx, my = np.meshgrid(fi, fj)
    return cv2.remap(np.asarray(coarse, np.float32), mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _smooth_field(fn, shape, step: int = 8) -> np.ndarray:
    """Evaluate a smooth per-pixel field ``fn(rows, cols)`` every ``step`` pixels and upsample it."""
    rows = _coarse_index(shape[0], step)
    cols = _coarse_index(shape[1], step)
    return _upsample(fn(rows, cols), rows, cols, shape)


def _crop_for(shape_hw, col, row, margin: int = 2):
    """Column indices (modulo width) and row slice of the source region that ``col, row`` touch."""
    H, W = shape_hw
    c0 = int(np.floor(np.min(col))) - margin
    c1 = int(np.ceil(np.max(col))) + margin
    if c1 - c0 + 1 > W + 2 * margin:
        c1 = c0 + W + 2 * margin - 1
    r0 = max(0, int(np.floor(np.min(row))) - margin)
    r1 = min(H - 1, int(np.ceil(np.max(row))) + margin)
    return c0, c1, r0, r1


def _crop(image, c0, c1, r0, r1):
    W = image.shape[1]
    rows = image[r0 : r1 + 1]
    if 0 <= c0 and c1 < W:
        return rows[:, c0 : c1 + 1]  # a view, no copy
    return np.take(rows, np.arange(c0, c1 + 1) % W, axis=1)


def sample_linear(image, col, row) -> np.ndarray:
    """Bilinear sample of an equirectangular image at ``(col, row)`` with horizontal wrap (one ``cv2.remap``).

    ``col`` may lie outside ``[0, W)`` (it is taken modulo ``W``); rows are clamped.
    """
    H, W = image.shape[:2]
    c0, c1, r0, r1 = _crop_for((H, W), col, row)
    src = _crop(image, c0, c1, r0, r1)
    mx = (col - c0).astype(np.float32)
    my = (row - r0).astype(np.float32)
    return cv2.remap(src, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def sample_nearest(image, col, row, width: int | None = None) -> np.ndarray:
    """Nearest-neighbour sample (any dtype) of an equirectangular image, horizontal wrap.

    ``col, row`` refer to a panorama of ``width`` pixels (default: the image's own
    width) and are rescaled when the image has another resolution. Nearest is
    ``round(x)`` (half away from zero is irrelevant: centres are at integers).
    """
    H, W = image.shape[:2]
    s = 1.0 if width is None else W / float(width)
    # continuous coordinate x (pixel centres at integers) in a width-w image ↔ (x + 0.5)·s − 0.5
    c = np.floor((np.asarray(col) + 0.5) * s).astype(np.int64) % W
    r = np.clip(np.floor((np.asarray(row) + 0.5) * s).astype(np.int64), 0, H - 1)
    return image[r, c]


def _check_equirect(image, name: str):
    arr = np.asarray(image)
    if arr.ndim < 2 or arr.shape[1] != 2 * arr.shape[0]:
        raise ImageError(f"{name} must be an equirectangular array (H, 2H[, C]); got {arr.shape}")
    return arr


def _occlusion_mask(sampling: FacadeSampling, camera, raycaster, facade_building_id, step_m, eps_m, self_tol_m):
    h, w = sampling.grid.shape
    step = max(1, int(round(step_m * sampling.grid.px_per_m)))
    rows = _coarse_index(h, step)
    cols = _coarse_index(w, step)
    pts = sampling.points_at(rows, cols)
    C = camera.position

    def cast(p):
        return raycaster.blocked(C, p, facade_building_id, eps=eps_m, own_tolerance=self_tol_m)

    # coarse to fine: cast every 4th sample first; only where the coarse answers differ
    # around a sample (a building's edge passes by) are the fine samples cast
    ri = np.unique(np.r_[np.arange(0, rows.size, 4), rows.size - 1])
    ci = np.unique(np.r_[np.arange(0, cols.size, 4), cols.size - 1])
    occ_c = cast(pts[np.ix_(ri, ci)]).astype(np.float32)
    fx = np.interp(np.arange(cols.size), ci, np.arange(ci.size)).astype(np.float32)
    fy = np.interp(np.arange(rows.size), ri, np.arange(ri.size)).astype(np.float32)
    mx, my = np.meshgrid(fx, fy)
    guess = cv2.remap(occ_c, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    mixed = (guess > 1e-6) & (guess < 1 - 1e-6)
    need = cv2.dilate(mixed.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    occ = guess >= 0.5
    if need.any():
        occ[need] = cast(pts[need])
    if facade_building_id is not None and occ.any():
        # what only the façade's own building hides: thin strips of it are mesh defects
        others = np.zeros_like(occ)
        others[occ] = raycaster.blocked(C, pts[occ], facade_building_id, eps=eps_m, own_tolerance=np.inf)
        occ = drop_small_self_occlusion(occ, others, step / sampling.grid.px_per_m)
    return _upsample(occ, rows, cols, (h, w)) >= 0.5


def rectify_facade(
    facade,
    image,
    camera: SphericalCamera,
    *,
    px_per_m: float = 20.0,
    raycaster=None,
    facade_building_id: int | None = None,
    usable=None,
    min_px_per_m: float | None = None,
    max_size_px: int = 4096,
    panorama_id: str = "",
    occlusion_step_m: float = 0.25,
    occlusion_eps_m: float = 0.05,
    self_tolerance_m: float = 0.3,
    sampling: FacadeSampling | None = None,
    source_density: bool = True,
) -> RectifiedFacade:
    """Resample a panorama onto a façade's (u, v) frame.

    Parameters
    ----------
    facade : Facade
    image : (H, 2H, 3) uint8 RGB
        The decoded panorama.
    camera : SphericalCamera
        The panorama's camera; if its width differs from the image's it is rescaled
        (``camera.with_width``) — the mapping is exact at any resolution.
    px_per_m : float
        Rectified resolution (lowered to fit ``max_size_px``, see :func:`facade_grid`).
    raycaster : RayCaster, optional
        All buildings of the model; enables the occlusion mask.
    facade_building_id : int, optional
        The raycaster id of the façade's own building. Its triangles only occlude when
        more than ``self_tolerance_m`` before the façade point (so the façade's own wall
        never hides itself even if the mesh differs slightly); other buildings occlude
        from ``occlusion_eps_m`` before it (:meth:`RayCaster.blocked`). Without it, every
        triangle occludes from ``occlusion_eps_m``.
    usable : (h, 2h) bool, optional
        Usable pixels of the panorama (any resolution), sampled with nearest neighbour.
    min_px_per_m : float, optional
        Mask pixels where the panorama resolves fewer pixels per metre than this.
    max_size_px : int
        Longest side of the rectified image (see :func:`facade_grid`).
    panorama_id : str
        Stored in the result.
    occlusion_step_m : float
        Spacing of the occlusion rays on the façade (0.25 m: 5 px at 20 px/m).
    occlusion_eps_m, self_tolerance_m : float
        Tolerances before the façade point, for other buildings and for the façade's own
        building (see ``facade_building_id``).
    sampling : FacadeSampling, optional
        Reuse a mapping computed by :func:`facade_sampling` for this camera and width.
    source_density : bool
        Fill in the result's ``m_per_px_source`` (``False``: leave it ``None`` and save
        computing it, unless ``min_px_per_m`` needs it anyway).

    Returns
    -------
    RectifiedFacade
        With ``m_per_px_source`` filled in (unless ``source_density=False``).
    """
    img = _check_equirect(image, "image")
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ImageError(f"image must be RGB uint8 (H, W, 3); got {img.dtype} {img.shape}")
    if camera.width != img.shape[1]:
        camera = camera.with_width(img.shape[1])
    if sampling is None:
        sampling = facade_sampling(facade, camera, px_per_m=px_per_m, max_size_px=max_size_px)
    elif sampling.width != img.shape[1]:
        raise InputError(f"sampling is for width {sampling.width}, the image is {img.shape[1]} wide")
    out = sample_linear(img, sampling.col, sampling.row)
    valid = sampling.inside & sampling.front
    if usable is not None:
        um = _check_equirect(usable, "usable")
        valid &= sample_nearest(um, sampling.col, sampling.row, sampling.width).astype(bool)
    if min_px_per_m is not None:
        valid &= sampling.m_per_px_source <= 1.0 / float(min_px_per_m)
    if raycaster is not None:
        valid &= ~_occlusion_mask(
            sampling, camera, raycaster, facade_building_id, occlusion_step_m, occlusion_eps_m, self_tolerance_m
        )
    g = sampling.grid
    return RectifiedFacade(
        facade_id=facade.facade_id,
        panorama_id=panorama_id,
        image=np.ascontiguousarray(out),
        valid=valid,
        px_per_m=g.px_per_m,
        u_min=g.u_min,
        v_max=g.v_max,
        m_per_px_source=sampling.m_per_px_source if source_density else None,
    )


def rectify_labels(
    facade,
    labels,
    camera: SphericalCamera,
    *,
    px_per_m: float = 20.0,
    max_size_px: int = 4096,
    fill=0,
    sampling: FacadeSampling | None = None,
) -> np.ndarray:
    """The rectification mapping applied to an integer label panorama, nearest neighbour.

    Same grid and mapping as :func:`rectify_facade` (pass the same ``px_per_m`` /
    ``max_size_px``, or its ``sampling``). Pixels outside the façade polygon or on its
    back side get ``fill``; occlusion and usability are left to the caller (use the
    ``valid`` mask of the matching :class:`RectifiedFacade`).

    Returns
    -------
    (H, W) array of ``labels.dtype``
    """
    lab = _check_equirect(labels, "labels")
    if lab.ndim != 2:
        raise ImageError(f"labels must be a 2D array (H, 2H); got {lab.shape}")
    if camera.width != lab.shape[1]:
        camera = camera.with_width(lab.shape[1])
    if sampling is None:
        sampling = facade_sampling(facade, camera, px_per_m=px_per_m, max_size_px=max_size_px)
    out = sample_nearest(lab, sampling.col, sampling.row, sampling.width)
    return np.where(sampling.inside & sampling.front, out, np.asarray(fill, dtype=lab.dtype))
