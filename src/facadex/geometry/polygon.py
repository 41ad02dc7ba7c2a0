"""Planar polygons: the point-in-polygon test, an exact rasteriser, repair and IoU.

One even–odd (crossing-number) rule for every stage that asks "is this point inside"
(view-selection samples, renderer hits, agreement masks), one rasteriser for masks in
pixel coordinates (FRDS, the paper baseline, the pipeline's scores), and one repair of
self-touching outlines with the IoU built on it (fusion of views, the ground-truth metrics).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
import shapely
from shapely.geometry import Polygon

from facadex.errors import GeometryError


def _crossing_x(xa, ya, xb, yb, y):
    """Abscissa where the edge (xa, ya)-(xb, yb) crosses the line at height ``y``.

    The one expression both :func:`points_in_polygon` and :func:`fill_polygons` use: the
    same floating-point operations in the same order, so that a point on an edge is inside
    for both or for neither (two algebraically equal forms can differ in the last bit).
    """
    return xa + (y - ya) * (xb - xa) / (yb - ya)


def points_in_polygon(x, y, poly) -> np.ndarray:
    """Crossing-number test (half-open edges, so shared borders count once), vectorised.

    >>> points_in_polygon(np.array([0.5, 1.5]), np.array([0.5, 0.5]), np.array([[0, 0], [1, 0], [1, 1], [0, 1]]))
    array([ True, False])
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    inside = np.zeros(np.broadcast(x, y).shape, bool)
    p = np.asarray(poly, float)
    for (x1, y1), (x2, y2) in zip(p, np.roll(p, -1, axis=0)):
        if y1 == y2:
            continue
        cond = (y1 > y) != (y2 > y)
        xint = _crossing_x(x1, y1, x2, y2, y)
        inside ^= cond & (x < xint)
    return inside


def exact_rectangle_bounds(poly) -> tuple[float, float, float, float] | None:
    """``(u0, v0, u1, v1)`` of a polygon that is exactly an axis rectangle of positive size
    (four vertices, each edge exactly vertical or horizontal, in turn), else None.

    Such an outline is a valid simple polygon without asking shapely.

    >>> exact_rectangle_bounds(np.array([[0, 0], [2, 0], [2, 1], [0, 1.0]]))
    (0.0, 0.0, 2.0, 1.0)
    >>> exact_rectangle_bounds(np.array([[0, 0], [2, 0], [2, 1], [1e-9, 1.0]])) is None
    True
    """
    q = np.asarray(poly, dtype=np.float64)
    if q.shape != (4, 2):
        return None
    (a, b), (c, d), (e, f), (g, h) = q.tolist()
    # edges 1 and 3 vertical, 2 and 4 horizontal, or the other way round
    if not ((a == c and e == g and d == f and h == b) or (b == d and f == h and c == e and g == a)):
        return None
    u0, u1, v0, v1 = min(a, c, e), max(a, c, e), min(b, d, f), max(b, d, f)
    if not (u1 > u0 and v1 > v0 and math.isfinite(u1 - u0) and math.isfinite(v1 - v0)):
        return None
    return u0, v0, u1, v1


def points_in_polygon_grid(xs, ys, poly) -> np.ndarray:
    """:func:`points_in_polygon` of every grid point ``(xs[c], ys[r])``, as ``(len(ys), len(xs))``.

    The same answer, cell for cell, as ``points_in_polygon(*np.meshgrid(xs, ys), poly)``
    (``xs`` increasing): the crossings of each row are the same floats
    (:func:`_crossing_x`), and a point is inside when an odd number of them lie to its
    right, that is, between the first and second crossing, the third and fourth, ...; the
    row is filled span by span instead of testing every point against every edge.

    >>> sq = np.array([[0.2, 0.2], [2.2, 0.2], [1.2, 2.2]])
    >>> xs, ys = np.arange(4.0), np.arange(3.0)
    >>> bool((points_in_polygon_grid(xs, ys, sq) == points_in_polygon(*np.meshgrid(xs, ys), sq)).all())
    True
    """
    xs = np.asarray(xs, float)
    ys = np.asarray(ys, float)
    p = np.asarray(poly, float)
    box = exact_rectangle_bounds(p)
    if box is not None:  # two vertical edges over [v0, v1), crossed at exactly u0 and u1
        u0, v0, u1, v1 = box
        return ((v0 <= ys) & (ys < v1))[:, None] & ((u0 <= xs) & (xs < u1))[None, :]
    x1, y1 = p[:, 0], p[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    rows = ys[:, None]
    cross = ((y1 > rows) != (y2 > rows)) & (y1 != y2)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        xint = np.where(cross, _crossing_x(x1, y1, x2, y2, rows), np.inf)
    if not np.all(np.isfinite(xint[cross])) or (len(xs) > 1 and np.any(np.diff(xs) < 0)):
        grid_x, grid_y = np.meshgrid(xs, ys)
        return points_in_polygon(grid_x, grid_y, p)  # not a case the spans can take
    xint.sort(axis=1)
    a, b = xint[:, 0::2], xint[:, 1::2]  # a row crosses an even number of edges
    k = min(a.shape[1], b.shape[1])
    a, b = a[:, :k], b[:, :k]
    ok = np.isfinite(a) & np.isfinite(b)
    ri = np.broadcast_to(np.arange(len(ys))[:, None], a.shape)[ok]
    # points with a <= x < b: x < xint for the crossing b and those after it, not for a
    start = np.searchsorted(xs, a[ok], side="left")
    stop = np.searchsorted(xs, b[ok], side="left")
    mask = np.zeros((len(ys), len(xs)), dtype=bool)
    for r, c0, c1 in zip(ri.tolist(), start.tolist(), stop.tolist()):  # a span or two a row
        mask[r, c0:c1] = True
    return mask


def fill_polygons(polygons_xy: Iterable[np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """Rasterise polygons in pixel coordinates (centres at integers) into a bool mask.

    A pixel is set when its centre lies inside a polygon (even-odd rule, per polygon; the
    union over polygons), with the half-open rule on edges (``x_a <= col < x_b`` between
    the crossings of the row, ``y_min <= row < y_max`` for an edge), so that two polygons
    sharing an edge never both claim a pixel. Exact, unlike ``cv2.fillPoly``, which also
    draws the outline and so grows every polygon by about half a pixel.

    >>> m = fill_polygons([np.array([[10.2, 5.0], [19.8, 5.0], [19.8, 15.0], [10.2, 15.0]])], (30, 30))
    >>> int(m.sum()), np.nonzero(m.any(0))[0][[0, -1]].tolist()
    (90, [11, 19])
    """
    H, W = int(shape[0]), int(shape[1])
    mask = np.zeros((H, W), dtype=bool)
    for poly in polygons_xy:
        p = np.asarray(poly, dtype=np.float64).reshape(-1, 2)
        if len(p) < 3 or not np.all(np.isfinite(p)):
            raise GeometryError(f"cannot rasterise a polygon with {len(p)} vertices or non-finite ones")
        box = exact_rectangle_bounds(p)
        if box is not None:  # two vertical edges over rows y_lo <= row < y_hi, crossed at x_lo and x_hi
            x_lo, y_lo, x_hi, y_hi = box
            c0, c1 = (min(max(math.ceil(x), 0), W) for x in (x_lo, x_hi))
            r0, r1 = (min(max(math.ceil(y), 0), H) for y in (y_lo, y_hi))
            mask[r0:r1, c0:c1] = True
            continue
        r0 = max(0, int(np.ceil(p[:, 1].min())))
        r1 = min(H - 1, int(np.floor(p[:, 1].max())))
        if r1 < r0 or p[:, 0].max() < -0.5 or p[:, 0].min() > W - 0.5:
            continue
        rows = np.arange(r0, r1 + 1, dtype=np.float64)[:, None]
        x0, y0 = p[:, 0], p[:, 1]
        x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
        cross = (y0 <= rows) != (y1 <= rows)
        with np.errstate(divide="ignore", invalid="ignore"):
            xs = np.where(cross, _crossing_x(x0, y0, x1, y1, rows), np.inf)
        xs.sort(axis=1)
        a, b = xs[:, 0::2], xs[:, 1::2]
        k = min(a.shape[1], b.shape[1])
        a, b = a[:, :k], b[:, :k]
        ok = np.isfinite(a) & np.isfinite(b)
        ri = np.broadcast_to(np.arange(len(rows))[:, None], a.shape)[ok]
        start = np.clip(np.ceil(a[ok]), 0, W).astype(np.int64)
        stop = np.clip(np.ceil(b[ok]), 0, W).astype(np.int64)
        diff = np.zeros((len(rows), W + 1), dtype=np.int32)
        np.add.at(diff, (ri, start), 1)
        np.add.at(diff, (ri, stop), -1)
        mask[r0 : r1 + 1] |= np.cumsum(diff[:, :W], axis=1) > 0
    return mask


def valid_polygon(vertices) -> Polygon:
    """A valid shapely polygon of ``(N, 2)`` vertices: a self-touching or self-crossing outline
    (a detector's contour) is repaired with ``make_valid``, keeping every lobe, not dropped.

    >>> round(valid_polygon(np.array([[0, 0], [1, 1], [1, 0], [0, 1.]])).area, 6)  # a bow tie
    0.5
    """
    return repaired_polygon(vertices)[0]


def repaired_polygon(vertices) -> tuple[Polygon, bool]:
    """(:func:`valid_polygon` of ``vertices``, whether the outline was valid as it came).

    >>> [ok for _, ok in map(repaired_polygon, ([[0, 0], [1, 0], [1, 1.]], [[0, 0], [1, 1], [1, 0], [0, 1.]]))]
    [True, False]
    """
    p = Polygon(np.asarray(vertices, dtype=np.float64))
    if p.is_valid:
        return p, True
    return shapely.make_valid(p).buffer(0), False


def polygon_iou(a, b) -> float:
    """IoU of two polygons given as ``(N, 2)`` vertex arrays (repaired by :func:`valid_polygon`).

    >>> round(polygon_iou(np.array([[0, 0], [1, 0], [1, 1], [0, 1.]]), np.array([[0.5, 0], [1.5, 0], [1.5, 1], [0.5, 1.]])), 6)
    0.333333
    """
    return float(iou_matrix([a], [b])[0, 0])


def iou_matrix(polys_a: Sequence, polys_b: Sequence) -> np.ndarray:
    """Pairwise IoU of two lists of ``(N, 2)`` vertex arrays, ``(len(a), len(b))``.

    Polygons are repaired by :func:`valid_polygon`; pairs whose bounding boxes do not
    overlap are 0 without a polygon intersection.
    """
    A, B = len(polys_a), len(polys_b)
    m = np.zeros((A, B))
    if A == 0 or B == 0:
        return m
    ba = np.array([[*np.min(p, axis=0), *np.max(p, axis=0)] for p in polys_a])
    bb = np.array([[*np.min(p, axis=0), *np.max(p, axis=0)] for p in polys_b])
    overlap = ((ba[:, None, 0] < bb[None, :, 2]) & (bb[None, :, 0] < ba[:, None, 2])
               & (ba[:, None, 1] < bb[None, :, 3]) & (bb[None, :, 1] < ba[:, None, 3]))
    pa = [valid_polygon(p) for p in polys_a]
    pb = [valid_polygon(p) for p in polys_b]
    for i, j in zip(*np.nonzero(overlap)):
        inter = pa[i].intersection(pb[j]).area
        union = pa[i].area + pb[j].area - inter
        m[i, j] = inter / union if union > 0 else 0.0
    return m
