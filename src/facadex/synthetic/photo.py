"""Perspective photos of synthetic scenes, with per-pixel truth, for the perspective-camera path.

A perspective view from a point is a reprojection of the panorama taken at that point, so
:func:`render_photo` renders a panorama at the camera centre with the scene's renderer
(:func:`facadex.synthetic.render.render_panorama`, heading = pitch = roll = 0, so its frame is
the local frame) and samples it along every photo pixel's ray: the image bilinearly, the truth
layers (instance ids, classes) by nearest neighbour. The panorama is rendered at
``oversample`` times the photo's angular resolution (``2π · focal · max(W, H)`` pixels around),
so the photo's own resolution, not the panorama's, limits what it shows.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from facadex.geometry.perspective import PerspectiveCamera
from facadex.geometry.spherical import vector_to_pixel
from facadex.synthetic.render import render_panorama
from facadex.synthetic.scene import Scene

__all__ = ["RenderedPhoto", "render_photo"]

MAX_PANORAMA_WIDTH = 16384


@dataclass(frozen=True)
class RenderedPhoto:
    """A rendered perspective photo and its truth (layers as in ``RenderedPanorama``)."""

    rgb: np.ndarray  # (H, W, 3) uint8
    instance_ids: np.ndarray  # (H, W) int32, k + 1 = scene.openings[k]
    classes: np.ndarray  # (H, W) uint8, 1 window, 2 door
    camera: PerspectiveCamera
    image_id: str = "photo"


def render_photo(scene: Scene, camera: PerspectiveCamera, *, seed: int, oversample: float = 1.5,
                 image_id: str = "photo", **render_kwargs) -> RenderedPhoto:
    """Render what ``camera`` sees of ``scene`` (see the module text).

    Parameters
    ----------
    scene : Scene
    camera : PerspectiveCamera
        In the scene's local frame.
    seed : int
        Sky, sun and noise of the panorama rendered underneath.
    oversample : float
        Panorama pixels per photo pixel (along the photo's centre).
    render_kwargs
        Passed to :func:`~facadex.synthetic.render.render_panorama` (``shadows``, ``noise``, ...).
    """
    k = camera.intrinsics
    width = int(np.ceil(2.0 * np.pi * k.focal * k.scale * oversample / 2.0)) * 2
    width = min(max(width, 64), MAX_PANORAMA_WIDTH)
    pano = render_panorama(scene, camera.position, 0.0, 0.0, 0.0, width, seed=seed, image_id=image_id,
                           **render_kwargs)
    cols, rows = np.meshgrid(np.arange(camera.width, dtype=float), np.arange(camera.height, dtype=float))
    col, row = vector_to_pixel(camera.pixel_to_ray(cols, rows), width)  # the panorama's frame is the local one
    mx = np.mod(col, width).astype(np.float32)
    my = row.astype(np.float32)
    rgb = cv2.remap(pano.rgb, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    c = np.floor(col + 0.5).astype(np.int64) % width
    r = np.clip(np.floor(row + 0.5).astype(np.int64), 0, pano.rgb.shape[0] - 1)
    return RenderedPhoto(rgb=rgb, instance_ids=pano.instance_ids[r, c].astype(np.int32),
                         classes=pano.classes[r, c].astype(np.uint8), camera=camera, image_id=image_id)
