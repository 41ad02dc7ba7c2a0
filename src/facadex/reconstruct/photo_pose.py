"""Pose refinement for perspective photos, through the panoramas' edge fit.

:func:`facadex.reconstruct.pose.refine_pose` fits ``(dx, dy, dz, dheading)`` of an
equirectangular panorama against the model's outline edges. A photo is made into such a
panorama in its *own* camera frame (:func:`photo_as_panorama`): every panorama pixel is a
direction in the camera frame, turned to the local frame by the photo's rotation and
projected by its :class:`~facadex.geometry.perspective.PerspectiveCamera`. That panorama
has exactly the photo's pose (position, heading, pitch, roll), so the fitted correction is
the photo's. Outside the photo's frame the panorama repeats the photo's border pixels (no
step there for the edge search to lock on) and is marked unusable, with a margin, so no
outline point is taken from there; the fit's own acceptance test (the edge cost must fall)
then decides as for panoramas. A refused photo fit is not rescued (the rescue's levelling
by vertical edges and its height search are for panoramas:
:func:`~facadex.reconstruct.pose.refine_pose`): the photo keeps its given pose.
"""

from __future__ import annotations

import cv2
import numpy as np

from facadex.errors import FacadexError
from facadex.geometry.perspective import PerspectiveCamera
from facadex.geometry.spherical import pixel_to_vector
from facadex.panorama.decode import decode_panorama
from facadex.panorama.record import PlacedPanorama
from facadex.reconstruct.pose import PoseRefinement, refine_pose

__all__ = ["photo_as_panorama", "refine_photo_pose", "refine_photo_or_note"]


def photo_as_panorama(image: np.ndarray, camera: PerspectiveCamera, width: int = 2048,
                      margin_px: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """The photo resampled onto a ``width × width/2`` panorama in its camera frame, and where it is the photo's.

    Returns
    -------
    (panorama (H, W, 3) uint8, usable (H, W) bool)
        ``usable``: inside the photo's frame, ``margin_px`` panorama pixels in from its edge.
    """
    h, w = image.shape[:2]
    cam = camera if (camera.width, camera.height) == (w, h) else camera.with_size(w, h)
    cols, rows = np.meshgrid(np.arange(width, dtype=float), np.arange(width // 2, dtype=float))
    rays = pixel_to_vector(cols, rows, width) @ cam.R_local_from_cam.T  # camera frame → local
    col, row, _ = cam.project(cam.position + rays)
    inside = cam.in_image(col, row)
    mx = np.clip(np.nan_to_num(col, nan=(w - 1) / 2), 0, w - 1).astype(np.float32)
    my = np.clip(np.nan_to_num(row, nan=(h - 1) / 2), 0, h - 1).astype(np.float32)
    pano = cv2.remap(np.ascontiguousarray(image), mx, my, interpolation=cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)
    if margin_px > 0:
        inside = cv2.erode(inside.astype(np.uint8), np.ones((2 * margin_px + 1,) * 2, np.uint8)).astype(bool)
    return pano, inside


def refine_photo_pose(image: np.ndarray, placed: PlacedPanorama, facades, *, raycaster=None,
                      work_width: int = 2048, **kwargs) -> PoseRefinement:
    """:func:`~facadex.reconstruct.pose.refine_pose` for a perspective photo (``kwargs`` go to
    it; a refused fit is not rescued)."""
    h, w = image.shape[:2]
    pano, usable = photo_as_panorama(image, placed.photo_camera(w, h), work_width)
    return refine_pose(pano, placed, facades, raycaster=raycaster, usable=usable, work_width=work_width, **kwargs)


def refine_photo_or_note(placed: PlacedPanorama, facades, raycaster) -> tuple[PlacedPanorama | None, str, float]:
    """(corrected photo or None, note, held-out residual px), as the batch's pose step wants
    it for one photo (the residual is NaN when the fit could not run)."""
    try:
        image = decode_panorama(placed.record.image_path, equirectangular=False)
        r = refine_photo_pose(image, placed, facades, raycaster=raycaster)
    except FacadexError as exc:
        return None, f"pose of {placed.image_id} not refined: {exc}", float("nan")
    return (r.apply(placed) if r.accepted else None), r.note(placed.image_id), r.residual_px
