"""Triangles of planar polygons with holes, and of a building's collected surfaces.

Each surface is projected onto its own plane (the Newell normal,
:func:`~facadex.geometry.plane.plane_basis`) and triangulated with *earcut*
(``mapbox_earcut``, holes supported). Where ``mapbox_earcut`` is not installed, shapely's
constrained Delaunay triangulation is used instead (same triangles up to the choice of
diagonals). Triangles keep the polygon's vertices exactly (no new points).
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import Polygon

from facadex.geometry.plane import plane_basis

try:
    import mapbox_earcut

    _HAVE_EARCUT = True
except ImportError:  # pragma: no cover - a declared dependency; shapely stands in without it
    _HAVE_EARCUT = False

__all__ = ["triangulate_polygon", "triangulate_surfaces"]


def _earcut(points2d: np.ndarray, ring_ends: np.ndarray) -> np.ndarray:
    if not _HAVE_EARCUT:  # pragma: no cover - depends on the environment
        return _shapely_triangles(points2d, ring_ends)
    idx = mapbox_earcut.triangulate_float64(np.ascontiguousarray(points2d, dtype=np.float64), ring_ends.astype(np.uint32))
    return np.asarray(idx, dtype=np.int64).reshape(-1, 3)


def _shapely_triangles(points2d: np.ndarray, ring_ends: np.ndarray) -> np.ndarray:
    starts = np.concatenate([[0], ring_ends[:-1]])
    rings = [points2d[s:e] for s, e in zip(starts, ring_ends)]
    poly = shapely.make_valid(Polygon(rings[0], rings[1:]))
    tris = shapely.constrained_delaunay_triangles(poly)
    coords = np.array([np.asarray(g.exterior.coords)[:3] for g in tris.geoms]) if not tris.is_empty else np.zeros((0, 3, 2))
    if len(coords) == 0:
        return np.zeros((0, 3), np.int64)
    # map the triangle corners back to the input vertices (nearest, they are the same points)
    d = np.linalg.norm(coords.reshape(-1, 1, 2) - points2d[None, :, :], axis=2)
    return d.argmin(axis=1).reshape(-1, 3)


def triangulate_polygon(points2d, ring_ends) -> np.ndarray:
    """Triangulate one polygon with holes.

    Parameters
    ----------
    points2d : (P, 2) float
        Outer ring then inner rings, back to back, each not closed.
    ring_ends : (R,) int
        Cumulative end index of each ring (``ring_ends[-1] == P``).

    Returns
    -------
    (K, 3) int
        Indices into ``points2d``; ``K = P - 2 + 2·(R - 1)`` for a simple polygon.

    Examples
    --------
    >>> sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1.]])
    >>> triangulate_polygon(sq, [4]).shape
    (2, 3)
    """
    pts = np.asarray(points2d, dtype=np.float64).reshape(-1, 2)
    ends = np.asarray(ring_ends, dtype=np.int64).reshape(-1)
    if len(pts) < 3:
        return np.zeros((0, 3), np.int64)
    return _earcut(pts, ends)


def triangulate_surfaces(surf, geo) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of every surface of a :class:`~facadex.citymodel.facades.BuildingSurfaces`.

    Returns
    -------
    tri : (K, 3) int
        Indices into ``geo.points``, oriented so that the triangle normal agrees with the
        surface's ring normal as stored in the file.
    tri_surface : (K,) int
        Surface index of each triangle.
    """
    pieces, owners = [], []
    for si in range(surf.n_surfaces):
        if not geo.area[si] > 0:
            continue
        rings = surf.rings[si]
        if len(rings) == 1:
            idx = np.arange(rings[0][1], rings[0][2])
        else:
            idx = np.concatenate([np.arange(a, b) for _, a, b in rings])
        e1, e2 = plane_basis(geo.normal[si])
        p = geo.points[idx]
        p2 = p @ np.stack([e1, e2], axis=1)
        p2 -= p2.mean(axis=0)
        ends = np.cumsum([b - a for _, a, b in rings])
        local = triangulate_polygon(p2, ends)
        if len(local) == 0:
            continue
        pieces.append(idx[local])
        owners.append(np.full(len(local), si, np.int64))
    if not pieces:
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    tri = np.concatenate(pieces)
    tri_surface = np.concatenate(owners)
    t = geo.points[tri]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    flip = np.einsum("ij,ij->i", n, geo.normal[tri_surface]) < 0
    tri[flip] = tri[flip][:, ::-1]
    return tri, tri_surface
