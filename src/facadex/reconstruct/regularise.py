"""Regularisation of the openings of one façade.

Detections are noisy by a few centimetres and sometimes wrong; façades are regular. The
steps, in order (each documented with its tolerance in :class:`RegulariseOptions`):

1. **clip** each opening to the façade outline (its sliver notches closed:
   :func:`facadex.panorama.validity.close_notches`); drop it when less than
   ``min_inside_fraction`` of it lies on the wall; a rectangle cut by a gable or a sloped
   edge becomes the clipped polygon (it never keeps a corner off the wall);
2. **plausible sizes**: drop windows and doors outside the size ranges (metres; a window
   may be as wide as its façade: ribbon windows);
3. **the lattice** (``lattice``): where at least ``lattice_min_members`` openings of one
   kind and of about one width (within ``lattice_size_range[1]`` of each other, one after
   the next) share a row (their centres within half the median height of each other, one
   after the next) and as many share a column, the row's top and bottom and the
   column's left and right are their score-weighted medians, and every opening that sits in
   a row *and* a column of the lattice and is a *fragment* of its cell is pulled to that
   cell: the rectangle of its column's sides and its row's top and bottom. A fragment lies
   inside the cell (within twice ``snap_tolerance_m``), covers at most ``lattice_fragment_max``
   of its area and is within ``lattice_size_range`` of its size in each direction (a glass
   pane found without its panel grows to the frame the other floors show; a small window
   in a row of tall ones, and any opening of about the cell's size, stay as they are: rows
   that differ on purpose by a few centimetres are the snapping's business). Only openings
   already there are moved: an empty cell stays empty. A detector outline that is not a rectangle is pulled only where
   most of its row are rectangles (an arched row stays arched);
4. **rows and columns**: edges of rectangular openings that nearly line up (sills,
   heads, left and right jambs) are snapped to their group's weighted median, but only
   where at least two openings agree, a group spans at most ``2 × snap_tolerance_m`` and
   no edge moves by more than ``snap_tolerance_m``;
5. **overlaps**: of two openings that overlap by more than ``max_overlap_iou``, the one
   with the lower score goes; smaller overlaps are split at the middle of the overlap;
6. **doors at the ground**, last, so that no later step lifts them again: a door whose
   bottom lies within ``door_ground_snap_m`` of the wall's bottom is extended down to it
   (it becomes a notch of the wall in LOD3).

Polygons that cross themselves (a detector contour) are repaired first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
import shapely
from shapely.geometry import Polygon

from facadex.citymodel.facade import Facade
from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.geometry.polygon import exact_rectangle_bounds, repaired_polygon, valid_polygon
from facadex.panorama.validity import close_notches


@dataclass(frozen=True)
class RegulariseOptions:
    min_inside_fraction: float = 0.5
    window_width_m: tuple[float, float] = (0.3, float("inf"))
    window_height_m: tuple[float, float] = (0.3, 6.0)
    door_width_m: tuple[float, float] = (0.6, 4.0)
    door_height_m: tuple[float, float] = (1.5, 4.5)
    door_ground_snap_m: float = 0.6
    snap_tolerance_m: float = 0.15
    max_overlap_iou: float = 0.3
    min_area_m2: float = 0.09
    lattice: bool = True
    lattice_min_members: int = 3
    lattice_size_range: tuple[float, float] = (0.55, 1.3)
    lattice_fragment_max: float = 0.9


def is_axis_rectangle(poly: np.ndarray, tol: float = 1e-6) -> bool:
    """True for a 4-vertex polygon whose edges are parallel to u and v.

    Each coordinate must equal its axis's minimum or maximum as ``np.isclose(x, m,
    atol=tol)`` has it (``|x - m| <= tol + 1e-5 |m|``, or ``x == m``). Called for every
    opening at every step of :func:`regularise`, so four vertices are compared as Python
    floats (the same float64 arithmetic, the same answer as the numpy form).

    >>> is_axis_rectangle(np.array([[0, 0], [2, 0], [2, 1], [0, 1.0]])), is_axis_rectangle(np.array([[0, 0], [2, 0], [2.1, 1], [0, 1.0]]))
    (True, False)
    """
    if len(poly) != 4:
        return False
    pts = np.asarray(poly, dtype=np.float64).tolist()
    if len(pts[0]) != 2 or not all(math.isfinite(c) for pt in pts for c in pt):
        return _is_axis_rectangle_numpy(np.asarray(poly, dtype=np.float64), tol)
    for axis in (0, 1):
        values = [pt[axis] for pt in pts]
        lo, hi = min(values), max(values)
        for x in values:
            if not (_isclose(x, lo, tol) or _isclose(x, hi, tol)):
                return False
    return True


def _isclose(x: float, m: float, tol: float) -> bool:
    """``np.isclose(x, m, atol=tol)`` of two finite floats."""
    return abs(x - m) <= tol + 1e-5 * abs(m) or x == m


def _is_axis_rectangle_numpy(poly: np.ndarray, tol: float) -> bool:
    """:func:`is_axis_rectangle` of any 4-row array (NaN and inf included), with numpy."""
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    on_u = np.isclose(poly[:, 0], lo[0], atol=tol) | np.isclose(poly[:, 0], hi[0], atol=tol)
    on_v = np.isclose(poly[:, 1], lo[1], atol=tol) | np.isclose(poly[:, 1], hi[1], atol=tol)
    return bool(on_u.all() and on_v.all())


def _ccw(poly: np.ndarray) -> np.ndarray:
    x, y = poly[:, 0], poly[:, 1]
    area2 = np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))
    return poly if area2 > 0 else poly[::-1].copy()


@dataclass(frozen=True)
class Wall:
    """A façade outline prepared for clipping: its shapely polygon (prepared for
    containment tests) and, when it is exactly an axis rectangle, its bounds."""

    polygon: Polygon
    box: tuple[float, float, float, float] | None

    @classmethod
    def of(cls, polygon: Polygon) -> Wall:
        shapely.prepare(polygon)
        ring = np.asarray(polygon.exterior.coords)[:-1] if polygon.geom_type == "Polygon" and not polygon.interiors \
            else np.empty((0, 2))
        return cls(polygon, exact_rectangle_bounds(ring))


def clip_to_wall(opening: Opening, wall: Polygon | Wall, min_inside_fraction: float) -> Opening | None:
    """The part of ``opening`` that lies on ``wall``; None when too little remains.

    An opening wholly on the wall comes back as it is without an overlay (an exact
    rectangle inside a rectangular wall by its bounds, any valid outline by a prepared
    containment test): its intersection with the wall is itself.
    """
    wall = wall if isinstance(wall, Wall) else Wall.of(wall)
    # a whole opening passes the inside test (at a fraction of 1 the overlay's rounding
    # would decide: there it is always asked)
    whole = min_inside_fraction < 1.0 - 1e-6
    if whole and wall.box is not None:
        box = exact_rectangle_bounds(opening.polygon_uv)
        if box is not None and (wall.box[0] <= box[0] and box[2] <= wall.box[2]
                                and wall.box[1] <= box[1] and box[3] <= wall.box[3]):
            return opening
    poly, as_given = repaired_polygon(opening.polygon_uv)
    if poly.geom_type != "Polygon":  # a repaired contour may fall apart: keep the largest part
        poly = max(getattr(poly, "geoms", [poly]), key=lambda g: g.area)
    if poly.is_empty or poly.area <= 0:
        return None
    if whole and as_given and wall.polygon.contains(poly):
        return opening
    inside = poly.intersection(wall.polygon)
    if inside.is_empty or inside.area < min_inside_fraction * poly.area:
        return None
    if inside.geom_type != "Polygon":  # several pieces: keep the largest
        inside = max(getattr(inside, "geoms", [inside]), key=lambda g: g.area)
        if inside.geom_type != "Polygon" or inside.area < min_inside_fraction * poly.area:
            return None
    if inside.area >= poly.area * (1 - 1e-9) and as_given:
        return opening
    ring = np.asarray(inside.exterior.coords)[:-1]
    lo, hi = ring.min(axis=0), ring.max(axis=0)
    if is_axis_rectangle(opening.polygon_uv) and inside.area >= 0.999 * np.prod(hi - lo):
        ring = rectangle_uv(lo[0], lo[1], hi[0], hi[1])  # cut by a vertical/horizontal edge
    return replace(opening, polygon_uv=_ccw(ring))


def plausible(opening: Opening, opts: RegulariseOptions) -> bool:
    """Size check in metres for the opening's kind."""
    u0, v0, u1, v1 = _bounds(opening)
    w, h = u1 - u0, v1 - v0  # Opening.width_m, .height_m
    if opening.area_m2 < opts.min_area_m2:
        return False
    if opening.kind == "door":
        (w0, w1), (h0, h1) = opts.door_width_m, opts.door_height_m
    else:
        (w0, w1), (h0, h1) = opts.window_width_m, opts.window_height_m
    return w0 <= w <= w1 and h0 <= h <= h1


def _bounds(opening: Opening) -> tuple[float, float, float, float]:
    """``opening.bounds`` (the same floats) without numpy's per-call cost on four vertices."""
    pts = opening.polygon_uv.tolist()
    us, vs = [p[0] for p in pts], [p[1] for p in pts]
    return min(us), min(vs), max(us), max(vs)


def wall_bottom_at(wall: Polygon, u0: float, u1: float) -> float:
    """Lowest v of the wall outline under the span [u0, u1] (its local ground)."""
    (_, v_min, _, v_max) = wall.bounds
    strip = wall.intersection(shapely.box(u0, v_min - 1, u1, v_max + 1))
    return float(strip.bounds[1]) if not strip.is_empty else float(v_min)


def snap_door_to_ground(opening: Opening, wall: Polygon, snap_m: float) -> Opening:
    """Extend a door down to the wall's bottom when it ends just above it."""
    if opening.kind != "door":
        return opening
    u0, v0, u1, v1 = _bounds(opening)
    ground = wall_bottom_at(wall, u0, u1)
    if abs(v0 - ground) > snap_m:
        return opening
    poly = opening.polygon_uv.copy()
    poly[np.isclose(poly[:, 1], v0, atol=1e-9), 1] = ground
    return replace(opening, polygon_uv=poly)


def _cluster_1d(values: np.ndarray, weights: np.ndarray, tol: float) -> np.ndarray:
    """Snap values that lie within ``tol`` of each other to their group's weighted median.

    A group grows while the next value is within ``tol`` of the previous one and within
    ``2 tol`` of the group's first; no value moves by more than ``tol``; groups of one keep
    their value.

    >>> _cluster_1d(np.array([0.0, 0.14, 0.28, 0.42, 0.56, 0.70]), np.ones(6), 0.15).round(2).tolist()
    [0.14, 0.14, 0.14, 0.56, 0.56, 0.56]
    """
    order = np.argsort(values)
    out = values.astype(float).copy()
    groups, current = [], [order[0]] if len(order) else []
    for i in order[1:]:
        if values[i] - values[current[-1]] <= tol and values[i] - values[current[0]] <= 2 * tol:
            current.append(i)
        else:
            groups.append(current)
            current = [i]
    if current:
        groups.append(current)
    for group in groups:
        if len(group) < 2:
            continue
        v, w = values[group], weights[group]
        o = np.argsort(v)
        cw = np.cumsum(w[o])
        median = v[o][np.searchsorted(cw, 0.5 * cw[-1])]
        out[group] = np.clip(median, v - tol, v + tol)
    return out


def _groups_1d(values: np.ndarray, tol: float) -> list[np.ndarray]:
    """Indices of ``values`` in groups whose consecutive sorted members lie within ``tol``."""
    order = np.argsort(values)
    cuts = np.flatnonzero(np.diff(values[order]) > tol) + 1
    return np.split(order, cuts)


def _weighted_median(v: np.ndarray, w: np.ndarray) -> float:
    o = np.argsort(v)
    cw = np.cumsum(w[o])
    return float(v[o][np.searchsorted(cw, 0.5 * cw[-1])])


def fit_lattice(openings: list[Opening], min_members: int = 3, size_range: tuple[float, float] = (0.55, 1.3),
                fragment_max: float = 0.85, tol: float = 0.15) -> list[Opening]:
    """Pull the openings that form rows and columns to their cell's consensus (step 3)."""
    out = list(openings)
    for kind in ("window", "door"):
        idx = np.array([i for i, o in enumerate(openings) if o.kind == kind])
        if len(idx) < 2 * min_members - 1:
            continue
        b = np.array([_bounds(openings[i]) for i in idx])  # u0 v0 u1 v1
        w = np.array([max(openings[i].score, 1e-3) for i in idx])
        rect = np.array([is_axis_rectangle(openings[i].polygon_uv) for i in idx])
        cu, cv = 0.5 * (b[:, 0] + b[:, 2]), 0.5 * (b[:, 1] + b[:, 3])
        width, height = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
        # a row (column) holds openings of one size: centres in line *and* widths alike
        # (a loggia beside a window, a shop window below a column of windows are not one)
        alike = np.log(size_range[1])
        rows = [g[s] for g in _groups_1d(cv, 0.5 * float(np.median(height)))
                for s in _groups_1d(np.log(width[g]), alike) if len(s) >= min_members]
        cols = [g[s] for g in _groups_1d(cu, 0.5 * float(np.median(width)))
                for s in _groups_1d(np.log(width[g]), alike) if len(s) >= min_members]
        if not rows or not cols:
            continue
        col_of = {int(k): c for c, g in enumerate(cols) for k in g}
        col_sides = [(_weighted_median(b[g, 0], w[g]), _weighted_median(b[g, 2], w[g])) for g in cols]
        for g in rows:
            top, bottom = _weighted_median(b[g, 3], w[g]), _weighted_median(b[g, 1], w[g])
            mostly_rect = rect[g].mean() > 0.5
            for k in g:
                c = col_of.get(int(k))
                if c is None or not (rect[k] or mostly_rect):
                    continue
                u0, u1 = col_sides[c]
                if not (u0 < cu[k] < u1 and bottom < cv[k] < top):
                    continue
                rw, rh = width[k] / (u1 - u0), height[k] / (top - bottom)
                # only a fragment of the cell is pulled: inside it (within the snap
                # tolerance) and clearly smaller; an opening of about the cell's size is
                # left to the row/column snapping (rows differ on purpose by a few cm)
                inside = (b[k, 0] >= u0 - tol and b[k, 2] <= u1 + tol and b[k, 1] >= bottom - tol
                          and b[k, 3] <= top + tol)
                if (inside and rw * rh <= fragment_max and size_range[0] <= rw <= size_range[1]
                        and size_range[0] <= rh <= size_range[1]):
                    i = int(idx[k])
                    out[i] = replace(openings[i], polygon_uv=rectangle_uv(u0, bottom, u1, top))
    return out


def snap_rows_and_columns(openings: list[Opening], tol_m: float) -> list[Opening]:
    """Align the edges of rectangular openings that nearly line up."""
    rect_idx = [i for i, o in enumerate(openings) if is_axis_rectangle(o.polygon_uv)]
    if len(rect_idx) < 2:
        return openings
    b = np.array([_bounds(openings[i]) for i in rect_idx])  # u0 v0 u1 v1
    w = np.array([max(openings[i].score, 1e-3) for i in rect_idx])
    snapped = np.stack([_cluster_1d(b[:, k], w, tol_m) for k in range(4)], axis=1)
    out = list(openings)
    for row, i in zip(snapped, rect_idx):
        u0, v0, u1, v1 = row
        if u1 - u0 > 0.05 and v1 - v0 > 0.05:  # a snap must not collapse an opening
            out[i] = replace(openings[i], polygon_uv=rectangle_uv(u0, v0, u1, v1))
    return out


def resolve_overlaps(openings: list[Opening], max_iou: float) -> list[Opening]:
    """Drop the weaker of strongly overlapping openings; split slight overlaps.

    Strongest first: a candidate is dropped when it overlaps any kept opening by more than
    ``max_iou`` (or covers half of the smaller one); only a candidate that stays is split
    against the kept rectangles it touches. Bounding boxes prefilter the pairs.
    """
    order = sorted(range(len(openings)), key=lambda i: -openings[i].score)
    kept: list[Opening] = []
    kept_poly: list[Polygon] = []
    kept_box = np.empty((0, 4))
    for i in order:
        cand = openings[i]
        pc = valid_polygon(cand.polygon_uv)
        b = np.asarray(_bounds(cand))
        near = np.flatnonzero((kept_box[:, 0] < b[2]) & (kept_box[:, 2] > b[0])
                              & (kept_box[:, 1] < b[3]) & (kept_box[:, 3] > b[1]))
        touching = []
        drop = False
        for j in near:
            inter = pc.intersection(kept_poly[j]).area
            if inter <= 0:
                continue
            if inter / pc.union(kept_poly[j]).area > max_iou or inter > 0.5 * min(pc.area, kept_poly[j].area):
                drop = True
                break
            touching.append(j)
        if drop:
            continue
        split = False
        for j in touching:
            if is_axis_rectangle(cand.polygon_uv) and is_axis_rectangle(kept[j].polygon_uv):
                cand, kept[j] = _split_rectangles(cand, kept[j])
                kept_poly[j] = valid_polygon(kept[j].polygon_uv)
                kept_box[j] = _bounds(kept[j])
                split = True
        kept.append(cand)
        kept_poly.append(valid_polygon(cand.polygon_uv) if split else pc)
        kept_box = np.vstack([kept_box, np.asarray(_bounds(cand))[None]])
    return sorted(kept, key=lambda o: (_bounds(o)[1], _bounds(o)[0]))


def _split_rectangles(a: Opening, b: Opening) -> tuple[Opening, Opening]:
    """Move the shared edge of two slightly overlapping rectangles to the overlap's middle."""
    au0, av0, au1, av1 = _bounds(a)
    bu0, bv0, bu1, bv1 = _bounds(b)
    ou = min(au1, bu1) - max(au0, bu0)
    ov = min(av1, bv1) - max(av0, bv0)
    if ou < ov:  # side by side: split along u
        mid = 0.5 * (max(au0, bu0) + min(au1, bu1))
        if au0 < bu0:
            au1, bu0 = mid, mid
        else:
            bu1, au0 = mid, mid
    else:  # stacked: split along v
        mid = 0.5 * (max(av0, bv0) + min(av1, bv1))
        if av0 < bv0:
            av1, bv0 = mid, mid
        else:
            bv1, av0 = mid, mid
    return (replace(a, polygon_uv=rectangle_uv(au0, av0, au1, av1)),
            replace(b, polygon_uv=rectangle_uv(bu0, bv0, bu1, bv1)))


def regularise(openings: list[Opening], facade: Facade, opts: RegulariseOptions = RegulariseOptions()) -> list[Opening]:
    """All steps of the module docstring, for the openings of one façade."""
    wall = _wall_of(facade.polygon_uv)

    def clipped(ops):
        return [c for o in ops if (c := clip_to_wall(o, wall, opts.min_inside_fraction)) is not None
                and plausible(c, opts)]

    out = clipped(openings)
    if opts.lattice:
        out = fit_lattice(out, opts.lattice_min_members, opts.lattice_size_range, opts.lattice_fragment_max,
                          2 * opts.snap_tolerance_m)
    out = snap_rows_and_columns(out, opts.snap_tolerance_m)
    out = resolve_overlaps(out, opts.max_overlap_iou)
    out = [snap_door_to_ground(o, wall.polygon, opts.door_ground_snap_m) for o in out]
    # snapping and splitting may have pushed an edge off the wall: clip once more
    return clipped(out)


def _wall_of(polygon_uv: np.ndarray) -> Wall:
    """The façade's wall for clipping (each façade is regularised once per view and once
    fused: the last few are kept)."""
    poly = np.asarray(polygon_uv, dtype=np.float64)
    return _wall_from_bytes(np.ascontiguousarray(poly).tobytes(), poly.shape)


@lru_cache(maxsize=32)
def _wall_from_bytes(data: bytes, shape: tuple[int, ...]) -> Wall:
    # a sliver notch of the model is wall
    outline = Polygon(close_notches(np.frombuffer(data, dtype=np.float64).reshape(shape)))
    return Wall.of(outline if outline.is_valid else outline.buffer(0))
