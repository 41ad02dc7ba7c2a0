"""Rectification of a perspective photo onto a façade's metric (u, v) frame (one ``cv2.remap``).

The perspective counterpart of :func:`facadex.panorama.rectify.rectify_facade`: for every
rectified pixel ``(col, row) → (u, v) → X = Facade.to_local(u, v) →
PerspectiveCamera.project(X) → (col_p, row_p)``, and the photo is sampled there bilinearly
in one remap. The result is the same :class:`~facadex.panorama.rectified.RectifiedFacade`, so
detection and fusion take it as they take a panorama's.

A rectified pixel is valid when its centre is inside the façade polygon, the camera sees the
façade's outer side there (``n · (C − X) > 0``), ``X`` is in front of the camera, within the
distortion model's valid radius and inside the photo (the frustum), optionally not hidden by
a building (rays to a grid every ``occlusion_step_m``, interpolated and thresholded at one
half), and optionally resolved finely enough (``min_px_per_m``).

``m_per_px_source`` — metres on the façade per photo pixel in the worst-resolved direction
— is ``1 / σ_min(J)`` with ``J = ∂(col_p, row_p)/∂(u, v)`` taken by finite differences on
the rectified grid.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from facadex.errors import GeometryError, ImageError
from facadex.geometry.perspective import PerspectiveCamera
from facadex.panorama.rectified import RectifiedFacade
from facadex.panorama.rectify import FacadeGrid, facade_grid, polygon_mask

__all__ = ["PerspectiveSampling", "perspective_sampling", "rectify_perspective", "rectify_perspective_labels"]


def _points_and_front(facade, grid, camera_position):
    h, w = grid.shape
    u = grid.u_min + (np.arange(w) + 0.5) / grid.px_per_m
    v = grid.v_max - (np.arange(h) + 0.5) / grid.px_per_m
    uv = np.stack(np.meshgrid(u, v), axis=-1)
    X = facade.to_local(uv)
    normals = np.stack([s.normal for s in facade.segments])[facade.segment_index(u)]  # (W, 3)
    front = np.einsum("hwi,wi->hw", camera_position - X, normals) > 0
    return X, front


def _m_per_px(col, row, px_per_m: float) -> np.ndarray:
    """``1 / σ_min`` of the Jacobian of (u, v) ↦ (col, row), source pixels per metre."""
    if min(col.shape) < 2:
        return np.full(col.shape, np.inf, np.float32)
    dcol_drow, dcol_dcol = np.gradient(col)  # per rectified pixel: +u along a row, −v down a column
    drow_drow, drow_dcol = np.gradient(row)
    J = np.stack([np.stack([dcol_dcol, -dcol_drow], -1), np.stack([drow_dcol, -drow_drow], -1)], -2) * px_per_m
    smin = np.linalg.svd(np.nan_to_num(J, nan=0.0), compute_uv=False)[..., -1]
    with np.errstate(divide="ignore"):
        return np.where(smin > 0, 1.0 / smin, np.inf).astype(np.float32)


def _occluded(points, ok, camera_position, raycaster, own_id, step_px: int, eps_m: float, own_tol_m: float):
    h, w = ok.shape
    rows = np.unique(np.r_[np.arange(0, h, step_px), h - 1])
    cols = np.unique(np.r_[np.arange(0, w, step_px), w - 1])
    coarse = raycaster.blocked(camera_position, points[np.ix_(rows, cols)], own_id, eps=eps_m,
                               own_tolerance=own_tol_m).astype(np.float32)
    fx = np.interp(np.arange(w), cols, np.arange(cols.size)).astype(np.float32)
    fy = np.interp(np.arange(h), rows, np.arange(rows.size)).astype(np.float32)
    mx, my = np.meshgrid(fx, fy)
    return cv2.remap(coarse, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) >= 0.5


@dataclass(frozen=True)
class PerspectiveSampling:
    """Where each rectified pixel comes from in one photo, and the geometric masks.

    ``col, row`` are photo pixel coordinates (NaN behind the camera or past the distortion
    limit); ``valid`` = inside the polygon, front side and inside the photo.
    """

    grid: FacadeGrid
    col: np.ndarray = field(repr=False)
    row: np.ndarray = field(repr=False)
    points: np.ndarray = field(repr=False)
    valid: np.ndarray = field(repr=False)
    m_per_px_source: np.ndarray = field(repr=False)


def perspective_sampling(facade, camera: PerspectiveCamera, *, px_per_m: float = 20.0,
                         max_size_px: int = 4096) -> PerspectiveSampling:
    """The mapping of :func:`rectify_perspective` (shared by image and label sampling)."""
    grid = facade_grid(facade, px_per_m, max_size_px)
    C = camera.position
    X, front = _points_and_front(facade, grid, C)
    if np.any(np.linalg.norm(X - C, axis=-1) == 0):
        raise GeometryError(f"the camera centre lies on façade {facade.facade_id}")
    col, row, _ = camera.project(X)
    valid = polygon_mask(facade, grid) & front & camera.in_image(col, row)
    return PerspectiveSampling(grid, col, row, X, valid, _m_per_px(col, row, grid.px_per_m))


def _fit(camera: PerspectiveCamera, shape) -> PerspectiveCamera:
    h, w = shape[:2]
    return camera if (camera.width, camera.height) == (w, h) else camera.with_size(w, h)


def rectify_perspective(
    facade,
    image,
    camera: PerspectiveCamera,
    *,
    px_per_m: float = 20.0,
    max_size_px: int = 4096,
    raycaster=None,
    facade_building_id: int | None = None,
    min_px_per_m: float | None = None,
    panorama_id: str = "",
    occlusion_step_m: float = 0.25,
    occlusion_eps_m: float = 0.05,
    self_tolerance_m: float = 0.3,
) -> RectifiedFacade:
    """Resample a perspective photo onto a façade's (u, v) frame.

    Parameters
    ----------
    facade : Facade
    image : (H, W, 3) uint8 RGB
        The photo; ``camera`` is rescaled to its size if it was made for another.
    camera : PerspectiveCamera
    px_per_m, max_size_px
        As :func:`facadex.panorama.rectify.facade_grid`.
    raycaster, facade_building_id, occlusion_step_m, occlusion_eps_m, self_tolerance_m
        Occlusion by buildings, as :func:`facadex.panorama.rectify.rectify_facade`.
    min_px_per_m : float, optional
        Mask pixels the photo resolves more coarsely than this.
    panorama_id : str
        Stored in the result (the photo's id).

    Raises
    ------
    ImageError
        Not an RGB uint8 image.
    GeometryError
        The camera centre lies on the façade.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ImageError(f"image must be RGB uint8 (H, W, 3); got {img.dtype} {img.shape}")
    camera = _fit(camera, img.shape)
    smp = perspective_sampling(facade, camera, px_per_m=px_per_m, max_size_px=max_size_px)
    grid, valid = smp.grid, smp.valid.copy()
    if min_px_per_m is not None:
        valid &= smp.m_per_px_source <= 1.0 / float(min_px_per_m)
    if raycaster is not None and valid.any():
        step = max(1, int(round(occlusion_step_m * grid.px_per_m)))
        valid &= ~_occluded(smp.points, valid, camera.position, raycaster, facade_building_id, step,
                            occlusion_eps_m, self_tolerance_m)
    mx = np.where(np.isfinite(smp.col), smp.col, -1e6).astype(np.float32)
    my = np.where(np.isfinite(smp.row), smp.row, -1e6).astype(np.float32)
    out = cv2.remap(img, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return RectifiedFacade(facade_id=facade.facade_id, panorama_id=panorama_id, image=np.ascontiguousarray(out),
                           valid=valid, px_per_m=grid.px_per_m, u_min=grid.u_min, v_max=grid.v_max,
                           m_per_px_source=smp.m_per_px_source)


def rectify_perspective_labels(facade, labels, camera: PerspectiveCamera, *, px_per_m: float = 20.0,
                               max_size_px: int = 4096) -> np.ndarray:
    """A label image (any integer dtype) of a photo on the façade grid, nearest neighbour; 0 where not valid."""
    lab = np.asarray(labels)
    if lab.ndim != 2:
        raise ImageError(f"labels must be a 2-D array; got shape {lab.shape}")
    camera = _fit(camera, lab.shape)
    smp = perspective_sampling(facade, camera, px_per_m=px_per_m, max_size_px=max_size_px)
    h, w = lab.shape
    # clipped before the cast: far off-frame points project to huge (even infinite) pixels
    c = np.floor(np.clip(np.nan_to_num(smp.col, nan=0.0, posinf=w, neginf=-1.0), -1.0, w) + 0.5)
    r = np.floor(np.clip(np.nan_to_num(smp.row, nan=0.0, posinf=h, neginf=-1.0), -1.0, h) + 0.5)
    c = np.clip(c.astype(np.int64), 0, w - 1)
    r = np.clip(r.astype(np.int64), 0, h - 1)
    return np.where(smp.valid, lab[r, c], 0).astype(lab.dtype)
