"""A city model as the viewer draws it: merged triangle buffers per surface type and LOD.

:func:`build_scene` reads a CityJSON model (any file :func:`~facadex.citymodel.reader.load_city_model`
reads) and returns one JSON-ready dict, small enough to embed in a script:

* ``groups``: three groups of buffers, each with one merged buffer per surface type
  (``wall``, ``roof``, ``ground``, ``window``, ``door``, ``other``):

  - ``base``: the source geometry (LOD 2.2 > 1.3 > 1.2 > the highest other) of buildings
    that *also* have an LOD3 geometry; drawn in LOD2 mode;
  - ``lod3``: their LOD3 geometry; drawn in LOD3 mode;
  - ``only``: buildings without LOD3 geometry; drawn in both modes, so that a model with
    no openings still shows every building.

  A buffer is ``{"count": T, "positions": base64 float32 (V·3), "index": base64 uint32
  (T·3), "items": base64 uint32 (T,)}``, vertices shared within a surface only (so normals
  stay flat); positions are local (world − ``origin``), metres, z up. Each triangle's
  item indexes ``items``: the semantic surface it belongs to (building, type, façade,
  the surface's attributes), which a click shows.
* ``buildings``: id, attributes, the façade ids and per-façade values (every
  ``*_by_facade`` attribute), the report's entry for the building when one is attached.

Surfaces are triangulated with the project's earcut (:func:`~facadex.citymodel.triangulate.triangulate_polygon`),
in each surface's plane. A wall is given a façade id where one can be found: the façade
extraction of the source geometry (:func:`~facadex.citymodel.facades.extract_facades`, the
ids the pipeline and the report use), or, for LOD3 surfaces, the plane of the façade
(normal within 10°, plane within 0.3 m, inside its extent along the wall). Only buildings
(``Building``, ``BuildingPart`` and building-like extension types) are drawn.
"""

from __future__ import annotations

import base64
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from facadex.citymodel.facades import extract_facades
from facadex.citymodel.lod import building_ids, building_parts, normalise_lod
from facadex.citymodel.model import DEFAULT_LOD_PREFERENCE, CityModel
from facadex.citymodel.reader import load_city_model
from facadex.citymodel.triangulate import triangulate_polygon
from facadex.errors import FacadexError, GeometryError
from facadex.geometry.plane import plane_basis, ring_area_vectors

__all__ = ["GROUPS", "SURFACE_TYPES", "build_scene", "decode_buffer", "surface_type"]

SCENE_FORMAT = "facadex-viewer-scene"
SCENE_VERSION = 1
SURFACE_TYPES: tuple[str, ...] = ("wall", "roof", "ground", "window", "door", "other")
GROUPS: tuple[str, ...] = ("base", "lod3", "only")
_SEMANTIC_TYPE = {"WallSurface": "wall", "RoofSurface": "roof", "GroundSurface": "ground",
                  "Window": "window", "Door": "door"}
# nesting depth of surfaces in ``boundaries`` per geometry type (rings below them)
_SURFACE_DEPTH = {"MultiSurface": 1, "CompositeSurface": 1, "Solid": 2, "MultiSolid": 3, "CompositeSolid": 3}
_FACADE_COS = math.cos(math.radians(10.0))
_FACADE_PLANE_M = 0.3
_FACADE_U_MARGIN_M = 0.5


def surface_type(semantic: dict | None) -> str:
    """The viewer's colour class of a semantic surface (``other`` when unknown or absent).

    >>> surface_type({"type": "Window"}), surface_type({"type": "ClosureSurface"}), surface_type(None)
    ('window', 'other', 'other')
    """
    if not semantic:
        return "other"
    return _SEMANTIC_TYPE.get(semantic.get("type"), "other")


def _is_lod3(lod) -> bool:
    return normalise_lod(lod).startswith("3")


def _base_geometry_index(geoms: list) -> int | None:
    """The geometry drawn as LOD2: the first of the preference order, else the highest LOD below 3."""
    candidates = [(i, normalise_lod(g.get("lod", "0"))) for i, g in enumerate(geoms)
                  if isinstance(g, dict) and g.get("type") in _SURFACE_DEPTH and "lod" in g and not _is_lod3(g["lod"])]
    if not candidates:
        return None
    for pref in DEFAULT_LOD_PREFERENCE:
        for i, lod in candidates:
            if lod == pref:
                return i
    return max(candidates, key=lambda c: float(c[1]) if c[1].replace(".", "", 1).isdigit() else -1.0)[0]


def _surfaces(geom: dict):
    """``(path, rings, semantic index)`` of every surface of an areal geometry."""
    depth = _SURFACE_DEPTH[geom["type"]]
    values = (geom.get("semantics") or {}).get("values")

    def walk(node, vals, path, level):
        for k, child in enumerate(node):
            v = vals[k] if isinstance(vals, list) and k < len(vals) else None
            if level == depth:
                yield path + (k,), child, v if isinstance(v, int) else None
            else:
                yield from walk(child, v, path + (k,), level + 1)

    yield from walk(geom.get("boundaries") or [], values, (), 1)


@dataclass
class _Buffers:
    """Surfaces collected per (group, type) before merging: vertices, triangles, items."""

    points: dict = field(default_factory=lambda: defaultdict(list))
    triangles: dict = field(default_factory=lambda: defaultdict(list))
    items: dict = field(default_factory=lambda: defaultdict(list))
    n_points: dict = field(default_factory=lambda: defaultdict(int))

    def add(self, group: str, kind: str, points: np.ndarray, triangles: np.ndarray, item: int) -> None:
        key = (group, kind)
        self.points[key].append(points.astype(np.float32))
        self.triangles[key].append((triangles + self.n_points[key]).astype(np.uint32))
        self.items[key].append(np.full(len(triangles), item, np.uint32))
        self.n_points[key] += len(points)

    def encoded(self) -> dict:
        out = {g: {} for g in GROUPS}
        for (group, kind), parts in self.points.items():
            ids = np.concatenate(self.items[(group, kind)])
            out[group][kind] = {"count": len(ids), "positions": _b64(np.concatenate(parts)),
                                "index": _b64(np.concatenate(self.triangles[(group, kind)])), "items": _b64(ids)}
        return out


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()).decode("ascii")


def decode_buffer(buffer: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(triangles (T, 3, 3) float32, items (T,) uint32)`` of one encoded buffer (for tests and tools)."""
    pos = np.frombuffer(base64.b64decode(buffer["positions"]), dtype="<f4").reshape(-1, 3)
    index = np.frombuffer(base64.b64decode(buffer["index"]), dtype="<u4").reshape(-1, 3)
    ids = np.frombuffer(base64.b64decode(buffer["items"]), dtype="<u4")
    return pos[index], ids


def _triangulate_all(surfaces: list, vertices: np.ndarray) -> list:
    """Per surface ``(points (P, 3), triangles (K, 3) into them, unit normal, centroid)``, or None
    where degenerate.

    ``surfaces`` are ring lists (vertex indices); the outer rings' area vectors are computed
    in one call for all of them.
    """
    rings_of = [[r for r in rings if isinstance(r, list) and len(r) >= 3] for rings in surfaces]
    outer = [np.asarray(r[0], np.int64) for r in rings_of if r]
    if not outer:
        return [None] * len(surfaces)
    starts = np.cumsum([0] + [len(o) for o in outer[:-1]])
    area = ring_area_vectors(vertices[np.concatenate(outer)], starts)
    out, k = [], 0
    for rings in rings_of:
        if not rings:
            out.append(None)
            continue
        a = area[k]
        k += 1
        norm = float(np.linalg.norm(a))
        if not norm > 1e-9:
            out.append(None)
            continue
        normal = a / norm
        idx = np.concatenate([np.asarray(r, np.int64) for r in rings]) if len(rings) > 1 else np.asarray(rings[0], np.int64)
        pts = vertices[idx]
        centroid = pts[: len(rings[0])].mean(axis=0)
        e1, e2 = plane_basis(normal)
        try:
            tri = triangulate_polygon((pts - centroid) @ np.stack([e1, e2], axis=1), np.cumsum([len(r) for r in rings]))
        except (ValueError, GeometryError):
            tri = np.zeros((0, 3), np.int64)
        out.append((pts, tri, normal, centroid) if len(tri) else None)
    return out


@dataclass(frozen=True)
class _FacadePlane:
    facade_id: str
    origin: np.ndarray
    u_axis: np.ndarray
    normal: np.ndarray
    u_start: float
    u_end: float

    def holds(self, point: np.ndarray, normal: np.ndarray) -> bool:
        d = point - self.origin
        u = float(d @ self.u_axis) + self.u_start
        return (float(normal @ self.normal) >= _FACADE_COS and abs(float(d @ self.normal)) <= _FACADE_PLANE_M
                and self.u_start - _FACADE_U_MARGIN_M <= u <= self.u_end + _FACADE_U_MARGIN_M)


def _facade_index(model: CityModel) -> tuple[dict, dict, list[str]]:
    """Surface → façade id of the source geometry, the façade planes per building, and notes."""
    try:
        facades = extract_facades(model)
    except FacadexError as exc:
        return {}, {}, [f"façades could not be extracted ({exc}); walls are shown without façade ids"]
    by_surface, planes = {}, defaultdict(list)
    for f in facades:
        for seg in f.segments:
            planes[f.building_id].append(_FacadePlane(f.facade_id, seg.origin, seg.u_axis, seg.normal,
                                                      seg.u_start, seg.u_end))
            for ref in seg.surfaces:
                by_surface[(ref.object_id, ref.geometry_index, ref.path)] = f.facade_id
    return by_surface, planes, []


def _facade_of_opening(semantic: dict) -> str | None:
    oid = semantic.get("facadex_opening_id") if semantic else None
    return str(oid).rsplit("#", 1)[0] if oid and "#" in str(oid) else None


def _json_value(v):
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    if isinstance(v, (list, tuple)):
        return [_json_value(x) for x in v[:20]]
    if isinstance(v, dict):
        return {str(k): _json_value(x) for k, x in list(v.items())[:50]}
    return str(v)


def _per_facade(attributes: dict) -> dict:
    """Every ``<name>_by_facade`` attribute turned around: façade id → {name: value}."""
    out = defaultdict(dict)
    for key, val in attributes.items():
        if key.endswith("_by_facade") and isinstance(val, dict):
            for fid, v in val.items():
                out[str(fid)][key[: -len("_by_facade")]] = _json_value(v)
    return dict(out)


def build_scene(model_or_path, *, name: str | None = None) -> dict:
    """The viewer's scene of a city model (see the module docstring for the layout).

    Parameters
    ----------
    model_or_path : CityModel or path
        A loaded model, or a CityJSON / CityJSONSeq file.
    name : str, optional
        Shown as the title; default the file name.

    Returns
    -------
    dict
        JSON-ready; ``buildings``, ``items``, ``groups``, ``center``, ``radius``, ``notes``.

    Raises
    ------
    CityModelError
        The file is not CityJSON (from the reader).
    """
    model = model_or_path if isinstance(model_or_path, CityModel) else load_city_model(Path(model_or_path))
    if name is None:
        name = model.source_path.name if model.source_path else "city model"
    vertices = model.vertices_local
    objects = model.city_objects
    by_surface, planes, notes = _facade_index(model)
    buffers = _Buffers()
    items: list[dict] = []
    buildings: list[dict] = []
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for bi, bid in enumerate(building_ids(model)):
        attrs = objects[bid].get("attributes") or {}
        parts = building_parts(model, bid)
        has_lod3 = any(_is_lod3(g.get("lod", "0")) for oid in parts for g in objects[oid].get("geometry", []) or []
                       if isinstance(g, dict) and "lod" in g)
        facade_ids: set[str] = set()
        for oid in parts:
            geoms = objects[oid].get("geometry", []) or []
            chosen = [(_base_geometry_index(geoms), "base" if has_lod3 else "only")]
            chosen += [(gi, "lod3") for gi, g in enumerate(geoms)
                       if isinstance(g, dict) and g.get("type") in _SURFACE_DEPTH and _is_lod3(g.get("lod", "0"))]
            for gi, group in chosen:
                if gi is None:
                    continue
                geom = geoms[gi]
                sem_surfaces = (geom.get("semantics") or {}).get("surfaces") or []
                listed = list(_surfaces(geom))
                meshed = _triangulate_all([rings for _, rings, _ in listed], vertices)
                for (path, _, si), t in zip(listed, meshed):
                    if t is None:
                        continue
                    pts, tri, normal, centroid = t
                    sem = sem_surfaces[si] if si is not None and si < len(sem_surfaces) else None
                    kind = surface_type(sem)
                    fid = None
                    if kind in ("wall", "window", "door"):
                        fid = by_surface.get((oid, gi, path)) or _facade_of_opening(sem)
                        if fid is None:
                            fid = next((p.facade_id for p in planes.get(bid, ()) if p.holds(centroid, normal)), None)
                    if fid:
                        facade_ids.add(fid)
                    item = {"b": bi, "t": kind, "f": fid}
                    extra = {k: _json_value(v) for k, v in (sem or {}).items() if k not in ("type", "parent", "children")}
                    if extra:
                        item["a"] = extra
                    items.append(item)
                    buffers.add(group, kind, pts, tri, len(items) - 1)
                    lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))
        buildings.append({"id": bid, "type": objects[bid].get("type"), "lod3": bool(has_lod3),
                          "attributes": {k: _json_value(v) for k, v in attrs.items() if not k.endswith("_by_facade")},
                          "facade_values": _per_facade(attrs), "facades": sorted(facade_ids)})
    if not np.all(np.isfinite(lo)):
        lo, hi = np.zeros(3), np.zeros(3)
        notes.append("the model has no building surfaces to draw")
    center = (lo + hi) / 2
    return {
        "format": SCENE_FORMAT, "version": SCENE_VERSION, "name": name, "crs": model.crs,
        "origin": [float(x) for x in model.origin],
        "center": [round(float(x), 3) for x in center],
        "radius": round(float(max(np.linalg.norm(hi - lo) / 2, 1.0)), 3),
        "buildings": buildings, "items": items, "groups": buffers.encoded(),
        "report": None, "notes": notes,
    }
