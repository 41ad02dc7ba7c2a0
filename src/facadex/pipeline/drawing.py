"""Pictures for the report: openings drawn on rectified façades and on panorama views.

Every picture carries axes with units: the rectified façade in wall metres (u along the
wall, v up), drawn inside the picture so that it keeps its 20 px per metre; the panorama
crop in the image's own azimuth and elevation (degrees; azimuth 0 = the image's centre
column) and the paper's perspective crop in pixels, in a white margin.
"""

from __future__ import annotations

import itertools

import cv2
import numpy as np

from facadex.citymodel.facade import Facade
from facadex.citymodel.opening import Opening
from facadex.fileio import atomic_write_bytes
from facadex.geometry.spherical import SphericalCamera, angles_to_pixel
from facadex.panorama.rectified import RectifiedFacade

COLOURS = {"window": (0, 200, 255), "door": (255, 80, 0), "raw": (255, 255, 0), "outline": (255, 255, 255)}
DIMMED = (90, 90, 90)
# what each colour of the pictures means (RGB, text): the report shows this one legend
LEGEND = (
    (COLOURS["window"], "window (after regularisation and fusion)"),
    (COLOURS["door"], "door"),
    (COLOURS["raw"], "raw detection (thin, before regularisation)"),
    (COLOURS["outline"], "façade outline (panorama view)"),
    (DIMMED, "dimmed: hidden by another building, the car or outside the panorama"),
)


_FONT = cv2.FONT_HERSHEY_SIMPLEX
_MARGIN_LEFT, _MARGIN_BOTTOM, _MARGIN_TOP = 40, 34, 16


def nice_step(span: float, max_ticks: int = 8) -> float:
    """The smallest of 1, 2, 5 × 10^k that puts at most ``max_ticks`` ticks over ``span``.

    >>> nice_step(7.3), nice_step(38.0), nice_step(700.0)
    (1.0, 5.0, 100.0)
    """
    raw = max(span, 1e-9) / max_ticks
    base = 10.0 ** np.floor(np.log10(raw))
    return float(next(m * base for m in (1, 2, 5, 10) if m * base >= raw))


def with_axes(img: np.ndarray, x_ticks, y_ticks, x_title: str, y_title: str) -> np.ndarray:
    """``img`` in a white margin with tick marks, tick labels and axis titles.

    ``x_ticks`` / ``y_ticks``: ``(pixel position in img, label)`` pairs; titles in ASCII
    (OpenCV's fonts), units in them.
    """
    h, w = img.shape[:2]
    top, left = _MARGIN_TOP, _MARGIN_LEFT
    out = np.full((top + h + _MARGIN_BOTTOM, left + w, 3), 255, np.uint8)
    out[top:top + h, left:] = img
    ink = (40, 40, 40)
    bottom = top + h
    cv2.line(out, (left - 1, top), (left - 1, bottom), ink, 1)
    cv2.line(out, (left - 1, bottom), (left + w, bottom), ink, 1)
    for x, label in x_ticks:
        if 0 <= x < w:
            xi = round(x) + left
            cv2.line(out, (xi, bottom), (xi, bottom + 4), ink, 1)
            size = cv2.getTextSize(label, _FONT, 0.35, 1)[0][0]
            cv2.putText(out, label, (xi - size // 2, bottom + 15), _FONT, 0.35, ink, 1, cv2.LINE_AA)
    for y, label in y_ticks:
        if 0 <= y < h:
            yi = round(y) + top
            cv2.line(out, (left - 5, yi), (left - 1, yi), ink, 1)
            size = cv2.getTextSize(label, _FONT, 0.35, 1)[0][0]
            cv2.putText(out, label, (left - 7 - size, yi + 4), _FONT, 0.35, ink, 1, cv2.LINE_AA)
    size = cv2.getTextSize(x_title, _FONT, 0.4, 1)[0][0]
    cv2.putText(out, x_title, (left + max((w - size) // 2, -left + 2), bottom + 30), _FONT, 0.4, ink, 1, cv2.LINE_AA)
    cv2.putText(out, y_title, (2, 12), _FONT, 0.4, ink, 1, cv2.LINE_AA)
    return out


def _halo_text(img, text, org, scale=0.3):
    """Dark text on a white halo: readable on any picture without covering it."""
    cv2.putText(img, text, org, _FONT, scale, (255, 255, 255), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, _FONT, scale, (20, 20, 20), 1, cv2.LINE_AA)


def ruler_inside(img: np.ndarray, x_ticks, y_ticks, x_title: str, y_title: str) -> np.ndarray:
    """Axes drawn inside the picture (ticks on its bottom and left edges, haloed labels), so
    that its size (and scale: the rectified façade's 20 px per metre) stays as it is."""
    out = img.copy()
    h, w = out.shape[:2]
    title_w = cv2.getTextSize(x_title, _FONT, 0.3, 1)[0][0]
    for x, label in x_ticks:
        if 0 <= x < w - title_w - 8:
            xi = round(x)
            cv2.line(out, (xi, h - 1), (xi, h - 6), (255, 255, 255), 3)
            cv2.line(out, (xi, h - 1), (xi, h - 6), (20, 20, 20), 1)
            size = cv2.getTextSize(label, _FONT, 0.3, 1)[0][0]
            _halo_text(out, label, (xi - size // 2, h - 9))
    for y, label in y_ticks:
        if 12 <= y < h - 12:
            yi = round(y)
            cv2.line(out, (0, yi), (5, yi), (255, 255, 255), 3)
            cv2.line(out, (0, yi), (5, yi), (20, 20, 20), 1)
            _halo_text(out, label, (8, yi + 3))
    _halo_text(out, x_title, (max(w - title_w - 3, 0), h - 4))
    _halo_text(out, y_title, (2, 9))
    return out


def _ticks(lo: float, hi: float, to_px, fmt="{:g}"):
    step = nice_step(hi - lo)
    values = np.arange(np.ceil(lo / step) * step, hi + 1e-9, step)
    return [(float(to_px(v)), fmt.format(round(float(v), 6) + 0.0)) for v in values]  # + 0.0: no "-0"


def rectified_axes(img: np.ndarray, rect: RectifiedFacade) -> np.ndarray:
    """Wall metres on a rectified picture (drawn inside it): u along the bottom, v up the left."""
    h, w = img.shape[:2]
    u0, v1 = rect.u_min, rect.v_max
    u1, v0 = u0 + w / rect.px_per_m, v1 - h / rect.px_per_m
    xt = _ticks(u0, u1, lambda u: (u - u0) * rect.px_per_m - 0.5)
    yt = _ticks(v0, v1, lambda v: (v1 - v) * rect.px_per_m - 0.5)
    return ruler_inside(img, xt, yt, "u (m)", "v (m)")


def draw_on_rectified(rect: RectifiedFacade, openings: list[Opening], raw_px: list[np.ndarray] = ()) -> np.ndarray:
    """The rectified image, invalid pixels dimmed, raw detections thin, openings thick,
    wall metres on the axes."""
    img = rect.image.copy()
    img[~rect.valid] = (img[~rect.valid] * 0.35).astype(np.uint8)
    for poly in raw_px:
        cv2.polylines(img, [np.round(poly).astype(np.int32)], True, COLOURS["raw"], 1, cv2.LINE_AA)
    for o in openings:
        px = rect.uv_to_px(o.polygon_uv)
        cv2.polylines(img, [np.round(px).astype(np.int32)], True, COLOURS[o.kind], 2, cv2.LINE_AA)
    return rectified_axes(img, rect)


def _densify(poly: np.ndarray, step: float) -> np.ndarray:
    closed = np.vstack([poly, poly[:1]])
    pts = []
    for a, b in itertools.pairwise(closed):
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
    shift = round(w / 2 - centre_col)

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

    poly(out_px, COLOURS["outline"], 1)
    for o in openings:
        poly(to_px(o.polygon_uv), COLOURS[o.kind], 2)
    # the image's own angles: column → azimuth from the centre column, row → elevation
    h = image.shape[0]
    az_lo = ((x0 - shift) / w - 0.5) * 360.0
    az_hi = az_lo + (x1 - x0) / w * 360.0
    el_hi, el_lo = (0.5 - y0 / h) * 180.0, (0.5 - y1 / h) * 180.0

    def az_px(a):
        col = float(angles_to_pixel(np.radians(a), 0.0, w)[0])
        return (((col + shift) % w) - x0) * scale

    def el_px(e):
        return (float(angles_to_pixel(0.0, np.radians(e), w)[1]) - y0) * scale

    return with_axes(crop, _ticks(az_lo, az_hi, az_px, "{:g}"), _ticks(el_lo, el_hi, el_px, "{:g}"),
                     "azimuth (deg)", "elevation (deg)")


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
    h, w = img.shape[:2]
    return with_axes(img, _ticks(0, w, lambda x: x), _ticks(0, h, lambda y: y), "x (px)", "y (px)")


def write_image(path, rgb: np.ndarray, quality: int = 85) -> None:
    """JPEG/PNG by extension, written atomically."""
    ext = str(path).rsplit(".", 1)[-1].lower()
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if ext in ("jpg", "jpeg") else []
    ok, buf = cv2.imencode("." + ext, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise ValueError(f"cannot encode image for {path}")
    atomic_write_bytes(path, buf.tobytes())
