"""Which panorama pixels show the scene: the nadir mask band and uniform nadir blobs.

Many sources cover the camera's own vehicle at the bottom of the panorama: the City of
Amsterdam images carry a pure black band (from about 0.78·H down, with a wavy upper
edge); other sources paint a uniform grey/colour cap or a blurred blob. Sampling a façade
from those pixels would put black "openings" on the wall, so rectification masks them.

:func:`usable_mask` finds the blob as the connected region, in the lower half of the
image, of pixels close to the bottom row's colour and locally flat (low variance), that
touches the bottom row; holes inside it (a logo on a nadir cap) are filled and the edge
grown by a few pixels to cover JPEG ringing. A bottom row that is not uniform means there
is no blob, and every pixel is usable.

The search runs on a copy reduced to ``work_width`` columns and the edge is refined at
full resolution, so an 8000 × 4000 image costs tens of milliseconds.

**Model defects.** City models are approximate, and their flaws must not mask a wall that
the panorama shows. :func:`close_notches` fills the narrow notches that sliver triangles
of a source mesh cut into a façade's outline (a real wall does not have a 1–2 m slot down
its height); :func:`drop_small_self_occlusion` keeps a façade's own mesh from hiding thin
strips of it (sliver pieces a little in front of the fitted wall plane, a leaning wall),
while a real part of the building in front of it (a wing, a bay of several metres) still
hides it.
"""

from __future__ import annotations

import cv2
import numpy as np
import shapely
from shapely.geometry import Polygon, box

from facadex.errors import ImageError

#: Notches of a façade outline narrower than this are model defects (sliver triangles).
MAX_NOTCH_M = 2.5
#: Self-occlusion (the façade's own building) thinner than this is a mesh defect.
MIN_SELF_OCCLUSION_M = 1.0


def _check_image(image) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ImageError(f"expected an RGB uint8 image of shape (H, W, 3); got {img.dtype} {img.shape}")
    if img.shape[0] < 4 or img.shape[1] < 8:
        raise ImageError(f"image {img.shape} is too small to look for a nadir mask")
    return img


def _nadir_reference(bottom: np.ndarray, flat_std: float) -> np.ndarray | None:
    """Median colour of the bottom rows if they are uniform, else None."""
    flat = bottom.reshape(-1, 3).astype(np.float32)
    if float(flat.std(axis=0).max()) > flat_std:
        return None
    return np.median(flat, axis=0)


def _fill_holes_open_below(mask: np.ndarray) -> np.ndarray:
    """``mask`` with its holes filled, a hole being a False region (4-connected) that
    touches neither the left, right nor top edge: scipy's ``binary_fill_holes`` of
    ``mask`` with a True row added below, by one flood fill from a frame around it."""
    h, w = mask.shape
    frame = np.zeros((h + 3, w + 2), np.uint8)  # a False frame around mask + a True row
    frame[1 : h + 1, 1 : w + 1] = mask
    frame[h + 1, 1 : w + 1] = 1
    cv2.floodFill(frame, None, (0, 0), 2, flags=4)  # every False pixel the frame reaches
    return frame[1 : h + 1, 1 : w + 1] != 2


def nadir_invalid_mask(
    image,
    *,
    tol: float = 12.0,
    flat_std: float = 6.0,
    work_width: int = 1024,
    grow_px: int = 2,
    max_width: int | None = None,
) -> np.ndarray:
    """``(H, W)`` bool, True on the nadir blob (the complement of :func:`usable_mask`).

    Parameters
    ----------
    image : (H, W, 3) uint8
    tol : float
        Largest per-channel difference from the bottom row's colour, 0–255.
    flat_std : float
        Largest local standard deviation (5 × 5, grey) inside the blob, and largest spread
        of the bottom rows for them to count as a blob at all.
    work_width : int
        Width of the reduced copy the connected region is searched on.
    grow_px : int
        Full-resolution pixels added around the blob (JPEG ringing at its edge).
    max_width : int, optional
        Find the mask on the image reduced by a whole factor ``f`` to at most this many
        columns, ``(H // f, 2 · (H // f))`` (area average), and return it at that size:
        its cost at full resolution grows with the image, and callers sample it at their
        own scale. "Full resolution" above then means the reduced copy's.
    """
    img = _check_image(image)
    H, W = img.shape[:2]
    f = 1 if max_width is None else -(-W // int(max_width))
    if f > 1:
        h = H // f
        if h < 4:
            raise ImageError(f"image {img.shape} reduced to {max_width} px wide is too small to look for a nadir mask")
        top = h // 2
        if h * f == H and W == 2 * H:
            # a whole factor both ways: reduced row r averages source rows f·r … f·r + f − 1,
            # so the lower half (all the search reads) is reduced alone, to the same pixels
            lower = cv2.resize(img[top * f :], (2 * h, h - top), interpolation=cv2.INTER_AREA)
        else:
            lower = cv2.resize(img, (2 * h, h), interpolation=cv2.INTER_AREA)[top:]
        H, W = h, 2 * h
    else:
        top = H // 2
        lower = img[top:]
    out = np.zeros((H, W), dtype=bool)
    scale = max(1, int(np.ceil(W / work_width)))
    small = cv2.resize(lower, (max(1, W // scale), max(1, lower.shape[0] // scale)), interpolation=cv2.INTER_AREA) if scale > 1 else lower
    h, w = small.shape[:2]
    bottom_rows = max(1, h // 100)
    ref = _nadir_reference(small[h - bottom_rows :], flat_std)
    if ref is None:
        return out
    # |pixel - ref| <= t in every channel, as one cv2.inRange on the uint8 image: the
    # pixels are integers, so the float bounds round inwards without changing the test
    # (numpy reduces a length-3 last axis ~25x slower than this)
    def near(img, t):
        lo, hi = tuple(float(x) for x in np.ceil(ref - t)), tuple(float(x) for x in np.floor(ref + t))
        return cv2.inRange(img, lo, hi) > 0

    channels = [c.astype(np.float32) for c in cv2.split(small)]
    gray = (channels[0] + channels[1] + channels[2]) / 3.0
    mean = cv2.blur(gray, (5, 5), borderType=cv2.BORDER_REFLECT)
    sq = cv2.blur(gray * gray, (5, 5), borderType=cv2.BORDER_REFLECT)
    std = np.sqrt(np.maximum(sq - mean * mean, 0.0))
    cand = near(small, tol) & (std <= flat_std)
    n, labels = cv2.connectedComponents(cand.view(np.uint8), connectivity=8)
    if n <= 1:
        return out
    touching = np.unique(labels[h - 1][cand[h - 1]])
    blob = np.isin(labels, touching[touching > 0])
    if not blob.any():
        return out
    # Fill holes, regions open to the bottom edge included (as if a True row lay below)
    blob = _fill_holes_open_below(blob)
    # The flatness test (5 × 5 window) pulls the blob ~2 px inside its true edge: the
    # rim three reduced pixels around it is decided per full-resolution pixel by colour.
    kernel = np.ones((3, 3), np.uint8)
    outer = cv2.dilate(blob.view(np.uint8), kernel, iterations=3).view(bool)
    inner = cv2.erode(blob.view(np.uint8), kernel, iterations=1).view(bool)
    # Only rows from the blob's top (less a margin) down need full-resolution work.
    r_small = int(np.argmax(outer.any(axis=1)))
    r0 = max(0, r_small * scale - grow_px - scale)
    sub = lower[r0:]
    if scale > 1:
        # Within the uncertain rim (outer, not inner), decide per full-resolution pixel by
        # colour: rows r0.. of the full image are rows r0 // scale.. of the reduced one
        size = (W, lower.shape[0])
        outer_f = cv2.resize(outer.view(np.uint8), size, interpolation=cv2.INTER_NEAREST)[r0:].view(bool)
        inner_f = cv2.resize(inner.view(np.uint8), size, interpolation=cv2.INTER_NEAREST)[r0:].view(bool)
        full = inner_f | (outer_f & near(sub, 2 * tol))
    else:
        full = blob[r0:] | ((outer & ~blob)[r0:] & near(sub, 2 * tol))
    if grow_px > 0:
        k = 2 * grow_px + 1
        full = cv2.dilate(full.view(np.uint8), np.ones((k, k), np.uint8), iterations=1).view(bool)
    out[top + r0 :] = full
    return out


def usable_mask(image, **kwargs) -> np.ndarray:
    """``(H, W)`` bool, True where a pixel shows the scene (not the nadir mask or blob).

    Keyword arguments go to :func:`nadir_invalid_mask`.

    Examples
    --------
    >>> img = np.full((50, 100, 3), 120, np.uint8)
    >>> img += np.random.default_rng(0).integers(0, 60, img.shape, dtype=np.uint8)
    >>> img[40:] = 0                                     # a black band, the last 10 rows
    >>> m = usable_mask(img, grow_px=0)
    >>> bool(m[:40].all()), bool(m[40:].any())
    (True, False)
    """
    inv = nadir_invalid_mask(image, **kwargs)
    return np.logical_not(inv, out=inv)


def nadir_cutoff_el_rad(image=None, *, mask=None, per_column: bool = False, **kwargs):
    """Elevation (radians) above which every pixel is usable.

    Parameters
    ----------
    image : (H, W, 3) uint8, optional
        Used to compute the mask when ``mask`` is not given.
    mask : (H, W) bool, optional
        A :func:`usable_mask` result.
    per_column : bool
        Return one cutoff per column, ``(W,)``, instead of the highest over all columns.

    Returns
    -------
    float or (W,) float64
        The elevation of the upper edge of the highest unusable pixel
        (``el = (0.5 − (row − 0.5) / H) · π``); ``−π/2`` where nothing is masked.
    """
    if mask is None:
        if image is None:
            raise ImageError("nadir_cutoff_el_rad needs an image or a mask")
        mask = usable_mask(image, **kwargs)
    bad = ~np.asarray(mask, dtype=bool)
    H = bad.shape[0]
    any_bad = bad.any(axis=0)
    first = np.where(any_bad, np.argmax(bad, axis=0), H)  # topmost unusable row per column
    el = np.where(any_bad, (0.5 - (first - 0.5) / H) * np.pi, -np.pi / 2)
    return el if per_column else float(el.max())


# ---------------------------------------------------------------------------- model defects
def close_notches(polygon_uv, max_width_m: float = MAX_NOTCH_M) -> np.ndarray:
    """A façade outline with its notches narrower than ``max_width_m`` filled.

    A morphological closing (grow by half the width, shrink back, mitred corners), kept
    inside the outline's bounding box: convex outlines and wide recesses come back as they
    were, a slot cut by sliver triangles is filled. Returns the exterior ring, counter-
    clockwise, not closed; the outline itself where the closing does not give one polygon.

    >>> slot = [[0, 0], [10, 0], [10, 8], [6, 8], [5.5, 2], [5, 8], [0, 8]]
    >>> sorted(close_notches(slot).round(6).tolist())
    [[0.0, 0.0], [0.0, 8.0], [10.0, 0.0], [10.0, 8.0]]
    """
    poly = np.asarray(polygon_uv, dtype=np.float64)
    p = Polygon(poly)
    if not p.is_valid:
        p = shapely.make_valid(p).buffer(0)
    r = 0.5 * float(max_width_m)
    if p.is_empty or r <= 0:
        return poly
    closed = p.buffer(r, join_style="mitre", mitre_limit=10.0).buffer(-r, join_style="mitre", mitre_limit=10.0)
    closed = closed.intersection(box(*p.bounds)).union(p)
    if closed.geom_type != "Polygon" or closed.area < p.area - 1e-9:
        return poly
    closed = shapely.geometry.polygon.orient(closed.simplify(1e-6), 1.0)
    return np.asarray(closed.exterior.coords, dtype=np.float64)[:-1]


def drop_small_self_occlusion(occluded: np.ndarray, by_others: np.ndarray, step_m: float,
                              min_width_m: float = MIN_SELF_OCCLUSION_M) -> np.ndarray:
    """Occlusion mask without the parts only the façade's own building hides that are thinner
    than ``min_width_m`` (a morphological opening of those parts on a grid of ``step_m``).

    >>> occ = np.zeros((12, 12), bool); occ[:, 9] = True; occ[2:10, 0:6] = True  # a strip, a wing
    >>> drop_small_self_occlusion(occ, np.zeros_like(occ), 0.25).sum(axis=0).tolist()
    [8, 8, 8, 8, 8, 8, 0, 0, 0, 0, 0, 0]
    >>> drop_small_self_occlusion(occ, occ, 0.25).sum(axis=0).tolist()  # other buildings: all stays
    [8, 8, 8, 8, 8, 8, 0, 0, 0, 12, 0, 0]
    """
    own = np.asarray(occluded, bool) & ~np.asarray(by_others, bool)
    k = int(round(min_width_m / step_m)) | 1  # odd: an even kernel shifts the mask
    if k < 3 or not own.any():
        return np.asarray(occluded, bool)
    kept = cv2.morphologyEx(own.astype(np.uint8), cv2.MORPH_OPEN, np.ones((k, k), np.uint8)).astype(bool)
    return np.asarray(by_others, bool) | kept
