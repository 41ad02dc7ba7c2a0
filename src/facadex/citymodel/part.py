"""The part of a city model that some buildings need, as a model of its own.

A worker that extracts the façades of a stretch of buildings, or builds their mesh, needs
only those buildings' objects and the vertices they use, not the whole model
(:func:`model_part`): the façades and triangles it makes from the part are those the whole
model gives for these buildings (the same local frame, the same welding grid; tested).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from facadex.citymodel.boundaries import INDEX_DEPTH, flatten, unflatten
from facadex.citymodel.lod import descendants
from facadex.citymodel.model import CityModel

__all__ = ["INDEXES_INTO_WHOLE_MODEL", "WHOLE_MODEL_MEMBERS", "model_part", "renumbered_boundaries"]

#: Top-level members a part leaves out: indexed by the whole model's objects, as large as it.
WHOLE_MODEL_MEMBERS = ("appearance", "geometry-templates")
#: Members of a geometry that index into :data:`WHOLE_MODEL_MEMBERS` (textures and
#: materials into ``appearance``, a GeometryInstance's ``template`` into
#: ``geometry-templates``): a part's geometries go without them, so that it holds no index
#: into a member it lacks.
INDEXES_INTO_WHOLE_MODEL = ("texture", "material", "template")


def renumbered_boundaries(model: CityModel, wanted: Mapping[str, Iterable[int]]
                          ) -> tuple[dict[tuple[str, int], list], np.ndarray]:
    """The boundaries of the geometries ``wanted`` (object id → geometry indices) on the
    vertices they use: ``{(object id, geometry index): boundaries}`` renumbered, and
    ``used``, the model's id of each new vertex (sorted, so the order is the model's).
    ``model.vertices[used]`` are the part's vertices."""
    objects = model.city_objects
    flats = {}
    for oid, gis in wanted.items():
        geoms = objects[oid].get("geometry", []) or []
        for gi in gis:
            flats[(oid, gi)] = flatten(geoms[gi]["boundaries"], INDEX_DEPTH[geoms[gi]["type"]])
    used = np.unique(np.concatenate([f.indices for f in flats.values()])) if flats else np.zeros(0, np.int64)
    return {k: unflatten(f, np.searchsorted(used, f.indices)) for k, f in flats.items()}, used.astype(np.int64)


def model_part(model: CityModel, building_ids: Sequence[str]) -> CityModel:
    """The buildings ``building_ids``, each with its descendants (``children``, all the
    way down), on the vertices their geometries use (renumbered, in the whole's order).

    Objects are kept whole (every geometry, attribute and link; a link to an object left
    out stays as it is); of the document's other members, the small ones (metadata,
    extensions …) are shared with ``model``, not copied, and the ones that grow with the
    whole model, :data:`WHOLE_MODEL_MEMBERS` (textures, materials, templates), are left
    out: what a part is made for (façades, the mesh, the LOD3 cut) reads none of them
    (a building drawn with a template is refused, by its geometry's type, before any
    template is read), and a part shipped to a worker would carry the whole model's with
    it. So are the geometries' indices into them (:data:`INDEXES_INTO_WHOLE_MODEL`): a
    part never points into a member it does not have. The part keeps the model's origin,
    CRS and welding grid (:attr:`CityModel.weld_origin`).

    A part is an in-memory view for façade and mesh extraction (and the LOD3 cut), never
    written out or validated: where the model has a GeometryInstance, the part is not
    valid CityJSON (a GeometryInstance without its ``template`` breaks the schema). Write
    and validate the whole model, never a part.
    """
    objects = model.city_objects
    ids = list(dict.fromkeys(oid for b in building_ids for oid in descendants(model, b)))
    wanted = {oid: [gi for gi, g in enumerate(objects[oid].get("geometry", []) or [])
                    if isinstance(g, dict) and g.get("type") in INDEX_DEPTH and g.get("boundaries") is not None]
              for oid in ids}
    boundaries, used = renumbered_boundaries(model, wanted)
    part: dict[str, dict] = {}
    for oid in ids:
        obj = objects[oid]
        geoms = obj.get("geometry")
        if geoms:
            obj = {**obj, "geometry": [_part_geometry(g, boundaries.get((oid, gi))) for gi, g in enumerate(geoms)]}
        part[oid] = obj
    document = {k: v for k, v in model.document.items() if k != "CityObjects" and k not in WHOLE_MODEL_MEMBERS}
    document["CityObjects"] = part
    anchor = model.weld_origin if model.weld_origin is not None else (
        model.vertices.min(axis=0) if len(model.vertices) else None)
    return CityModel(document, model.vertices[used], model.origin, model.crs, model.version, model.source_format,
                     [], model.source_path, weld_origin=anchor)


def _part_geometry(geometry, boundaries: list | None):
    """A geometry of the part: on its renumbered ``boundaries`` (None: as it was), without
    its indices into the members a part leaves out; the rest shared with the whole."""
    if not isinstance(geometry, dict):
        return geometry
    out = {k: v for k, v in geometry.items() if k not in INDEXES_INTO_WHOLE_MODEL}
    if boundaries is not None:
        out["boundaries"] = boundaries
    return out
