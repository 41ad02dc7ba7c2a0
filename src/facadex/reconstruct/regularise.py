"""Regularisation of the openings of one façade.

Detections are noisy by a few centimetres and sometimes wrong; façades are regular. The
steps, in order (each documented with its tolerance in :class:`RegulariseOptions`):

1. **clip** each opening to the façade outline; drop it when less than
   ``min_inside_fraction`` of it lies on the wall;
2. **plausible sizes**: drop windows and doors outside the size ranges (metres);
3. **doors at the ground**: a door whose bottom lies within ``door_ground_snap_m`` of the
   wall's bottom is extended down to it (it becomes a notch of the wall in LOD3);
4. **rows and columns**: edges of rectangular openings that nearly line up (sills,
   heads, left and right jambs) are snapped to their group's weighted median, but only
   where at least two openings agree;
5. **overlaps**: of two openings that overlap by more than ``max_overlap_iou``, the one
   with the lower score goes; smaller overlaps are split at the middle of the overlap.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import shapely
from shapely.geometry import Polygon

from facadex.citymodel.facade import Facade
from facadex.reconstruct.opening import Opening, rectangle_uv


@dataclass(frozen=True)
class RegulariseOptions:
    min_inside_fraction: float = 0.5
    window_width_m: tuple[float, float] = (0.3, 8.0)
    window_height_m: tuple[float, float] = (0.3, 6.0)
    door_width_m: tuple[float, float] = (0.6, 4.0)
    door_height_m: tuple[float, float] = (1.5, 4.5)
    door_ground_snap_m: float = 0.6
    snap_tolerance_m: float = 0.15
    max_overlap_iou: float = 0.3
    min_area_m2: float = 0.09


def valid_polygon(poly_uv: np.ndarray) -> Polygon:
    """A valid shapely polygon (self-touching detector outlines are repaired, not fatal)."""
    p = Polygon(poly_uv)
    return p if p.is_valid else shapely.make_valid(p).buffer(0)


def is_axis_rectangle(poly: np.ndarray, tol: float = 1e-6) -> bool:
    """True for a 4-vertex polygon whose edges are parallel to u and v."""
    if len(poly) != 4:
        return False
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    on_u = np.isclose(poly[:, 0], lo[0], atol=tol) | np.isclose(poly[:, 0], hi[0], atol=tol)
    on_v = np.isclose(poly[:, 1], lo[1], atol=tol) | np.isclose(poly[:, 1], hi[1], atol=tol)
    return bool(on_u.all() and on_v.all())


def _ccw(poly: np.ndarray) -> np.ndarray:
    x, y = poly[:, 0], poly[:, 1]
    area2 = np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))
    return poly if area2 > 0 else poly[::-1].copy()


def clip_to_wall(opening: Opening, wall: Polygon, min_inside_fraction: float) -> Opening | None:
    """The part of ``opening`` that lies on ``wall``; None when too little remains."""
    poly = valid_polygon(opening.polygon_uv)
    if poly.area <= 0:
        return None
    inside = poly.intersection(wall)
    if inside.is_empty or inside.area < min_inside_fraction * poly.area:
        return None
    if inside.area >= poly.area * (1 - 1e-9):
        return opening
    if inside.geom_type != "Polygon":  # several pieces: keep the largest
        inside = max(getattr(inside, "geoms", [inside]), key=lambda g: g.area)
        if inside.geom_type != "Polygon" or inside.area < min_inside_fraction * poly.area:
            return None
    ring = np.asarray(inside.exterior.coords)[:-1]
    if is_axis_rectangle(opening.polygon_uv):
        lo, hi = ring.min(axis=0), ring.max(axis=0)
        ring = rectangle_uv(lo[0], lo[1], hi[0], hi[1])
    return replace(opening, polygon_uv=_ccw(ring))


def plausible(opening: Opening, opts: RegulariseOptions) -> bool:
    """Size check in metres for the opening's kind."""
    w, h = opening.width_m, opening.height_m
    if opening.area_m2 < opts.min_area_m2:
        return False
    if opening.kind == "door":
        (w0, w1), (h0, h1) = opts.door_width_m, opts.door_height_m
    else:
        (w0, w1), (h0, h1) = opts.window_width_m, opts.window_height_m
    return w0 <= w <= w1 and h0 <= h <= h1


def wall_bottom_at(wall: Polygon, u0: float, u1: float) -> float:
    """Lowest v of the wall outline under the span [u0, u1] (its local ground)."""
    (_, v_min, _, v_max) = wall.bounds
    strip = wall.intersection(shapely.box(u0, v_min - 1, u1, v_max + 1))
    return float(strip.bounds[1]) if not strip.is_empty else float(v_min)


def snap_door_to_ground(opening: Opening, wall: Polygon, snap_m: float) -> Opening:
    """Extend a door down to the wall's bottom when it ends just above it."""
    if opening.kind != "door":
        return opening
    u0, v0, u1, v1 = opening.bounds
    ground = wall_bottom_at(wall, u0, u1)
    if abs(v0 - ground) > snap_m:
        return opening
    poly = opening.polygon_uv.copy()
    poly[np.isclose(poly[:, 1], v0, atol=1e-9), 1] = ground
    return replace(opening, polygon_uv=poly)


def _cluster_1d(values: np.ndarray, weights: np.ndarray, tol: float) -> np.ndarray:
    """Snap values that chain within ``tol`` to their group's weighted median.

    Groups of one keep their value.
    """
    order = np.argsort(values)
    out = values.astype(float).copy()
    sorted_vals = values[order]
    breaks = np.flatnonzero(np.diff(sorted_vals) > tol) + 1
    for group in np.split(order, breaks):
        if len(group) < 2:
            continue
        v, w = values[group], weights[group]
        o = np.argsort(v)
        cw = np.cumsum(w[o])
        out[group] = v[o][np.searchsorted(cw, 0.5 * cw[-1])]
    return out


def snap_rows_and_columns(openings: list[Opening], tol_m: float) -> list[Opening]:
    """Align the edges of rectangular openings that nearly line up."""
    rect_idx = [i for i, o in enumerate(openings) if is_axis_rectangle(o.polygon_uv)]
    if len(rect_idx) < 2:
        return openings
    b = np.array([openings[i].bounds for i in rect_idx])  # u0 v0 u1 v1
    w = np.array([max(openings[i].score, 1e-3) for i in rect_idx])
    snapped = np.stack([_cluster_1d(b[:, k], w, tol_m) for k in range(4)], axis=1)
    out = list(openings)
    for row, i in zip(snapped, rect_idx):
        u0, v0, u1, v1 = row
        if u1 - u0 > 0.05 and v1 - v0 > 0.05:  # a snap must not collapse an opening
            out[i] = replace(openings[i], polygon_uv=rectangle_uv(u0, v0, u1, v1))
    return out


def resolve_overlaps(openings: list[Opening], max_iou: float) -> list[Opening]:
    """Drop the weaker of strongly overlapping openings; split slight overlaps."""
    order = sorted(range(len(openings)), key=lambda i: -openings[i].score)
    kept: list[Opening] = []
    for i in order:
        cand = openings[i]
        pc = valid_polygon(cand.polygon_uv)
        drop = False
        for j, k in enumerate(kept):
            pk = valid_polygon(k.polygon_uv)
            inter = pc.intersection(pk).area
            if inter <= 0:
                continue
            if inter / pc.union(pk).area > max_iou or inter > 0.5 * min(pc.area, pk.area):
                drop = True
                break
            if is_axis_rectangle(cand.polygon_uv) and is_axis_rectangle(k.polygon_uv):
                cand, kept[j] = _split_rectangles(cand, k)
                pc = valid_polygon(cand.polygon_uv)
        if not drop:
            kept.append(cand)
    return sorted(kept, key=lambda o: (o.bounds[1], o.bounds[0]))


def _split_rectangles(a: Opening, b: Opening) -> tuple[Opening, Opening]:
    """Move the shared edge of two slightly overlapping rectangles to the overlap's middle."""
    au0, av0, au1, av1 = a.bounds
    bu0, bv0, bu1, bv1 = b.bounds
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
    wall = Polygon(facade.polygon_uv)
    if not wall.is_valid:
        wall = wall.buffer(0)
    out = []
    for o in openings:
        c = clip_to_wall(o, wall, opts.min_inside_fraction)
        if c is None:
            continue
        c = snap_door_to_ground(c, wall, opts.door_ground_snap_m)
        if plausible(c, opts):
            out.append(c)
    out = snap_rows_and_columns(out, opts.snap_tolerance_m)
    out = resolve_overlaps(out, opts.max_overlap_iou)
    # snapping and splitting may have pushed an edge off the wall: clip once more
    return [c for o in out if (c := clip_to_wall(o, wall, opts.min_inside_fraction)) is not None]
