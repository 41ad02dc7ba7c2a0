"""Masks to openings: the post-processing shared by the ONNX and classical backends.

Input: per-pixel class probabilities ``(3, H, W)`` (background, window, door) of a
rectified façade image, its validity mask and its pixel size. Output:
:class:`~facadex.detect.base.Detection` instances. The steps, each with a knob in
:class:`PostprocessConfig`:

1. **Opening mask**: ``P(window) + P(door) ≥ threshold``, cleaned by a morphological
   opening of ``open_m`` metres.
2. **Components**, then **invalid areas**: a component whose pixels lie mostly
   (``> max_invalid_fraction``) under the invalid mask is dropped; the rest keep only
   their valid pixels, so no opening extends into what was not seen.
3. **Touching neighbours split**: holes are filled (panes, mullions and transoms inside an
   opening stay one opening), then the component's column (row) fill profile is searched
   for a neck narrower than ``valley_ratio`` of the peaks on both sides with at least
   ``min_part_m`` on each side; the component is cut there and the parts are searched
   again (two windows that the mask joined by a lintel, a sill or a thin bridge). With
   ``soft_split_ratio`` set, the parts are then also cut where the *probability* profile
   dips below that fraction of its peaks on both sides (two windows the mask merged over a
   narrow pier); off by default, since glazing bars inside one window dip too.
4. **Shape**: the robust rectangle of a part is the span of rows / columns whose fill
   reaches ``extent_fraction`` of the part's fullest row / column (a stray pixel does not
   move an edge). Edges are then refined to the strongest image-gradient line within
   ``refine_m`` (the paper's corner step, done on edges) when that line is clearly
   stronger than its surroundings and does not step into invalid pixels. When the part
   fills less than ``rect_fill_min`` of its rectangle, or its top corners are empty while
   the top middle is filled (an arched top; three empty corners: a round window, see
   :func:`is_rectangular`), it becomes a simplified contour polygon instead (tolerance
   ``polygon_tol_m``).
5. **Kind**: door when the door probability outweighs the window probability in the part
   *and* the part touches the bottom of the visible façade (within ``door_bottom_m``) or
   is at least ``door_min_tall_m`` tall; otherwise window.
6. **The outer outline** (``grow_to_frame``; docs/conventions.md: an opening is the hole
   in the wall, whatever fills it). A mask often covers the glass only: the pane of a
   window whose frame also holds an opaque panel, or the pane inside a wide frame. The wall
   is told by its colour: the façade's pixels away from every opening mask, smoothed over
   ``frame_smooth_m`` (brick and mortar become one colour), give a median colour; a pixel
   whose smoothed colour and 3 × 3 median colour are both farther from it than ``frame_wall_factor`` × the median wall pixel's distance is not wall. Each rectangle edge then moves
   outwards, a pixel line at a time, while that line (across the middle of the opening) is
   mostly (``frame_line_fraction``) not wall *and* the wall resumes just beside the
   opening at that line (a frame ends sideways; a string course or a band of a different
   colour runs on, and stops the growth), never into invalid pixels or another opening. An
   edge moves only where the wall resumes within ``frame_grow_m`` (up, down, sideways): a
   frame edge was found; a shutter or a dark doorway wider than that leaves it. A single
   line is not a frame: a resampled edge is soft over about a pixel, so a mask's edge
   often has one mixed line beyond it. Pieces of one frame that grew into each
   other (glass above a panel found as two) become one opening. Before the growth,
   **pieces of one opening cut apart at a glazing bar** join again: two boxes side by
   side (or stacked) that overlap by half the smaller one across a gap of at most
   ``frame_merge_gap_m``, where at least ``frame_merge_fraction`` of the gap is not wall
   (a bar of the frame, not a pier, which has the wall's colour; the glass high-rise of
   the CMP validation split loses its panes' halves this way) or, with
   ``frame_merge_prob`` set, two pieces of the same kind whose gap keeps a mean opening
   probability of at least that: the probability split (``soft_split_ratio``) cuts at any
   valley below its ratio of the peaks, and a valley that stays that high is a glazing bar
   the model half saw, not a pier. The share of the outline
   that the mask covered is the opening's ``glazing_fraction``.
7. **Plausible sizes in metres** (:data:`SIZE_LIMITS_M`): windows ≥ 0.3 m wide (ribbon
   windows run along whole floors) and 0.3–6 m tall, doors 0.6–4 m wide and 1.5–5 m tall, any opening ≥ 0.2 m²; a "door" out
   of its limits is judged as a window, and what fits neither is dropped.

Polygons are in pixel coordinates ``(x=col, y=row)``, pixel centres at integers, so a
rectangle covering columns ``c0..c1`` spans ``x ∈ [c0 − 0.5, c1 + 0.5]``. Vertices run
counter-clockwise in the façade's (u, v) frame, i.e. clockwise on screen (y down).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from facadex.detect.base import Detection
from facadex.errors import InputError

#: (width min, width max, height min, height max) in metres, per kind. A window has no
#: widest size: ribbon windows run along whole floors (as
#: :class:`facadex.reconstruct.regularise.RegulariseOptions` allows).
SIZE_LIMITS_M = {"window": (0.3, float("inf"), 0.3, 6.0), "door": (0.6, 4.0, 1.5, 5.0)}
MIN_AREA_M2 = 0.2
MIN_WALL_DISTANCE = 8.0  # CIE Lab units: below this, colours count as one (a flat synthetic wall)


@dataclass(frozen=True)
class PostprocessConfig:
    threshold: float = 0.5
    open_m: float = 0.1
    max_invalid_fraction: float = 0.5
    valley_ratio: float = 0.55
    min_part_m: float = 0.3
    extent_fraction: float = 0.5
    refine_edges: bool = True
    refine_m: float = 0.1
    rect_fill_min: float = 0.8
    polygon_tol_m: float = 0.05
    door_bottom_m: float = 0.6
    door_min_tall_m: float = 1.8
    min_score: float = 0.3
    soft_split_ratio: float | None = None
    grow_to_frame: bool = True
    frame_smooth_m: float = 0.15
    frame_wall_factor: float = 2.5
    frame_line_fraction: float = 0.5
    frame_grow_m: tuple[float, float, float] = (0.4, 1.2, 0.25)  # up, down, each side
    frame_merge_gap_m: float = 0.2
    frame_merge_fraction: float = 0.8
    #: Join pieces also across a gap whose mean opening probability reaches this (None: off).
    frame_merge_prob: float | None = None


def check_inputs(image: np.ndarray | None, valid: np.ndarray, m_per_px: float, shape=None):
    """Validate the detector inputs named in :mod:`facadex.detect.base`; returns (H, W)."""
    valid = np.asarray(valid)
    if valid.ndim != 2:
        raise InputError(f"valid must be (H, W) bool; got shape {valid.shape}")
    if image is not None:
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise InputError(f"image must be (H, W, 3) uint8 RGB; got {image.shape} {image.dtype}")
        if image.shape[:2] != valid.shape:
            raise InputError(f"image {image.shape[:2]} and valid {valid.shape} differ in size")
    if shape is not None and tuple(shape) != valid.shape:
        raise InputError(f"label image {tuple(shape)} and valid {valid.shape} differ in size")
    if not (np.isfinite(m_per_px) and m_per_px > 0):
        raise InputError(f"m_per_px must be a positive number; got {m_per_px!r}")
    return valid.shape


def rectangle_px(c0: float, r0: float, c1: float, r1: float) -> np.ndarray:
    """Rectangle polygon covering pixel columns ``c0..c1`` and rows ``r0..r1`` (inclusive).

    >>> rectangle_px(2, 3, 4, 5).tolist()
    [[1.5, 5.5], [4.5, 5.5], [4.5, 2.5], [1.5, 2.5]]
    """
    x0, x1, y0, y1 = c0 - 0.5, c1 + 0.5, r0 - 0.5, r1 + 0.5
    return np.array([[x0, y1], [x1, y1], [x1, y0], [x0, y0]], dtype=np.float64)


def polygon_area(poly: np.ndarray) -> float:
    """Unsigned shoelace area."""
    x, y = poly[:, 0], poly[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


# ---------------------------------------------------------------------------- splitting
def _valley_cut(profile: np.ndarray, ratio: float, min_part: int) -> int | None:
    """Index to cut a 1-D profile at its deepest qualifying valley, or None."""
    n = len(profile)
    if n < 2 * min_part + 1:
        return None
    # no cut can qualify (``min >= ratio * profile.max()`` in float32, as numpy >= 2 computes
    # a Python float times a float32 scalar — hence numpy >= 2 in pyproject.toml): tested on a
    # list, numpy's per-call cost dominating on the short profiles of a façade's parts, in
    # double precision, which differs from the float32 product by < 1e-6 of it; the float32
    # product itself only in that band
    values = profile.tolist()
    low, top = min(values[min_part:n - min_part]), ratio * max(values)
    if low >= top * (1 + 1e-6) or (low >= top * (1 - 1e-6)
                                   and low >= np.float32(ratio) * np.float32(max(values))):
        return None
    left_max = np.maximum.accumulate(profile)
    right_max = np.maximum.accumulate(profile[::-1])[::-1]
    idx = np.arange(n)
    ok = (idx >= min_part) & (idx < n - min_part)
    depth = np.minimum(left_max, right_max)
    ok &= profile < ratio * depth
    if not ok.any():
        return None
    score = np.where(ok, profile / np.maximum(depth, 1e-9), np.inf)
    best = np.flatnonzero(score <= score.min() + 1e-6)
    run = best[best - best[0] == np.arange(len(best))]  # the first run of minima
    return int((run[0] + run[-1] + 1) // 2)


def split_component(support: np.ndarray, min_part: int, ratio: float, depth: int = 0) -> list[tuple[slice, slice]]:
    """Recursively cut a (h, w) support map (boolean, binary or soft) at profile valleys.

    Returns the parts as (row slice, column slice) windows of ``support``.

    >>> s = np.zeros((10, 21)); s[:, :10] = 1; s[:, 11:] = 1; s[:, 10] = 0.2
    >>> [(p[1].start, p[1].stop) for p in split_component(s, 3, 0.55)]
    [(0, 10), (10, 21)]
    """
    h, w = support.shape
    if depth > 6 or h == 0 or w == 0:
        return [(slice(0, h), slice(0, w))]
    # the means (sum / count, as numpy's mean does it), in float32 also for a boolean support
    col = np.add.reduce(support, axis=0, dtype=np.float32) / h
    row = np.add.reduce(support, axis=1, dtype=np.float32) / w
    cut_c = _valley_cut(col, ratio, min_part)
    cut_r = _valley_cut(row, ratio, min_part)
    # the deeper valley first
    cands = []
    if cut_c is not None:
        cands.append((col[cut_c] / max(col.max(), 1e-9), 1, cut_c))
    if cut_r is not None:
        cands.append((row[cut_r] / max(row.max(), 1e-9), 0, cut_r))
    if not cands:
        return [(slice(0, h), slice(0, w))]
    _, axis, cut = min(cands)
    out = []
    if axis == 1:
        for a, b in ((0, cut), (cut, w)):
            for rs, cs in split_component(support[:, a:b], min_part, ratio, depth + 1):
                out.append((rs, slice(cs.start + a, cs.stop + a)))
    else:
        for a, b in ((0, cut), (cut, h)):
            for rs, cs in split_component(support[a:b, :], min_part, ratio, depth + 1):
                out.append((slice(rs.start + a, rs.stop + a), cs))
    return out


# ---------------------------------------------------------------------------- shapes
def robust_extent(mask: np.ndarray, fraction: float) -> tuple[int, int, int, int] | None:
    """``(r0, r1, c0, c1)`` inclusive: rows / columns filled ≥ fraction of the fullest one."""
    # counts as Python lists: for the small parts of a façade, list scans beat array calls
    rows = np.add.reduce(mask, axis=1, dtype=np.intp).tolist()
    cols = np.add.reduce(mask, axis=0, dtype=np.intp).tolist()
    if max(rows) == 0:
        return None

    def span(counts):  # the first and the last index filled to the floor, scanned from each end
        floor = fraction * max(counts)
        first = next(i for i, v in enumerate(counts) if v >= floor)
        last = len(counts) - 1 - next(i for i, v in enumerate(reversed(counts)) if v >= floor)
        return first, last

    (r0, r1), (c0, c1) = span(rows), span(cols)
    return r0, r1, c0, c1


def _refine_edge(grad_line: np.ndarray, pos: float, reach: int, lo: float, hi: float) -> float:
    """Move an edge at boundary ``pos`` (between pixels) to the strongest gradient nearby.

    ``grad_line[k]`` is the mean gradient across the boundary between pixel k and k+1.
    """
    k0 = int(round(pos - 0.5))  # boundary index: between pixel k0 and k0 + 1
    a, b = max(0, k0 - reach), min(len(grad_line) - 1, k0 + reach)
    if b <= a:
        return pos
    seg = grad_line[a:b + 1]
    k = int(np.argmax(seg))
    if seg[k] < 1.5 * np.median(grad_line[max(0, k0 - 4 * reach):k0 + 4 * reach + 1]) or seg[k] < 4.0:
        return pos
    new = a + k + 0.5
    return float(min(max(new, lo), hi))


def refine_rectangle(grey: np.ndarray, valid: np.ndarray, box, reach: int):
    """Refine ``box = (x0, y0, x1, y1)`` (pixel-edge coordinates) on image gradients.

    Each edge moves at most ``reach`` pixels, to the line of strongest mean gradient
    along that edge, never into invalid pixels.
    """
    x0, y0, x1, y1 = box
    h, w = grey.shape
    r0, r1 = int(round(y0 + 0.5)), int(round(y1 - 0.5))
    c0, c1 = int(round(x0 + 0.5)), int(round(x1 - 0.5))
    r0, c0 = max(r0, 0), max(c0, 0)
    r1, c1 = min(r1, h - 1), min(c1, w - 1)
    if r1 - r0 < 2 or c1 - c0 < 2:
        return box
    ra, rb = max(0, r0 - reach - 1), min(h, r1 + reach + 2)
    ca, cb = max(0, c0 - reach - 1), min(w, c1 + reach + 2)
    g = grey[ra:rb, ca:cb].astype(np.float32)
    gx = np.abs(np.diff(g, axis=1))[r0 - ra:r1 - ra + 1].mean(axis=0)  # boundaries between columns
    gy = np.abs(np.diff(g, axis=0))[:, c0 - ca:c1 - ca + 1].mean(axis=1)
    # positions in crop coordinates: boundary index k ↔ x = k + 0.5 (crop), global +ca
    span_w = (x1 - x0) * 0.6
    span_h = (y1 - y0) * 0.6
    nx0 = _refine_edge(gx, x0 - ca, reach, -0.5, x1 - ca - span_w) + ca
    nx1 = _refine_edge(gx, x1 - ca, reach, x0 - ca + span_w, cb - ca - 0.5) + ca
    ny0 = _refine_edge(gy, y0 - ra, reach, -0.5, y1 - ra - span_h) + ra
    ny1 = _refine_edge(gy, y1 - ra, reach, y0 - ra + span_h, rb - ra - 0.5) + ra

    def grows_into_invalid(a, b, rows: bool):
        lo, hi = int(round(min(a, b) + 0.5)), int(round(max(a, b) - 0.5))
        if hi < lo:
            return False
        if rows:
            strip = valid[max(lo, 0):hi + 1, max(c0, 0):c1 + 1]
        else:
            strip = valid[max(r0, 0):r1 + 1, max(lo, 0):hi + 1]
        return strip.size > 0 and not strip.all()

    if nx0 < x0 and grows_into_invalid(nx0, x0, False):
        nx0 = x0
    if nx1 > x1 and grows_into_invalid(x1, nx1, False):
        nx1 = x1
    if ny0 < y0 and grows_into_invalid(ny0, y0, True):
        ny0 = y0
    if ny1 > y1 and grows_into_invalid(y1, ny1, True):
        ny1 = y1
    return nx0, ny0, nx1, ny1


def is_rectangular(inside: np.ndarray, fill_min: float = 0.8, corner_max: float = 0.6) -> bool:
    """Whether a mask (cropped to its robust rectangle) is a rectangle rather than a polygon.

    Not a rectangle: it fills less than ``fill_min`` of the rectangle, or both top
    corners (an arch) or three of the four corners (a round or pointed shape) are
    emptier than ``corner_max`` while the middle of the top edge is filled. A corner
    patch is a square of 0.2 × the rectangle's smaller side, so the rounded corners of a
    blurry mask do not count.

    >>> m = np.ones((20, 20), bool); is_rectangular(m)
    True
    >>> yy, xx = np.mgrid[0:20, 0:20]; is_rectangular((yy - 9.5) ** 2 + (xx - 9.5) ** 2 <= 100)
    False
    """
    h, w = inside.shape
    if np.count_nonzero(inside) / inside.size < fill_min:
        return False
    s = max(1, int(round(0.2 * min(h, w))))
    if h < 3 * s or w < 3 * s:
        return True
    patch = s * s  # the share of a corner patch that is filled
    if np.count_nonzero(inside[:s, w // 2 - s // 2:w // 2 - s // 2 + s]) / patch < 0.85:
        return True  # the top middle is not filled: no arch to look for
    empty = [np.count_nonzero(c) / patch < corner_max
             for c in (inside[:s, :s], inside[:s, -s:], inside[-s:, :s], inside[-s:, -s:])]
    return not ((empty[0] and empty[1]) or sum(empty) >= 3)


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """``mask`` with every background region that does not reach its border (4-connected)
    set: :func:`scipy.ndimage.binary_fill_holes` by one flood fill.

    >>> ring = np.ones((5, 5), bool); ring[2, 2] = False
    >>> bool(fill_holes(ring)[2, 2])
    True
    """
    h, w = mask.shape
    canvas = np.zeros((h + 2, w + 2), np.uint8)  # a background margin joins every border pixel
    canvas[1:-1, 1:-1] = mask
    cv2.floodFill(canvas, None, (0, 0), 2, flags=4)
    return canvas[1:-1, 1:-1] != 2


def contour_polygon(mask: np.ndarray, tol_px: float, offset=(0, 0)) -> np.ndarray | None:
    """Simplified outer contour of a binary mask as a polygon, area-matched to the pixels."""
    m = np.ascontiguousarray(mask.astype(np.uint8))
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    c = max(contours, key=cv2.contourArea)
    c = cv2.approxPolyDP(c, max(tol_px, 0.5), True)[:, 0, :].astype(np.float64)
    if len(c) < 3:
        return None
    area = polygon_area(c)
    if area <= 0:
        return None
    centre = c.mean(axis=0)
    c = centre + (c - centre) * np.sqrt(mask.sum() / area)  # contours run on pixel centres
    c = c + np.asarray(offset, dtype=np.float64)
    return _orient(c)


def _orient(poly: np.ndarray) -> np.ndarray:
    """Clockwise on screen (y down) = counter-clockwise in (u, v)."""
    x, y = poly[:, 0], poly[:, 1]
    signed = 0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    return poly[::-1].copy() if signed > 0 else poly


# ---------------------------------------------------------------------------- kinds, sizes
def door_possible(bottom_gap_m: float, height_m: float, cfg: PostprocessConfig) -> bool:
    """Whether the geometry allows a door: it reaches the façade's bottom, or is door-tall."""
    return bottom_gap_m <= cfg.door_bottom_m or height_m >= cfg.door_min_tall_m


def judge_kind(door_vote: float, window_vote: float, bottom_gap_m: float, height_m: float,
               width_m: float, cfg: PostprocessConfig) -> str | None:
    """Window, door or None (implausible), from the class vote and the geometry."""
    kind = "window"
    if door_vote > window_vote and door_possible(bottom_gap_m, height_m, cfg):
        kind = "door"
    for k in ((kind, "window") if kind == "door" else ("window",)):
        wmin, wmax, hmin, hmax = SIZE_LIMITS_M[k]
        if wmin <= width_m <= wmax and hmin <= height_m <= hmax and width_m * height_m >= MIN_AREA_M2:
            return k
    return None


def _median_int(values: np.ndarray) -> float:
    """:func:`numpy.median` of a short integer array, by a sort (no partition machinery)."""
    if values.min() == values.max():  # the usual case: the façade's bottom is level
        return float(values[0])
    v = np.sort(values)
    n = len(v)
    return float(v[n // 2]) if n % 2 else 0.5 * (float(v[n // 2 - 1]) + float(v[n // 2]))


def _bottom_of_valid(valid: np.ndarray) -> np.ndarray:
    """Per column: the lowest valid row (−1 where a column has none)."""
    h = valid.shape[0]
    any_v = valid.any(axis=0)
    last = h - 1 - np.argmax(valid[::-1], axis=0)
    return np.where(any_v, last, -1)


# ---------------------------------------------------------------------------- main entry
def probabilities_to_detections(probs: np.ndarray, valid: np.ndarray, m_per_px: float,
                                image: np.ndarray | None = None,
                                cfg: PostprocessConfig = PostprocessConfig()) -> list[Detection]:
    """Openings from class probabilities ``(3, H, W)`` (background, window, door).

    See the module text for the steps. ``image`` (RGB uint8) is used only to refine
    rectangle edges on its gradients; without it the edges stay where the mask puts them.
    """
    probs = np.asarray(probs, dtype=np.float32)
    if probs.ndim != 3 or probs.shape[0] != 3:
        raise InputError(f"probs must be (3, H, W); got {probs.shape}")
    check_inputs(image, valid, m_per_px, probs.shape[1:])
    valid = np.asarray(valid, dtype=bool)
    p_open = probs[1] + probs[2]
    mask = p_open >= cfg.threshold
    k = int(round(cfg.open_m / m_per_px)) | 1  # odd: an even kernel shifts the mask
    if k >= 3:
        ker = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
        mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, ker).astype(bool)
    labels, n = ndimage.label(mask)
    if n == 0:
        return []
    grey = None
    if image is not None and cfg.refine_edges:
        grey = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    all_valid = bool(valid.all())  # the usual façade: no per-part validity tests
    if all_valid:
        bottom = float(valid.shape[0] - 1)
    else:
        bottom = _bottom_of_valid(valid)
        if bottom[0] >= 0 and (bottom == bottom[0]).all():  # a level bottom: one row for every part
            bottom = float(bottom[0])
    min_part = max(2, int(round(cfg.min_part_m / m_per_px)))
    reach = max(1, int(round(cfg.refine_m / m_per_px)))
    tol = cfg.polygon_tol_m / m_per_px
    # A component has a hole only where the whole mask has one (a hole of a component is
    # enclosed by it, so the background in it reaches no border; another component inside it
    # is ringed by background, not 4-adjacent to it): one fill for the façade tells which
    # components need their own.
    holes = fill_holes(mask) & ~mask
    out: list[Detection] = []
    for lab_id, sl in enumerate(ndimage.find_objects(labels), start=1):
        if sl is None:
            continue
        comp = labels[sl] == lab_id
        v = valid[sl]
        cut = not all_valid and not v.all()
        if cut:
            if np.count_nonzero(comp & ~v) > cfg.max_invalid_fraction * np.count_nonzero(comp):
                continue
            comp &= v
        if cut or holes[sl].any():
            comp = fill_holes(comp)  # panes and mullions inside stay one opening
        pieces = split_component(comp, min_part, cfg.valley_ratio)
        if cfg.soft_split_ratio is not None:  # optional second pass on the probability
            soft = np.where(comp, p_open[sl], 0.0)
            pieces = [(slice(rs.start + r2.start, rs.start + r2.stop), slice(cs.start + c2.start, cs.start + c2.stop))
                      for rs, cs in pieces
                      for r2, c2 in split_component(soft[rs, cs], min_part, cfg.soft_split_ratio)]
        for rs, cs in pieces:
            part = comp[rs, cs]
            if np.count_nonzero(part) < 4:
                continue
            r_off, c_off = sl[0].start + rs.start, sl[1].start + cs.start
            det = _part_to_detection(part, r_off, c_off, probs, p_open, valid, grey, bottom,
                                     m_per_px, reach, tol, cfg)
            if det is not None:
                out.append(det)
    if cfg.grow_to_frame and image is not None and out:
        out = grow_to_frames(out, image, valid, mask, m_per_px, cfg, p_open)
    return out


# ---------------------------------------------------------------------------- outer outline
def _median_of_histogram(counts: np.ndarray) -> float:
    """The median of the integer values whose histogram is ``counts`` (bin k: value k), as
    :func:`numpy.median` gives it: the middle value, or the mean of the two middle ones."""
    cum = np.cumsum(counts)
    n = int(cum[-1])
    upper = int(np.searchsorted(cum, n // 2, side="right"))
    if n % 2:
        return float(upper)
    return 0.5 * (int(np.searchsorted(cum, n // 2 - 1, side="right")) + upper)


def wall_colour_distance(image: np.ndarray, valid: np.ndarray, openings_mask: np.ndarray, m_per_px: float,
                         smooth_m: float, factor: float) -> tuple[np.ndarray, float] | None:
    """Per pixel, the colour distance (smoothed CIE Lab) from the façade's wall colour, and the
    distance beyond which a pixel is not wall (``factor`` × the median wall pixel's: robust
    to the frames and panels that the opening masks miss and the wall sample then holds);
    None without enough wall."""
    k = max(1, int(round(smooth_m / m_per_px))) | 1
    image = np.ascontiguousarray(image)
    lab = cv2.cvtColor(cv2.blur(image, (k, k)), cv2.COLOR_RGB2LAB)
    raw = cv2.cvtColor(cv2.medianBlur(image, 3), cv2.COLOR_RGB2LAB)  # edges kept
    d = max(1, int(round(0.2 / m_per_px))) | 1
    near = cv2.dilate(openings_mask.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_RECT, (d, d))).astype(bool)
    wall = valid & ~near
    n_wall = np.count_nonzero(wall)
    if n_wall < max(100, 0.05 * np.count_nonzero(valid)):
        return None
    # 8-bit Lab: the per-channel median from a histogram, and the squared distances from
    # a table per channel; both are exact in float32 (halves and quarters of integers)
    if n_wall < 2 ** 24:  # OpenCV's float32 bin counts are exact
        wall_u8 = wall.view(np.uint8)
        hists = [cv2.calcHist([lab], [c], wall_u8, [256], [0, 256]).ravel().astype(np.int64) for c in range(3)]
    else:
        hists = [np.bincount(channel[wall], minlength=256) for channel in cv2.split(lab)]
    median = [_median_of_histogram(h) for h in hists]
    table = ((np.arange(256, dtype=np.float32)[:, None] - np.float32(median)) ** 2).reshape(1, 256, 3)
    ones = np.ones((1, 3), np.float32)
    # a pixel is as far as the nearer of its smoothed and its median-filtered colour: mortar
    # is not a frame, and the smoothing does not carry a frame's colour onto the wall beside it
    squared = np.minimum(cv2.transform(cv2.LUT(lab, table), ones), cv2.transform(cv2.LUT(raw, table), ones))
    dist = cv2.sqrt(squared)
    return dist, max(factor * float(_median_distance(squared, dist, wall, n_wall)), MIN_WALL_DISTANCE)


def _median_distance(squared: np.ndarray, dist: np.ndarray, wall: np.ndarray, n_wall: int):
    """``numpy.median(dist[wall])`` where ``dist = cv2.sqrt(squared)`` and ``squared`` holds
    quarters of integers (sums of squared differences from a median of 8-bit values): the
    middle ranks from a histogram of quarter-unit bins (exact: bin k holds the value k / 4),
    a fifth of the time of a partition; the partition where the median lies beyond it."""
    top = 4096.0  # squared distances up to 64 Lab units, the wall's own
    if n_wall < 2 ** 24:  # OpenCV's float32 bin counts are exact
        hist = cv2.calcHist([squared], [0], wall.view(np.uint8), [int(4 * top)], [0, top]).ravel()
        cum = np.cumsum(hist.astype(np.int64))
        k_lo, k_hi = (n_wall - 1) // 2, n_wall // 2  # the middle ranks (one for an odd count)
        if cum[-1] > k_hi:
            bins = np.searchsorted(cum, [k_lo, k_hi], side="right")
            a, b = cv2.sqrt((bins / 4).astype(np.float32).reshape(1, 2)).ravel()
            return a if n_wall % 2 else (a + b) / np.float32(2)  # numpy's mean of the two, in float32
    return np.median(dist[wall])


def _box_of(poly: np.ndarray) -> tuple[float, float, float, float]:
    xs, ys = zip(*poly.tolist())  # a few vertices: Python's min / max beat two array reductions
    return min(xs), min(ys), max(xs), max(ys)


class _BoxSums:
    """Pixel counts over any rectangle of a boolean image in O(1) (an integral image)."""

    def __init__(self, mask: np.ndarray):
        self.shape = mask.shape
        self.sat = cv2.integral(mask.astype(np.uint8), sdepth=cv2.CV_32S)
        self._at = self.sat.item  # Python ints: numpy scalar arithmetic costs more than the look-ups

    def count(self, r0: int, r1: int, c0: int, c1: int) -> int:
        """True pixels in rows ``r0:r1``, columns ``c0:c1`` (numpy slice semantics)."""
        # called a thousand times per façade by the frame growth: plain comparisons, no min/max
        h, w = self.shape
        if r0 < 0:
            r0 = 0
        if r1 > h:
            r1 = h
        if c0 < 0:
            c0 = 0
        if c1 > w:
            c1 = w
        if r1 <= r0 or c1 <= c0:
            return 0
        at = self._at
        return at(r1, c1) - at(r0, c1) - at(r1, c0) + at(r0, c0)


def _grow_box(box, nonwall: _BoxSums, invalid: _BoxSums | None, taken: _BoxSums, limits_px, fraction):
    """Push each edge of ``box`` (pixel-edge coordinates) outwards over non-wall lines.

    ``taken`` marks the pixels of the other openings' boxes; a line tested here lies outside
    ``box``, so the opening's own box never counts as taken. ``invalid`` is None where every
    pixel is valid. A line's tests are all required; the one that fails most (the wall's
    share) goes first.
    """
    x0, y0, x1, y1 = (int(round(b)) for b in box)  # pixel edges: columns x0..x1-1, rows y0..y1-1
    h, w = nonwall.shape
    up, down, side = limits_px
    side_m = max(2, (x1 - x0) // 8)  # beside the opening: the wall must resume there

    def row_ok(r, ca, cb):
        if not 0 <= r < h:
            return False
        a, b = ca + (cb - ca) // 10, cb - (cb - ca) // 10
        if b <= a or nonwall.count(r, r + 1, a, b) / (b - a) < fraction:
            return False
        if (invalid is not None and invalid.count(r, r + 1, ca, cb)) or taken.count(r, r + 1, ca, cb):
            return False
        left, right = max(ca - side_m, 0), min(cb + side_m, w)
        n_beside = (ca - left) + max(right - cb, 0)
        beside = nonwall.count(r, r + 1, left, ca) + nonwall.count(r, r + 1, cb, right)
        return n_beside == 0 or beside / n_beside < 0.5

    def col_ok(c, ra, rb):
        if not 0 <= c < w:
            return False
        a, b = ra + (rb - ra) // 10, rb - (rb - ra) // 10
        if b <= a or nonwall.count(a, b, c, c + 1) / (b - a) < fraction:
            return False
        return not ((invalid is not None and invalid.count(ra, rb, c, c + 1)) or taken.count(ra, rb, c, c + 1))

    def reach(line_ok, limit):
        """Lines crossed outwards from an edge, or 0 when the wall does not resume within
        ``limit`` (no frame edge found: a shutter, a band, a dark doorway beside it)."""
        n = 0
        while n < limit and line_ok(n):
            n += 1
        if n == limit and line_ok(n):
            return 0
        return n if n >= 2 else 0  # one line out is the edge's own blur, not a frame

    # sideways first (the frame around a pane), then up and down, where the wall must
    # resume right beside the grown sides at each line
    x0 -= reach(lambda n: col_ok(x0 - 1 - n, y0, y1), side)
    x1 += reach(lambda n: col_ok(x1 + n, y0, y1), side)
    y1 += reach(lambda n: row_ok(y1 + n, x0, x1), down)
    y0 -= reach(lambda n: row_ok(y0 - 1 - n, x0, x1), up)
    return x0, y0, x1, y1
def grow_to_frames(dets: list[Detection], image: np.ndarray, valid: np.ndarray, mask: np.ndarray, m_per_px: float,
                   cfg: PostprocessConfig, p_open: np.ndarray | None = None) -> list[Detection]:
    """Rectangular detections grown to the outer edge of their frame (step 6 of the module text);
    ``p_open`` (``P(window) + P(door)``) serves ``cfg.frame_merge_prob``."""
    measured = wall_colour_distance(image, valid, mask, m_per_px, cfg.frame_smooth_m, cfg.frame_wall_factor)
    if measured is None:
        return dets
    dist, limit = measured
    nonwall = dist > limit
    limits = tuple(max(0, int(round(g / m_per_px))) for g in cfg.frame_grow_m)
    h, w = valid.shape
    polys = [np.asarray(d.polygon_px, float) for d in dets]
    boxes = [_box_of(poly) for poly in polys]
    # axis-aligned rectangles: four corners on two distinct x and two distinct y (rounded once for all)
    quads = [i for i, poly in enumerate(polys) if len(poly) == 4]
    keep = [False] * len(dets)
    if quads:
        for i, corners in zip(quads, np.round(np.stack([polys[i] for i in quads]), 6).tolist()):
            keep[i] = len({x for x, _ in corners}) == 2 and len({y for _, y in corners}) == 2
    # pixel-edge boxes snapped to whole pixels (x = col - 0.5 is an edge → integer index col)
    ibox = [(int(round(b[0] + 0.5)), int(round(b[1] + 0.5)), int(round(b[2] + 0.5)), int(round(b[3] + 0.5))) for b in boxes]
    if cfg.frame_merge_gap_m > 0:
        dets, ibox, keep = _merge_framed(dets, ibox, keep, nonwall, max(1, int(round(cfg.frame_merge_gap_m / m_per_px))),
                                         cfg.frame_merge_fraction, p_open, cfg.frame_merge_prob)
    occupied = np.zeros((h, w), bool)
    for x0, y0, x1, y1 in ibox:
        occupied[max(y0, 0):y1, max(x0, 0):x1] = True
    sums = _BoxSums(nonwall), None if valid.all() else _BoxSums(~valid), _BoxSums(occupied)
    grown = [_grow_box(ibox[i], *sums, limits, cfg.frame_line_fraction) if keep[i] else ibox[i]
             for i in range(len(dets))]
    glazed = _BoxSums(mask)
    glass = [float(glazed.count(y0, y1, x0, x1)) for x0, y0, x1, y1 in ibox]
    # pieces of one frame (glass above a panel) whose grown boxes meet become one opening
    merged = _merge_stacked(grown, keep)
    out = []
    for members in merged:
        x0 = min(grown[i][0] for i in members)
        y0 = min(grown[i][1] for i in members)
        x1 = max(grown[i][2] for i in members)
        y1 = max(grown[i][3] for i in members)
        best = max(members, key=lambda i: dets[i].score)
        area = max((x1 - x0) * (y1 - y0), 1)
        gf = min(1.0, sum(glass[i] for i in members) / area)
        if len(members) == 1 and grown[best] == ibox[best]:
            d = dets[best]  # (dataclasses.replace costs more than the rest of this loop)
            out.append(Detection(kind=d.kind, polygon_px=d.polygon_px, score=d.score,
                                 glazing_fraction=min(1.0, glass[best] / area)))
            continue
        out.append(_joined(dets, members, (x0, y0, x1, y1), glazing_fraction=gf))
    return out


def _joined(dets: list[Detection], members, box, glazing_fraction: float | None = None) -> Detection:
    """One rectangular opening for the pieces ``members`` of ``dets`` over the pixel-index box
    ``(x0, y0, x1, y1)`` (end exclusive): a door if any piece is one, the best piece's score."""
    x0, y0, x1, y1 = box
    kind = "door" if any(dets[i].kind == "door" for i in members) else "window"
    return Detection(kind=kind, polygon_px=rectangle_px(x0, y0, x1 - 1, y1 - 1),
                     score=max(dets[i].score for i in members), glazing_fraction=glazing_fraction)


def _merge_framed(dets, ibox, rect, nonwall, max_gap: int, fraction: float, p_open=None, min_prob=None):
    """Pieces of one opening that the mask cut at glazing bars, joined again.

    Two boxes (pixel-index ``(x0, y0, x1, y1)``, end exclusive) are pieces of one opening
    when they overlap by at least half the smaller one's extent across the gap, the gap
    is at most ``max_gap`` px and at least ``fraction`` of it is not wall: a bar of the
    frame, not a pier of the façade (a pier has the wall's colour), or, given ``p_open``
    and ``min_prob``, the two are of one kind and the gap's mean opening probability is at
    least ``min_prob``. Returns
    the detections, boxes and rectangle flags with each group replaced by one rectangle.
    """
    b = np.asarray(ibox, np.int64).reshape(-1, 4)
    n = len(b)
    pairs = []
    for ax in (0, 1):  # 0: side by side (gap along x), 1: stacked (gap along y)
        lo, hi, olo, ohi = (0, 2, 1, 3) if ax == 0 else (1, 3, 0, 2)
        gap_a = np.maximum(b[:, None, lo], b[None, :, lo])  # start of the later box
        gap_b = np.minimum(b[:, None, hi], b[None, :, hi])  # end of the earlier box
        o0 = np.maximum(b[:, None, olo], b[None, :, olo])
        o1 = np.minimum(b[:, None, ohi], b[None, :, ohi])
        extent = b[:, ohi] - b[:, olo]
        small = np.minimum(extent[:, None], extent[None, :])
        cand = (gap_a - gap_b >= 0) & (gap_a - gap_b <= max_gap) & (small > 0) & (o1 - o0 >= 0.5 * small)
        for i, j in zip(*np.nonzero(np.triu(cand, 1))):
            ga, gb, a0, a1 = gap_a[i, j], gap_b[i, j], o0[i, j], o1[i, j]
            if ga == gb:  # touching (cut inside one mask component): the lines either side of the cut
                ga, gb = gb + 1, max(gb - 1, 0)
            strip = nonwall[a0:a1, gb:ga] if ax == 0 else nonwall[gb:ga, a0:a1]
            if not strip.size:
                continue
            if strip.mean() >= fraction:
                pairs.append((i, j))
            elif min_prob is not None and p_open is not None and dets[i].kind == dets[j].kind:
                # a probability valley that stays high: a bar the model half saw, not a pier
                # (a door and the shop window beside it stay apart)
                soft = p_open[a0:a1, gb:ga] if ax == 0 else p_open[gb:ga, a0:a1]
                if soft.mean() >= min_prob:
                    pairs.append((i, j))
    if not pairs:
        return dets, ibox, rect
    i, j = np.array(pairs).T
    _, label = connected_components(coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)), directed=False)
    out_d, out_b, out_r = [], [], []
    for k in np.unique(label):
        members = np.flatnonzero(label == k)
        if len(members) == 1:
            m = members[0]
            out_d.append(dets[m])
            out_b.append(ibox[m])
            out_r.append(rect[m])
            continue
        box = (int(b[members, 0].min()), int(b[members, 1].min()), int(b[members, 2].max()), int(b[members, 3].max()))
        out_d.append(_joined(dets, members, box))
        out_b.append(box)
        out_r.append(True)
    return out_d, out_b, out_r


def _merge_stacked(boxes, rect, overlap: float = 0.7) -> list[list[int]]:
    """Groups of rectangular boxes that touch vertically and share ≥ ``overlap`` of the narrower width."""
    b = np.asarray(boxes, float).reshape(-1, 4)
    share = np.minimum(b[:, None, 2], b[None, :, 2]) - np.maximum(b[:, None, 0], b[None, :, 0])
    narrow = np.minimum((b[:, 2] - b[:, 0])[:, None], (b[:, 2] - b[:, 0])[None, :])
    gap = np.maximum(b[:, None, 1], b[None, :, 1]) - np.minimum(b[:, None, 3], b[None, :, 3])
    both = np.asarray(rect, bool)[:, None] & np.asarray(rect, bool)[None, :]
    touch = both & (narrow > 0) & (share >= overlap * narrow) & (gap <= 1)
    np.fill_diagonal(touch, False)
    if not touch.any():  # the usual case: every box is its own group
        return [[k] for k in range(len(b))]
    i, j = np.nonzero(touch)
    _, label = connected_components(coo_matrix((np.ones(len(i)), (i, j)), shape=(len(b), len(b))), directed=False)
    return [np.flatnonzero(label == k).tolist() for k in np.unique(label)]


def _part_to_detection(part, r_off, c_off, probs, p_open, valid, grey, bottom, m_per_px, reach, tol, cfg):
    ext = robust_extent(part, cfg.extent_fraction)
    if ext is None:
        return None
    r0, r1, c0, c1 = ext
    window = (slice(r_off, r_off + part.shape[0]), slice(c_off, c_off + part.shape[1]))
    opening = p_open[window][part]
    # opening probability (P(window) + P(door) ≥ 0): numpy's float32 mean, without its per-call cost
    score = float(np.float32(float(np.add.reduce(opening)) / opening.size))
    if score < cfg.min_score:
        return None
    R0, R1, C0, C1 = r0 + r_off, r1 + r_off, c0 + c_off, c1 + c_off
    if is_rectangular(part[r0:r1 + 1, c0:c1 + 1], cfg.rect_fill_min):
        x0, y0, x1, y1 = C0 - 0.5, R0 - 0.5, C1 + 0.5, R1 + 0.5
        if grey is not None:
            x0, y0, x1, y1 = refine_rectangle(grey, valid, (x0, y0, x1, y1), reach)
        poly = np.array([[x0, y1], [x1, y1], [x1, y0], [x0, y0]], dtype=np.float64)
        x_lo, x_hi, y_lo, y_max = min(x0, x1), max(x0, x1), min(y0, y1), max(y0, y1)
    else:
        poly = contour_polygon(part, tol, offset=(c_off, r_off))
        if poly is None:
            return None
        (x_lo, y_lo), (x_hi, y_max) = poly.min(axis=0).tolist(), poly.max(axis=0).tolist()
    width_m = (x_hi - x_lo) * m_per_px
    height_m = (y_max - y_lo) * m_per_px
    if isinstance(bottom, float):
        gap_px = bottom + 0.5 - y_max
    else:
        bot = bottom[max(C0, 0):C1 + 1]
        bot = bot[bot >= 0]
        gap_px = (_median_int(bot) + 0.5 - y_max) if len(bot) else np.inf
    door_vote = window_vote = 0.0
    if door_possible(gap_px * m_per_px, height_m, cfg):
        # the class votes matter only where the geometry allows a door
        door_vote = float(np.add.reduce(probs[2][window][part]))
        window_vote = float(np.add.reduce(probs[1][window][part]))
    kind = judge_kind(door_vote, window_vote, gap_px * m_per_px, height_m, width_m, cfg)
    if kind is None:
        return None
    return Detection(kind=kind, polygon_px=poly, score=score)
