"""Merge several city models into one.

:func:`merge_models` joins models that share a CRS and a CityJSON version into one
:class:`~facadex.citymodel.model.CityModel` in the normalised form of
:mod:`facadex.citymodel.model`: one global float64 vertex array in world coordinates,
every object of every model in ``document["CityObjects"]``, geometry boundaries offset to
index the merged array. Typical uses: tiles of one city read separately, or synthetic
streets laid side by side into one benchmark tile.

What is merged, and how
-----------------------
* ``CityObjects``: all of them, in input order. Ids must be unique across the models
  (parents/children links stay valid because they name ids).
* ``vertices``: concatenated; each model's boundary indices (GeometryInstance reference
  points included) are offset by the vertices before it.
* ``geometry-templates``: concatenated; ``template`` indices and the templates' own
  boundary indices (into ``vertices-templates``) are offset likewise.
* ``appearance``: kept when at most one model has one (its indices point into its own
  arrays, which are unchanged); two or more appearances are refused.
* ``metadata``: the first model's, with ``geographicalExtent`` recomputed over the merged
  vertices when it was present; ``extensions``: the union (one name, one URL).
  Any other top-level member comes from the first model that has it.
* ``origin``: the centre of the merged vertices' bounding box rounded to 100 m in x and
  y, 0 in z (as :func:`facadex.citymodel.reader.load_city_model` chooses it).
* ``source_format``: ``"cityjsonseq"`` when every input is one (the features are kept,
  in order), else ``"cityjson"``.

Examples
--------
>>> import numpy as np
>>> from facadex.citymodel.model import CityModel
>>> def one(oid, x):
...     doc = {"type": "CityJSON", "version": "2.0", "CityObjects": {oid: {"type": "Building",
...            "geometry": [{"type": "MultiSurface", "lod": "1", "boundaries": [[[0, 1, 2]]]}]}}}
...     v = np.array([[x, 0, 0], [x + 1, 0, 0], [x, 1, 0]], float)
...     return CityModel(doc, v, np.zeros(3), "EPSG:7415", "2.0", "cityjson", [[oid]])
>>> m = merge_models([one("a", 85000.0), one("b", 85300.0)])
>>> m.city_objects["b"]["geometry"][0]["boundaries"]
[[[3, 4, 5]]]
>>> m.origin.tolist(), len(m.vertices)
([85200.0, 0.0, 0.0], 6)
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np

from facadex.citymodel.boundaries import shift_indices
from facadex.citymodel.model import CityModel

# the reader's own origin rule, so a merged model reads like a loaded one
from facadex.citymodel.reader import _origin
from facadex.errors import CityModelError, CRSError

__all__ = ["merge_models"]

def _shift_geometry(geom: dict, v_offset: int, t_offset: int) -> dict:
    if not isinstance(geom, dict):
        return geom
    out = dict(geom)
    if v_offset and "boundaries" in out:
        out["boundaries"] = shift_indices(out["boundaries"], v_offset)
    if t_offset and out.get("type") == "GeometryInstance" and isinstance(out.get("template"), int):
        out["template"] = out["template"] + t_offset
    return out


def _label(model: CityModel, k: int) -> str:
    return f"model {k + 1} ({model.source_path})" if model.source_path else f"model {k + 1}"


def _check_compatible(models: Sequence[CityModel]) -> None:
    first = models[0]
    for k, m in enumerate(models[1:], start=1):
        if m.crs != first.crs:
            raise CRSError(
                f"cannot merge city models in different reference systems: {_label(first, 0)} is in "
                f"{first.crs or 'no CRS'}, {_label(m, k)} in {m.crs or 'no CRS'}; reproject one first"
            )
        if m.version != first.version:
            raise CityModelError(
                f"cannot merge CityJSON {first.version} ({_label(first, 0)}) with CityJSON {m.version} "
                f"({_label(m, k)}); upgrade both with 'cjio FILE upgrade save OUT' first"
            )
    with_appearance = [k for k, m in enumerate(models) if m.document.get("appearance")]
    if len(with_appearance) > 1:
        raise CityModelError(
            "cannot merge the appearances (textures, materials) of several city models: "
            + ", ".join(_label(models[k], k) for k in with_appearance) + " have one; drop all but one "
            "(e.g. 'cjio FILE textures_remove materials_remove save OUT')"
        )


def _extent(vertices: np.ndarray) -> list[float]:
    return [float(x) for x in np.concatenate([vertices.min(axis=0), vertices.max(axis=0)])]


def merge_models(models: Sequence[CityModel]) -> CityModel:
    """One city model holding every object of ``models`` (see the module docstring).

    Parameters
    ----------
    models : sequence of CityModel
        At least one; all in the same CRS (``None`` counts as a CRS of its own) and the
        same CityJSON version. The inputs are not modified.

    Returns
    -------
    CityModel
        A new model; ``source_path`` is None.

    Raises
    ------
    CRSError
        The models are not all in the same reference system.
    CityModelError
        No model given, a city object id found in two models (the message names it),
        different CityJSON versions, or appearances in more than one model.
    """
    models = list(models)
    if not models:
        raise CityModelError("merge_models needs at least one city model; got none")
    for k, m in enumerate(models):
        if not isinstance(m, CityModel):
            raise CityModelError(f"merge_models takes CityModel objects; item {k + 1} is a {type(m).__name__}")
    _check_compatible(models)

    objects: dict = {}
    owner: dict[str, int] = {}
    templates: list = []
    template_vertices: list = []
    blocks: list[np.ndarray] = []
    roots: list[list[str]] = []
    extensions: dict = {}
    others: dict = {}
    v_count = 0
    for k, m in enumerate(models):
        verts = np.asarray(m.vertices, dtype=np.float64).reshape(-1, 3)
        tmpl = m.document.get("geometry-templates") or {}
        t_offset, tv_offset = len(templates), len(template_vertices)
        for t in tmpl.get("templates", []) or []:
            templates.append(_shift_geometry(copy.deepcopy(t), tv_offset, 0))
        template_vertices.extend(copy.deepcopy(tmpl.get("vertices-templates", []) or []))
        for oid, obj in m.city_objects.items():
            if oid in objects:
                raise CityModelError(
                    f"city object id {oid!r} is in {_label(models[owner[oid]], owner[oid])} and in "
                    f"{_label(m, k)}; ids must be unique to merge"
                )
            obj = copy.deepcopy(obj)
            if obj.get("geometry"):
                obj["geometry"] = [_shift_geometry(g, v_count, t_offset) for g in obj["geometry"]]
            objects[oid] = obj
            owner[oid] = k
        for name, ext in (m.document.get("extensions") or {}).items():
            if name in extensions and extensions[name] != ext:
                raise CityModelError(
                    f"extension {name!r} differs between the models ({extensions[name]} vs {ext}); cannot merge"
                )
            extensions[name] = copy.deepcopy(ext)
        for key, value in m.document.items():
            if key not in ("CityObjects", "geometry-templates", "extensions", "vertices", "transform") \
                    and key not in others:
                others[key] = copy.deepcopy(value)
        if m.source_format == "cityjsonseq":
            roots.extend([list(r) for r in m.feature_roots if r])
        blocks.append(verts)
        v_count += len(verts)

    vertices = np.concatenate(blocks, axis=0) if v_count else np.zeros((0, 3))
    document = others
    document["CityObjects"] = objects
    if extensions:
        document["extensions"] = extensions
    if templates or template_vertices:
        document["geometry-templates"] = {"templates": templates, "vertices-templates": template_vertices}
    meta = document.get("metadata")
    if isinstance(meta, dict) and "geographicalExtent" in meta and len(vertices):
        meta["geographicalExtent"] = _extent(vertices)
    all_seq = all(m.source_format == "cityjsonseq" for m in models)
    return CityModel(
        document=document,
        vertices=vertices,
        origin=_origin(vertices),
        crs=models[0].crs,
        version=models[0].version,
        source_format="cityjsonseq" if all_seq else "cityjson",
        feature_roots=roots if all_seq else [list(objects)],
        source_path=None,
    )
