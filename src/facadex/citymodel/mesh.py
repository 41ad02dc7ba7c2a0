"""Triangles of the buildings of a city model (for ray casting and checks).

Every surface of each building's chosen geometry (see
:func:`~facadex.citymodel.lod.building_geometries`) is projected onto its own plane (the
Newell normal, :func:`~facadex.geometry.plane.plane_basis`) and triangulated with
*earcut* (``mapbox_earcut``, holes supported). Where ``mapbox_earcut`` is not installed,
shapely's constrained Delaunay triangulation is used instead (same triangles up to the
choice of diagonals). Triangles keep the surface's vertices exactly (no new points) and
are oriented like the surface's outward normal (see
:func:`~facadex.citymodel.facades.outward_signs`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from facadex.citymodel.boundaries import weld_ids
from facadex.citymodel.lod import building_geometries
from facadex.citymodel.lod import building_ids as _all_building_ids
from facadex.citymodel.model import DEFAULT_LOD_PREFERENCE, CityModel
from facadex.errors import CityModelError, UnsupportedGeometryError
from facadex.geometry.plane import plane_basis

__all__ = ["BuildingMesh", "triangulate_polygon", "triangulate_surfaces", "building_triangles"]


@dataclass(frozen=True)
class BuildingMesh:
    """Triangle soup of some buildings, in the local frame.

    Attributes
    ----------
    triangles : (T, 3, 3) float64
        Vertices of each triangle, local frame (world − ``CityModel.origin``), metres;
        counter-clockwise seen from outside the building.
    building_index : (T,) int32
        Index into :attr:`building_ids` of each triangle's building.
    building_ids : tuple of str
        The buildings, in the order asked for.
    """

    triangles: np.ndarray
    building_index: np.ndarray
    building_ids: tuple[str, ...]

    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])

    def triangle_areas(self) -> np.ndarray:
        """Area of each triangle, ``(T,)``."""
        t = self.triangles
        return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)


def _earcut(points2d: np.ndarray, ring_ends: np.ndarray) -> np.ndarray:
    try:
        import mapbox_earcut
    except ImportError:  # pragma: no cover - depends on the environment
        return _shapely_triangles(points2d, ring_ends)
    idx = mapbox_earcut.triangulate_float64(np.ascontiguousarray(points2d, dtype=np.float64), ring_ends.astype(np.uint32))
    return np.asarray(idx, dtype=np.int64).reshape(-1, 3)


def _shapely_triangles(points2d: np.ndarray, ring_ends: np.ndarray) -> np.ndarray:
    import shapely
    from shapely.geometry import Polygon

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


def building_triangles(
    model: CityModel,
    building_ids: Sequence[str] | None = None,
    *,
    lod=None,
    lod_preference: Sequence = DEFAULT_LOD_PREFERENCE,
) -> BuildingMesh:
    """Triangulate every surface of each building's chosen geometry.

    Parameters
    ----------
    model : CityModel
    building_ids : sequence of str, optional
        Default: every building (:func:`~facadex.citymodel.lod.building_ids`).
    lod : str or number, optional
        Explicit LOD; default ``lod_preference``. A building without that LOD is drawn at
        its preferred LOD instead, so that it still occludes.

    Returns
    -------
    BuildingMesh
        Local-frame triangles, oriented outward; buildings without surface geometry
        contribute no triangles but keep their place in ``building_ids``.
    """
    from facadex.citymodel.facades import WELD_TOL_M, collect_surfaces, outward_signs, surface_geometry

    ids = list(_all_building_ids(model)) if building_ids is None else list(building_ids)
    for bid in ids:
        if bid not in model.city_objects:
            raise CityModelError(f"no city object with id {bid!r} in the model")
    vertices_local = model.vertices_local
    welded = weld_ids(model.vertices, WELD_TOL_M)
    tris, owners = [], []
    for k, bid in enumerate(ids):
        try:
            geoms = building_geometries(model, bid, lod=lod, lod_preference=lod_preference)
        except UnsupportedGeometryError:
            raise
        except CityModelError:
            if lod is None:
                raise
            # the explicit LOD is absent: draw the building at its preferred LOD so that it
            # still occludes what lies behind it
            geoms = building_geometries(model, bid, lod_preference=lod_preference)
        if not geoms:
            continue
        surf = collect_surfaces(model, geoms)
        if surf.n_surfaces == 0:
            continue
        geo = surface_geometry(surf, vertices_local, welded)
        tri, tri_surface = triangulate_surfaces(surf, geo)
        if len(tri) == 0:
            continue
        sign, _ = outward_signs(surf, geo, triangles=(tri, tri_surface))
        flip = sign[tri_surface] < 0
        tri[flip] = tri[flip][:, ::-1]
        tris.append(geo.points[tri])
        owners.append(np.full(len(tri), k, np.int32))
    triangles = np.concatenate(tris) if tris else np.zeros((0, 3, 3))
    index = np.concatenate(owners) if owners else np.zeros(0, np.int32)
    return BuildingMesh(triangles=triangles, building_index=index, building_ids=tuple(ids))
