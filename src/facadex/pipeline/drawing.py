"""Pictures for the report: openings drawn on rectified façades and on panorama views."""

from __future__ import annotations

import cv2
import numpy as np

from facadex.citymodel.facade import Facade
from facadex.citymodel.opening import Opening
from facadex.fileio import atomic_write_bytes
from facadex.geometry.spherical import SphericalCamera
from facadex.panorama.rectified import RectifiedFacade

COLOURS = {"window": (0, 200, 255), "door": (255, 80, 0), "raw": (255, 255, 0)}


def draw_on_rectified(rect: RectifiedFacade, openings: list[Opening], raw_px: list[np.ndarray] = ()) -> np.ndarray:
    """The rectified image, invalid pixels dimmed, raw detections thin, openings thick."""
    img = rect.image.copy()
    img[~rect.valid] = (img[~rect.valid] * 0.35).astype(np.uint8)
    for poly in raw_px:
        cv2.polylines(img, [np.round(poly).astype(np.int32)], True, COLOURS["raw"], 1, cv2.LINE_AA)
    for o in openings:
        px = rect.uv_to_px(o.polygon_uv)
        cv2.polylines(img, [np.round(px).astype(np.int32)], True, COLOURS[o.kind], 2, cv2.LINE_AA)
    return img


def _densify(poly: np.ndarray, step: float) -> np.ndarray:
    closed = np.vstack([poly, poly[:1]])
    pts = []
    for a, b in zip(closed[:-1], closed[1:]):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
        pts.append(a + (b - a) * np.linspace(0, 1, n, endpoint=False)[:, None])
    return np.vstack(pts)


def draw_on_panorama(image: np.ndarray, camera: SphericalCamera, facade: Facade, openings: list[Opening],
                     *, margin_px: int = 40, max_width: int = 1200) -> np.ndarray:
    """A crop of the panorama around the façade, façade outline and openings re-projected.

    Edges are densified before projection because straight 3D lines are curves in an
    equirectangular image. The panorama is rolled so the façade does not straddle the seam.
    """
    cam = camera.with_width(image.shape[1]) if camera.width != image.shape[1] else camera
    w = image.shape[1]
    outline = cam.project(facade.to_local(_densify(facade.polygon_uv, 0.25)))
    centre_col = float(np.nanmedian(outline[0]))
    shift = int(round(w / 2 - centre_col))

    def to_px(poly_uv):
        col, row, _ = cam.project(facade.to_local(_densify(poly_uv, 0.1)))
        return np.stack([(col + shift) % w, row], axis=-1)

    out_px = to_px(facade.polygon_uv)
    x0, y0 = np.floor(out_px.min(axis=0)).astype(int) - margin_px
    x1, y1 = np.ceil(out_px.max(axis=0)).astype(int) + margin_px
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, w), min(y1, image.shape[0])
    cols = (np.arange(x0, x1) - shift) % w  # the rolled panorama's columns, without rolling it all
    crop = np.ascontiguousarray(image[y0:y1][:, cols])
    scale = min(1.0, max_width / max(crop.shape[1], 1))
    if scale < 1.0:
        crop = cv2.resize(crop, (int(crop.shape[1] * scale), int(crop.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    off = np.array([x0, y0], float)

    def poly(p, colour, thick):
        pts = np.round((p - off) * scale).astype(np.int32)
        cv2.polylines(crop, [pts], True, colour, thick, cv2.LINE_AA)

    poly(out_px, (255, 255, 255), 1)
    for o in openings:
        poly(to_px(o.polygon_uv), COLOURS[o.kind], 2)
    return crop


def draw_on_crop(crop, facade: Facade, openings: list[Opening], raw_px: list[np.ndarray] = ()) -> np.ndarray:
    """The paper baseline's perspective crop: raw detections thin, and the openings (found
    through the paper's estimated camera) re-projected through the crop's TRUE camera, so
    the picture shows where they really land."""
    img = crop.image.copy()
    outside = ~(crop.valid & crop.facade_mask)
    img[outside] = (img[outside] * 0.35).astype(np.uint8)
    for poly in raw_px:
        cv2.polylines(img, [np.round(poly).astype(np.int32)], True, COLOURS["raw"], 1, cv2.LINE_AA)
    for o in openings:
        xy, depth = crop.camera.project(facade.to_local(_densify(o.polygon_uv, 0.1)))
        if np.all(depth > 0):
            cv2.polylines(img, [np.round(xy).astype(np.int32)], True, COLOURS[o.kind], 2, cv2.LINE_AA)
    return img


def write_image(path, rgb: np.ndarray, quality: int = 85) -> None:
    """JPEG/PNG by extension, written atomically."""
    ext = str(path).rsplit(".", 1)[-1].lower()
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if ext in ("jpg", "jpeg") else []
    ok, buf = cv2.imencode("." + ext, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise ValueError(f"cannot encode image for {path}")
    atomic_write_bytes(path, buf.tobytes())
