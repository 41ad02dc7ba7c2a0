"""Triangles of the buildings of a city model (for ray casting and checks).

Every surface of each building's chosen geometry (see
:func:`~facadex.citymodel.lod.building_geometries`) is triangulated in its own plane
(:func:`~facadex.citymodel.triangulate.triangulate_surfaces`). Triangles keep the surface's
vertices exactly (no new points) and are oriented like the surface's outward normal (see
:func:`~facadex.citymodel.facades.outward_signs`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from facadex.citymodel.boundaries import weld_ids
from facadex.citymodel.facades import WELD_TOL_M, collect_surfaces, outward_signs, surface_geometry
from facadex.citymodel.lod import building_geometries
from facadex.citymodel.lod import building_ids as _all_building_ids
from facadex.citymodel.model import DEFAULT_LOD_PREFERENCE, CityModel
from facadex.citymodel.triangulate import triangulate_surfaces
from facadex.errors import CityModelError, UnsupportedGeometryError

__all__ = ["BuildingMesh", "building_triangles"]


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
    ids = list(_all_building_ids(model)) if building_ids is None else list(building_ids)
    for bid in ids:
        if bid not in model.city_objects:
            raise CityModelError(f"no city object with id {bid!r} in the model")
    vertices_local = model.vertices_local
    welded = weld_ids(model.vertices, WELD_TOL_M, anchor=model.weld_origin)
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
