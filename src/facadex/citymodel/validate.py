"""Validity checks for CityJSON 2.0 files: the schema, and geometry in the spirit of val3dity.

:func:`validate` returns a list of :class:`ValidationError` (empty = valid). Two groups of
checks run:

* **schema** — the official CityJSON 2.0.2 JSON schemas, bundled in
  ``facadex/citymodel/schemas`` (never fetched). The top level and each city object are
  checked separately against their own type's schema (much faster than the schema's big
  ``oneOf``, and each error names its object).
* **geometry** — vertices are welded at 1 mm (as val3dity's snap tolerance), then for every
  surface of every geometry:

  ============================  =============================================================
  rule                          meaning (val3dity code where there is one)
  ============================  =============================================================
  ``vertex_index``              a boundary index outside ``vertices``
  ``consecutive_points_same``   a ring repeats a vertex twice in a row (102)
  ``too_few_points``            a ring with fewer than 3 distinct vertices (101)
  ``degenerate_surface``        an outer ring with (almost) zero area
  ``non_planar``                a vertex farther than ``tol_m`` from the surface plane (203)
  ``ring_self_intersection``    a ring crossing or touching itself (104)
  ``orientation_rings_same``    an inner ring oriented like its outer ring (208)
  ``inner_ring_outside``        a hole not inside its outer ring (206)
  ``inner_rings_nested``        a hole inside another hole (207)
  ``inner_rings_intersect``     rings of one surface crossing each other (201)
  ``interior_disconnected``     holes cutting the surface in pieces (205)
  ``shell_not_closed``          a shell edge used only once (302)
  ``non_manifold_edge``         a shell edge used more than twice (304)
  ``polygon_wrong_orientation`` a shell edge used twice in the same direction (307)
  ``shell_wrong_orientation``   an exterior shell whose normals point inwards (307)
  ``lod``                       a ``lod`` value not among CityJSON's
  ``semantics_values``          ``semantics.values`` not shaped like ``boundaries``
  ``semantic_type``             a semantic type not allowed for the object's type
  ``parent_children``           ``parent``/``children`` that do not point at each other
  ``missing_opening_surface``   an opening semantic object that no surface carries
  ``opening_not_coplanar``      a Window/Door farther than ``tol_m`` from its parent's plane
  ``opening_orientation``       a Window/Door facing the other way from its parent (flipped)
  ``opening_outside_parent``    a Window/Door that neither touches nor overlaps its parent
  ``opening_without_hole``      the parent surface still covers the opening (no hole)
  ``hole_not_filled``           a hole of a surface with ``children`` (openings) that neither
                                its openings nor another surface in its plane fill
  ============================  =============================================================

The per-vertex and per-edge work is vectorised over the whole file (numpy, shapely's array
functions); only per-opening checks loop, over openings.
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import shapely
import shapely.errors
from jsonschema.exceptions import best_match
from referencing import Registry, Resource

from facadex.citymodel.boundaries import SURFACE_DEPTH, weld_ids
from facadex.citymodel.reader import read_model_text
from facadex.errors import CityModelError

SCHEMA_VERSION = "2.0.2"
SCHEMA_DIR = Path(__file__).with_name("schemas") / f"cityjson-{SCHEMA_VERSION}"
_SCHEMA_BASE = f"https://www.cityjson.org/schemas/{SCHEMA_VERSION}/"

#: ``lod`` values allowed by CityJSON 2.0 (CityGML's and TU Delft's refined LODs).
VALID_LODS: frozenset[str] = frozenset(
    ["0", "1", "2", "3"] + [f"{a}.{b}" for a in range(4) for b in range(4)]
)
OPENING_TYPES = frozenset({"Window", "Door"})
_BUILDING_SEMANTICS = frozenset(
    {
        "RoofSurface", "GroundSurface", "WallSurface", "ClosureSurface", "OuterCeilingSurface",
        "OuterFloorSurface", "Window", "Door", "InteriorWallSurface", "CeilingSurface",
        "FloorSurface",
    }
)
_WATER_SEMANTICS = frozenset({"WaterSurface", "WaterGroundSurface", "WaterClosureSurface"})
_TRANSPORT_SEMANTICS = frozenset(
    {"TrafficArea", "AuxiliaryTrafficArea", "TransportationMarking", "TransportationHole"}
)
#: Semantic types allowed per city-object type (the spec's lists; Bridge and Tunnel objects
#: are given the Building list). Types starting with "+" (Extensions) are always allowed;
#: object types not listed here are not checked.
ALLOWED_SEMANTICS: dict[str, frozenset[str]] = {
    **{
        t: _BUILDING_SEMANTICS
        for t in (
            "Building", "BuildingPart", "BuildingRoom", "BuildingStorey", "BuildingUnit",
            "BuildingInstallation", "Bridge", "BridgePart", "BridgeInstallation", "BridgeRoom",
            "Tunnel", "TunnelPart", "TunnelInstallation", "TunnelHollowSpace",
        )
    },
    "WaterBody": _WATER_SEMANTICS,
    "Road": _TRANSPORT_SEMANTICS,
    "Railway": _TRANSPORT_SEMANTICS,
    "TransportSquare": _TRANSPORT_SEMANTICS,
    "Waterway": _TRANSPORT_SEMANTICS,
}

WELD_TOL_M = 0.001


@dataclass(frozen=True)
class ValidationError:
    """One problem found in a CityJSON file.

    Attributes
    ----------
    object_id : str or None
        The city object (None for file-level problems).
    geometry_index : int or None
        Index in the object's ``geometry`` list.
    surface : tuple of int or None
        Path into the geometry's ``boundaries`` down to the surface: ``(s,)`` for a
        MultiSurface, ``(shell, s)`` for a Solid, ``(solid, shell, s)`` for a MultiSolid.
    rule : str
        The check that failed (see the module docstring).
    message : str
    """

    object_id: str | None
    geometry_index: int | None
    surface: tuple[int, ...] | None
    rule: str
    message: str

    def __str__(self) -> str:
        where = []
        if self.object_id is not None:
            where.append(f"object {self.object_id}")
        if self.geometry_index is not None:
            where.append(f"geometry {self.geometry_index}")
        if self.surface is not None:
            where.append("surface " + "/".join(map(str, self.surface)))
        return f"{', '.join(where) or 'file'}: {self.rule}: {self.message}"

    def to_dict(self) -> dict:
        d = asdict(self)
        d["surface"] = list(self.surface) if self.surface is not None else None
        return d


# --------------------------------------------------------------------------- loading


def load_cityjson_any(path: str | Path) -> list[dict]:
    """Read a CityJSON file (one document) or CityJSONSeq (header + features) as JSON.

    Returns the list of JSON objects: one for a plain file; the header first, then each
    feature, for a sequence (``.jsonl`` names, or a file whose first line is a whole object
    followed by more). Raises :class:`CityModelError` when the file is not JSON.
    """
    path = Path(path)
    text = read_model_text(path)  # missing, binary (a JPEG, a gzip) and non-UTF-8 files named as such
    if path.name.endswith(".jsonl"):
        docs = []
        for lineno, line in enumerate(text.splitlines(), 1):
            if line.strip():
                try:
                    docs.append(json.loads(line))
                except json.JSONDecodeError as exc:
                    try:  # a single pretty-printed object under a .jsonl name
                        return [json.loads(text)]
                    except json.JSONDecodeError:
                        raise CityModelError(f"{path}: line {lineno} is not JSON ({exc.msg})") from exc
        if not docs:
            raise CityModelError(f"{path}: empty CityJSONSeq file")
        return docs
    try:
        return [json.loads(text)]
    except json.JSONDecodeError as exc:
        raise CityModelError(f"{path} is not JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from exc


# --------------------------------------------------------------------------- schema


@lru_cache(maxsize=1)
def _registry():
    resources = []
    for f in sorted(SCHEMA_DIR.glob("*.schema.json")):
        contents = json.loads(f.read_text(encoding="utf-8"))
        resources.append((contents["$id"], Resource.from_contents(contents)))
    return Registry().with_resources(resources)


@lru_cache(maxsize=None)
def _validator(ref: str):
    return jsonschema.Draft7Validator({"$ref": _SCHEMA_BASE + ref}, registry=_registry())


_KNOWN_TYPES: frozenset[str] | None = None


def _known_object_types() -> frozenset[str]:
    global _KNOWN_TYPES
    if _KNOWN_TYPES is None:
        co = json.loads((SCHEMA_DIR / "cityobjects.schema.json").read_text(encoding="utf-8"))
        _KNOWN_TYPES = frozenset(k for k, v in co.items() if isinstance(v, dict) and k[0].isupper())
    return _KNOWN_TYPES


def _schema_errors_top(doc: dict, kind: str) -> list[ValidationError]:
    """Top level (CityObjects and vertices stubbed out; those are checked elsewhere)."""
    stub = {k: v for k, v in doc.items() if k not in ("CityObjects", "vertices")}
    if "CityObjects" in doc:
        stub["CityObjects"] = {} if isinstance(doc["CityObjects"], dict) else doc["CityObjects"]
    if "vertices" in doc:
        stub["vertices"] = [] if isinstance(doc["vertices"], list) else doc["vertices"]
    ref = "cityjson.schema.json" if kind == "CityJSON" else "cityjsonfeature.schema.json"
    out = []
    for e in _validator(ref).iter_errors(stub):
        e = _deepest(e)
        loc = "/".join(map(str, e.absolute_path)) or "(top level)"
        out.append(ValidationError(None, None, None, "schema", f"{loc}: {_short(e.message)}"))
    verts = doc.get("vertices")
    if isinstance(verts, list) and verts:
        try:
            arr = np.asarray(verts, dtype=np.float64)
            ok = arr.ndim == 2 and arr.shape[1] == 3
        except (TypeError, ValueError):
            ok = False
        if not ok:
            out.append(ValidationError(None, None, None, "schema", "vertices: each vertex must be 3 numbers"))
    return out


def _schema_errors_objects(objects: dict) -> list[ValidationError]:
    out = []
    known = _known_object_types()
    for oid, obj in objects.items():
        t = obj.get("type") if isinstance(obj, dict) else None
        if isinstance(t, str) and t in known:
            ref = f"cityobjects.schema.json#/{t}"
        elif isinstance(t, str) and t.startswith("+"):
            ref = "cityobjects.schema.json#/ExtensionObject"
        else:
            out.append(ValidationError(oid, None, None, "schema", f"unknown city object type {t!r}"))
            continue
        obj, struct_errors = _stub_boundaries(oid, obj)
        out += struct_errors
        for e in _validator(ref).iter_errors(obj):
            e = _deepest(e)
            path = list(e.absolute_path)
            gi = path[1] if len(path) > 1 and path[0] == "geometry" and isinstance(path[1], int) else None
            loc = "/".join(map(str, path)) or "(object)"
            out.append(ValidationError(oid, gi, None, "schema", f"{loc}: {_short(e.message)}"))
    return out


def _nested(node, depth: int, leaf) -> bool:
    """``node`` is ``depth`` levels of lists whose leaves satisfy ``leaf``."""
    if depth == 0:
        return leaf(node)
    return isinstance(node, list) and all(_nested(n, depth - 1, leaf) for n in node)


def _is_index(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and x >= 0


def _stub(depth: int):
    node: Any = [0, 1, 2]
    for _ in range(depth - 1):
        node = [node]
    return node


def _stub_boundaries(oid: str, obj: dict) -> tuple[dict, list]:
    """The object with each geometry's ``boundaries`` and ``semantics.values`` checked here
    (nesting depth, non-negative integers) and replaced by a minimal stub of the same
    shape: jsonschema walking millions of indices is what makes schema checks slow."""
    geoms = obj.get("geometry") if isinstance(obj, dict) else None
    if not isinstance(geoms, list):
        return obj, []
    errors, new_geoms = [], []
    for gi, g in enumerate(geoms):
        depth = SURFACE_DEPTH.get(str(g.get("type"))) if isinstance(g, dict) else None
        if depth is None or not isinstance(g.get("boundaries"), list):
            new_geoms.append(g)
            continue
        g = dict(g)
        b = g["boundaries"]
        if not b:
            errors.append(ValidationError(oid, gi, None, "schema", "geometry/boundaries: empty"))
        elif not _nested(b, depth + 2, _is_index):
            errors.append(ValidationError(oid, gi, None, "schema", f"geometry/boundaries: must be {depth + 2} levels of arrays of vertex indices"))
        g["boundaries"] = _stub(depth + 2)
        sem = g.get("semantics")
        if isinstance(sem, dict) and "values" in sem:
            if not _nested(sem["values"], depth, lambda x: x is None or _is_index(x)):
                errors.append(ValidationError(oid, gi, None, "schema", f"geometry/semantics/values: must be {depth} levels of arrays of indices or null"))
            sem = dict(sem)
            sem["values"] = _values_stub(depth)
            if isinstance(sem.get("surfaces"), list) and sem["surfaces"]:
                errors += _semantic_schema_errors(oid, gi, sem["surfaces"])
                sem["surfaces"] = [{"type": "RoofSurface"}]
            g["semantics"] = sem
        new_geoms.append(g)
    obj = dict(obj)
    obj["geometry"] = new_geoms
    return obj, errors


_SEMANTIC_OK: dict[str, list[str]] = {}


def _semantic_schema_errors(oid, gi, surfaces: list) -> list:
    """Each distinct Semantic Object checked once against the schema (objects differing
    only in ``parent``/``children`` are the same check); those two checked here."""
    out = []
    for i, so in enumerate(surfaces):
        if not isinstance(so, dict):
            out.append(ValidationError(oid, gi, None, "schema", f"geometry/semantics/surfaces/{i}: not an object"))
            continue
        rest = {k: v for k, v in so.items() if k not in ("parent", "children")}
        try:
            key = json.dumps(rest, sort_keys=True)
        except (TypeError, ValueError):
            key = repr(rest)
        if key not in _SEMANTIC_OK:
            _SEMANTIC_OK[key] = [
                _short(_deepest(e).message) for e in _validator("geomprimitives.schema.json#/Semantics").iter_errors(rest)
            ]
        for msg in _SEMANTIC_OK[key]:
            out.append(ValidationError(oid, gi, None, "schema", f"geometry/semantics/surfaces/{i}: {msg}"))
        if "parent" in so and not _is_index(so["parent"]):
            out.append(ValidationError(oid, gi, None, "schema", f"geometry/semantics/surfaces/{i}/parent: must be an index"))
        if "children" in so and not (isinstance(so["children"], list) and all(_is_index(c) for c in so["children"])):
            out.append(ValidationError(oid, gi, None, "schema", f"geometry/semantics/surfaces/{i}/children: must be an array of indices"))
    return out


def _values_stub(depth: int):
    node: Any = [0]
    for _ in range(depth - 1):
        node = [node]
    return node


def _deepest(e):
    """For ``oneOf``/``anyOf`` failures, the most relevant sub-error (jsonschema's best_match)."""
    while e.context:
        branches = defaultdict(list)
        for sub in e.context:
            branches[sub.schema_path[0] if sub.schema_path else 0].append(sub)
        # drop the branches rejected only because their "type" is another one
        fitting = [
            errs for errs in branches.values()
            if not any(x.validator == "const" and list(x.relative_path)[-1:] == ["type"] for x in errs)
        ]
        pool = fitting[0] if len(fitting) == 1 else e.context
        e = best_match(pool)
    return e


def _short(msg: str, n: int = 200) -> str:
    return msg if len(msg) <= n else msg[: n - 3] + "..."


# --------------------------------------------------------------------------- flattening


@dataclass
class _Flat:
    """Every surface of every geometry, as flat arrays (rings in surface order)."""

    ring_vidx: list  # per ring: np.ndarray of global vertex indices
    ring_surface: list
    ring_outer: list
    surf_geom: list  # index into geoms
    surf_path: list
    surf_sem: list  # semantic index or -1
    surf_shell: list  # global shell id or -1
    shell_is_exterior: list
    geoms: list  # (object_id, geometry_index, geometry dict, object type)


def _flatten(chunks: Iterable[tuple[dict, int, int]], errors: list) -> _Flat:
    """chunks: (CityObjects, vertex offset, number of vertices of the chunk)."""
    f = _Flat([], [], [], [], [], [], [], [], [])
    for objects, offset, nv in chunks:
        for oid, obj in objects.items():
            if not isinstance(obj, dict):
                continue
            otype = obj.get("type", "")
            for gi, g in enumerate(obj.get("geometry", []) or []):
                if not isinstance(g, dict):
                    continue
                gtype = g.get("type")
                depth = SURFACE_DEPTH.get(str(gtype))
                if depth is None:
                    continue
                _check_lod(oid, gi, g, errors)
                gid = len(f.geoms)
                f.geoms.append((oid, gi, g, otype))
                values = _semantic_values(oid, gi, g, depth, errors)
                try:
                    _walk(f, g.get("boundaries", []), depth, (), gid, values, offset, nv, oid, gi, errors)
                except (TypeError, ValueError, IndexError) as exc:
                    errors.append(ValidationError(oid, gi, None, "schema", f"malformed boundaries ({exc})"))
    return f


def _check_lod(oid, gi, g, errors):
    lod = g.get("lod")
    if not isinstance(lod, str) or lod not in VALID_LODS:
        errors.append(
            ValidationError(oid, gi, None, "lod", f"lod {lod!r} is not a CityJSON 2.0 LoD (a string such as '2.2')")
        )


def _semantic_values(oid, gi, g, depth, errors):
    sem = g.get("semantics")
    if sem is None:
        return None
    values = sem.get("values") if isinstance(sem, dict) else None
    surfaces = sem.get("surfaces") if isinstance(sem, dict) else None
    if not isinstance(values, list) or not isinstance(surfaces, list):
        errors.append(ValidationError(oid, gi, None, "semantics_values", "semantics needs 'surfaces' and 'values' arrays"))
        return None
    return values


def _walk(f, node, depth, path, gid, values, offset, nv, oid, gi, errors):
    if depth == 1:
        if values is not None and (not isinstance(values, list) or len(values) != len(node)):
            errors.append(
                ValidationError(oid, gi, path or None, "semantics_values", "semantics.values does not match boundaries in length")
            )
            values = None
        nsem = len(f.geoms[gid][2]["semantics"]["surfaces"]) if values is not None else 0
        shell = -1
        if len(path) >= 1 and f.geoms[gid][2].get("type") in ("Solid", "MultiSolid", "CompositeSolid"):
            shell = len(f.shell_is_exterior)
            f.shell_is_exterior.append(path[-1] == 0)
        for s, surface in enumerate(node):
            spath = path + (s,)
            sem = -1
            if values is not None:
                v = values[s]
                if v is None:
                    sem = -1
                elif isinstance(v, int) and 0 <= v < nsem:
                    sem = v
                else:
                    errors.append(ValidationError(oid, gi, spath, "semantics_values", f"semantic value {v!r} is not an index into semantics.surfaces"))
            rings = []
            bad = False
            for ring in surface:
                r = np.asarray(ring, dtype=np.int64) if len(ring) else np.zeros(0, np.int64)
                if r.ndim != 1:
                    raise ValueError("a ring must be a list of vertex indices")
                if r.size and (r.min() < 0 or r.max() >= nv):
                    bad = True
                rings.append(r + offset)
            if bad:
                errors.append(ValidationError(oid, gi, spath, "vertex_index", f"a vertex index is outside the {nv} vertices"))
                continue
            if not rings:
                errors.append(ValidationError(oid, gi, spath, "too_few_points", "surface without rings"))
                continue
            sid = len(f.surf_geom)
            f.surf_geom.append(gid)
            f.surf_path.append(spath)
            f.surf_sem.append(sem)
            f.surf_shell.append(shell)
            for k, r in enumerate(rings):
                f.ring_vidx.append(r)
                f.ring_surface.append(sid)
                f.ring_outer.append(k == 0)
        return
    if values is not None and (not isinstance(values, list) or len(values) != len(node)):
        errors.append(ValidationError(oid, gi, path or None, "semantics_values", "semantics.values does not match boundaries in length"))
        values = None
    for i, child in enumerate(node):
        _walk(f, child, depth - 1, path + (i,), gid, None if values is None else values[i], offset, nv, oid, gi, errors)


# --------------------------------------------------------------------------- geometry


def _decode_vertices(doc: dict, transform: dict | None) -> np.ndarray:
    verts = doc.get("vertices", [])
    v = np.asarray(verts, dtype=np.float64).reshape(-1, 3) if len(verts) else np.zeros((0, 3))
    if transform:
        v = v * np.asarray(transform["scale"], float) + np.asarray(transform["translate"], float)
    return v


def _seg_reduce(func, values, starts):
    """``func.reduceat`` that tolerates empty input."""
    if len(starts) == 0:
        return np.zeros((0,) + values.shape[1:], values.dtype)
    return func.reduceat(values, starts, axis=0)


def _geometry_errors(chunks, V: np.ndarray, tol_m: float) -> list[ValidationError]:
    errors: list[ValidationError] = []
    f = _flatten(chunks, errors)

    def err(sid, rule, msg):
        gid = f.surf_geom[sid]
        oid, gi = f.geoms[gid][0], f.geoms[gid][1]
        errors.append(ValidationError(oid, gi, f.surf_path[sid], rule, msg))

    n_rings = len(f.ring_vidx)
    # semantic checks that need no coordinates
    _semantic_errors(f, errors)
    if n_rings == 0:
        return errors

    # weld vertices at 1 mm
    canon = weld_ids(V, WELD_TOL_M)

    ring_len0 = np.array([len(r) for r in f.ring_vidx])
    ring_surface = np.asarray(f.ring_surface)
    ring_outer = np.asarray(f.ring_outer)
    flat = np.concatenate(f.ring_vidx) if n_rings else np.zeros(0, np.int64)
    cid = canon[flat]
    ring_of = np.repeat(np.arange(n_rings), ring_len0)
    starts0 = np.concatenate([[0], np.cumsum(ring_len0)[:-1]])
    # consecutive duplicates (cyclic)
    pos = np.arange(len(flat))
    prev = pos - 1
    prev[starts0[ring_len0 > 0]] = (starts0 + ring_len0 - 1)[ring_len0 > 0]
    keep = cid != cid[prev] if len(flat) else np.zeros(0, bool)
    # a ring made of one repeated vertex keeps nothing: fine (too few points below)
    dup_rings = np.unique(ring_of[~keep])
    for r in dup_rings:
        if ring_len0[r] > 1:
            err(ring_surface[r], "consecutive_points_same", f"ring {_ring_name(r, ring_outer, ring_surface)} repeats a vertex (within {WELD_TOL_M * 1000:.0f} mm) twice in a row")
    ring_len = np.bincount(ring_of[keep], minlength=n_rings)
    few = ring_len < 3
    bad_surface = np.zeros(len(f.surf_geom), bool)
    for r in np.flatnonzero(few):
        err(ring_surface[r], "too_few_points", f"ring {_ring_name(r, ring_outer, ring_surface)} has {ring_len[r]} distinct vertices (< 3)")
        bad_surface[ring_surface[r]] = True

    # keep only rings of surfaces without such problems
    ring_ok = ~bad_surface[ring_surface]
    pos_ok = keep & ring_ok[ring_of]
    vid = flat[pos_ok]
    cidk = cid[pos_ok]
    rof = ring_of[pos_ok]
    rings = np.flatnonzero(ring_ok)  # ring ids in order
    rlen = ring_len[rings]
    rstart = np.concatenate([[0], np.cumsum(rlen)[:-1]]) if len(rings) else np.zeros(0, np.int64)
    remap = -np.ones(n_rings, np.int64)
    remap[rings] = np.arange(len(rings))
    rk = remap[rof]  # compact ring index per position
    P = V[vid]
    # positions relative to the first vertex of their ring (precision of world coordinates)
    origin_r = P[rstart] if len(rings) else np.zeros((0, 3))
    Q = P - origin_r[rk]
    nxt = np.arange(len(vid)) + 1
    ends = rstart + rlen
    nxt[ends - 1] = rstart
    area_vec = _seg_reduce(np.add, np.cross(Q, Q[nxt]), rstart) * 0.5  # per ring (Newell)

    surf_of_ring = ring_surface[rings]
    is_outer = ring_outer[rings]
    n_s = len(f.surf_geom)
    outer_of_surface = -np.ones(n_s, np.int64)
    outer_of_surface[surf_of_ring[is_outer]] = np.flatnonzero(is_outer)
    has_outer = outer_of_surface >= 0
    A = np.zeros((n_s, 3))
    A[has_outer] = area_vec[outer_of_surface[has_outer]]
    amag = np.linalg.norm(A, axis=1)
    degenerate = has_outer & (amag < 1e-6)
    for s in np.flatnonzero(degenerate):
        err(s, "degenerate_surface", f"outer ring area {amag[s]:.2e} m² is (almost) zero")
    plane_ok = has_outer & ~degenerate
    normal = np.zeros((n_s, 3))
    normal[plane_ok] = A[plane_ok] / amag[plane_ok, None]
    # centroid of the outer ring's vertices
    rsum = _seg_reduce(np.add, P, rstart)
    rmean = rsum / np.maximum(rlen, 1)[:, None]
    centre = np.zeros((n_s, 3))
    centre[has_outer] = rmean[outer_of_surface[has_outer]]
    # planarity: every vertex of every ring against its surface plane
    sp = surf_of_ring[rk]
    dist = np.abs(np.einsum("ij,ij->i", P - centre[sp], normal[sp]))
    dist[~plane_ok[sp]] = 0.0
    order = np.argsort(sp, kind="stable")
    sp_sorted = sp[order]
    s_first = np.searchsorted(sp_sorted, np.arange(n_s))
    s_present = np.bincount(sp, minlength=n_s) > 0
    maxdist = np.zeros(n_s)
    if len(sp):
        md = np.maximum.reduceat(dist[order], s_first[s_present])
        maxdist[s_present] = md
    nonplanar = plane_ok & (maxdist > tol_m)
    for s in np.flatnonzero(nonplanar):
        err(s, "non_planar", f"a vertex is {maxdist[s] * 1000:.1f} mm from the surface plane (tolerance {tol_m * 1000:.1f} mm)")

    # 2D coordinates in each surface's plane (e1, e2, n right-handed)
    e1 = np.zeros((n_s, 3))
    ax = np.where(np.abs(normal[:, 0:1]) > 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    e1 = ax - np.einsum("ij,ij->i", ax, normal)[:, None] * normal
    e1 /= np.maximum(np.linalg.norm(e1, axis=1), 1e-12)[:, None]
    e2 = np.cross(normal, e1)
    D = P - centre[sp]
    xy = np.stack([np.einsum("ij,ij->i", D, e1[sp]), np.einsum("ij,ij->i", D, e2[sp])], axis=1)

    ring_plane_ok = plane_ok[surf_of_ring]
    # orientation of inner rings: signed area in the outer ring's frame must be negative
    signed = np.einsum("ij,ij->i", area_vec, normal[surf_of_ring])
    wrong_inner = ~is_outer & ring_plane_ok & (signed > 0)
    for r in np.flatnonzero(wrong_inner):
        err(surf_of_ring[r], "orientation_rings_same", f"inner ring {_ring_k(rings[r], ring_outer)} turns the same way as the outer ring")

    # self-intersection of each ring (shapely, vectorised)
    pos_plane = ring_plane_ok[rk]
    ring_idx_pos = rk[pos_plane]
    lr = np.full(len(rings), None, dtype=object)
    if pos_plane.any():
        uniq_r = np.unique(ring_idx_pos)
        dense = np.searchsorted(uniq_r, ring_idx_pos)
        geoms = shapely.linearrings(xy[pos_plane], indices=dense)
        lr[uniq_r] = geoms
        simple = shapely.is_simple(geoms)
        for r in uniq_r[~simple]:
            err(surf_of_ring[r], "ring_self_intersection", f"ring {_ring_name(rings[r], ring_outer, ring_surface)} crosses or touches itself")
        ring_bad = np.zeros(len(rings), bool)
        ring_bad[uniq_r[~simple]] = True
    else:
        ring_bad = np.zeros(len(rings), bool)

    # holes: polygon validity for surfaces with inner rings and simple rings
    n_rings_s = np.bincount(surf_of_ring, minlength=n_s)
    surf_bad_ring = np.bincount(surf_of_ring, weights=ring_bad.astype(float), minlength=n_s) > 0
    with_holes = plane_ok & (n_rings_s > 1) & ~surf_bad_ring
    poly_of_surface = np.full(n_s, None, dtype=object)
    sel_r = np.flatnonzero(plane_ok[surf_of_ring] & ~surf_bad_ring[surf_of_ring])
    if len(sel_r):
        sel_s = surf_of_ring[sel_r]
        uniq_s, dense = np.unique(sel_s, return_inverse=True)
        polys = shapely.polygons(lr[sel_r], indices=dense)
        poly_of_surface[uniq_s] = polys
        hs = with_holes[uniq_s]
        if hs.any():
            reasons = shapely.is_valid_reason(polys[hs])
            for s, reason in zip(uniq_s[hs], reasons):
                rule = _hole_rule(reason)
                if rule:
                    err(s, rule, reason)

    # shells: each edge used exactly twice, in opposite directions
    surf_shell = np.asarray(f.surf_shell)
    shell_pos = surf_shell[sp] >= 0
    if shell_pos.any():
        a = cidk[shell_pos]
        b = cidk[nxt][shell_pos]
        sh = surf_shell[sp][shell_pos]
        sid_e = sp[shell_pos]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        fwd = (a < b).astype(np.int64)
        keys = np.stack([sh, lo, hi], axis=1)
        _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        inv = inv.reshape(-1)
        fsum = np.bincount(inv, weights=fwd, minlength=len(counts))
        c_e = counts[inv]
        f_e = fsum[inv]
        open_e = c_e == 1
        nonman_e = c_e > 2
        wrong_e = (c_e == 2) & ((f_e == 0) | (f_e == 2))
        for mask, rule, what in (
            (open_e, "shell_not_closed", "edge(s) used by only one surface"),
            (nonman_e, "non_manifold_edge", "edge(s) shared by more than two surfaces"),
            (wrong_e, "polygon_wrong_orientation", "edge(s) used twice in the same direction by neighbouring surfaces"),
        ):
            if mask.any():
                ss, cnt = np.unique(sid_e[mask], return_counts=True)
                for s, c in zip(ss, cnt):
                    p0 = P[shell_pos][mask][sid_e[mask] == s][0]
                    err(s, rule, f"{c} {what}, e.g. at ({p0[0]:.3f}, {p0[1]:.3f}, {p0[2]:.3f})")
        # signed volume of closed shells: exterior shells must enclose positive volume
        shells_open = np.unique(sh[open_e | nonman_e | wrong_e])
        ring_shell = surf_shell[surf_of_ring]
        rs_mask = (ring_shell >= 0) & ring_plane_ok
        if rs_mask.any():
            n_sh = len(f.shell_is_exterior)
            ref = np.zeros((n_sh, 3))
            first_ring = np.full(n_sh, -1)
            rr = np.flatnonzero(rs_mask)
            first_ring[ring_shell[rr][::-1]] = rr[::-1]
            present = first_ring >= 0
            ref[present] = origin_r[first_ring[present]]
            contrib = np.einsum("ij,ij->i", origin_r[rr] - ref[ring_shell[rr]], area_vec[rr]) / 3.0
            vol = np.bincount(ring_shell[rr], weights=contrib, minlength=n_sh)
            ext = np.asarray(f.shell_is_exterior)
            for shid in np.flatnonzero(present):
                if shid in shells_open:
                    continue
                if (ext[shid] and vol[shid] < 0) or (not ext[shid] and vol[shid] > 0):
                    s = ring_surface[rings[first_ring[shid]]]
                    kind = "exterior" if ext[shid] else "interior"
                    err(s, "shell_wrong_orientation", f"{kind} shell encloses {vol[shid]:.2f} m³: its surfaces face the wrong way")

    # openings against their parents
    geo = _Geo(P=P, rstart=rstart, rlen=rlen, rings=rings, surf_of_ring=surf_of_ring,
               is_outer=is_outer, normal=normal, centre=centre, plane_ok=plane_ok & ~nonplanar,
               e1=e1, e2=e2, poly=poly_of_surface)
    _opening_errors(f, geo, tol_m, err)
    return errors


def _ring_k(r, ring_outer):
    # index of the ring within its surface (0 = outer)
    k = 0
    while r - k - 1 >= 0 and not ring_outer[r - k]:
        k += 1
    return k


def _ring_name(r, ring_outer, ring_surface):
    k = _ring_k(r, ring_outer)
    return "0 (outer)" if k == 0 else f"{k} (inner)"


def _hole_rule(reason: str) -> str | None:
    if reason.startswith("Valid"):
        return None
    if reason.startswith("Hole lies outside shell"):
        return "inner_ring_outside"
    if reason.startswith("Nested holes"):
        return "inner_rings_nested"
    if reason.startswith("Interior is disconnected"):
        return "interior_disconnected"
    if reason.startswith("Ring Self-intersection"):
        return "ring_self_intersection"
    return "inner_rings_intersect"


@dataclass
class _Geo:
    P: np.ndarray
    rstart: np.ndarray
    rlen: np.ndarray
    rings: np.ndarray
    surf_of_ring: np.ndarray
    is_outer: np.ndarray
    normal: np.ndarray
    centre: np.ndarray
    plane_ok: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    poly: np.ndarray

    def surface_points(self, s) -> np.ndarray:
        rr = self._by_s.get(s, [])
        if not len(rr):
            return np.zeros((0, 3))
        return np.concatenate([self.P[self.rstart[r]: self.rstart[r] + self.rlen[r]] for r in rr])

    def surface_rings(self, s) -> list[np.ndarray]:
        rr = self._by_s.get(s, [])
        return [self.P[self.rstart[r]: self.rstart[r] + self.rlen[r]] for r in rr]

    def index(self):
        by = defaultdict(list)
        for r, s in enumerate(self.surf_of_ring):
            by[int(s)].append(r)
        self._by_s = by

    def polygon_in(self, s_target, s_src):
        """Surface ``s_src`` projected into the plane frame of ``s_target`` (cached)."""
        key = (int(s_target), int(s_src))
        cache = self.__dict__.setdefault("_poly_cache", {})
        if key not in cache:
            cache[key] = self._polygon_in(s_target, s_src)
        return cache[key]

    def _polygon_in(self, s_target, s_src):
        rings = self.surface_rings(s_src)
        c, a, b = self.centre[s_target], self.e1[s_target], self.e2[s_target]
        xy = [np.stack([(r - c) @ a, (r - c) @ b], axis=1) for r in rings]
        return shapely.Polygon(xy[0], xy[1:]) if len(xy[0]) >= 3 else shapely.Polygon()


def _semantic_errors(f: _Flat, errors: list) -> None:
    """Types per object type, parent/children consistency, unused opening semantics."""
    used = defaultdict(set)
    for s, g in enumerate(f.surf_geom):
        if f.surf_sem[s] >= 0:
            used[g].add(f.surf_sem[s])
    for gid, (oid, gi, g, otype) in enumerate(f.geoms):
        sem = g.get("semantics")
        if not isinstance(sem, dict) or not isinstance(sem.get("surfaces"), list):
            continue
        surfs = sem["surfaces"]
        allowed = ALLOWED_SEMANTICS.get(otype)
        n = len(surfs)
        for i, so in enumerate(surfs):
            if not isinstance(so, dict):
                continue
            t = so.get("type")
            if allowed is not None and isinstance(t, str) and not t.startswith("+") and t not in allowed:
                errors.append(ValidationError(oid, gi, None, "semantic_type", f"semantic surface {i} has type {t!r}, not allowed for a {otype}"))
            p = so.get("parent")
            if p is not None:
                if not isinstance(p, int) or not 0 <= p < n or p == i:
                    errors.append(ValidationError(oid, gi, None, "parent_children", f"semantic surface {i}: parent {p!r} is not another semantic surface"))
                elif i not in (surfs[p].get("children") or []):
                    errors.append(ValidationError(oid, gi, None, "parent_children", f"semantic surface {i} names parent {p}, whose children do not list {i}"))
            for c in so.get("children") or []:
                if not isinstance(c, int) or not 0 <= c < n or c == i:
                    errors.append(ValidationError(oid, gi, None, "parent_children", f"semantic surface {i}: child {c!r} is not another semantic surface"))
                elif surfs[c].get("parent") != i:
                    errors.append(ValidationError(oid, gi, None, "parent_children", f"semantic surface {i} lists child {c}, whose parent is {surfs[c].get('parent')!r}"))
            if t in OPENING_TYPES and (so.get("parent") is not None) and i not in used[gid]:
                errors.append(ValidationError(oid, gi, None, "missing_opening_surface", f"{t} semantic surface {i} (parent {so.get('parent')}) is carried by no surface"))
            if so.get("children"):
                for c in so["children"]:
                    if isinstance(c, int) and 0 <= c < n and c not in used[gid] and surfs[c].get("type") not in OPENING_TYPES:
                        errors.append(ValidationError(oid, gi, None, "missing_opening_surface", f"child {c} of semantic surface {i} is carried by no surface"))


def _opening_errors(f: _Flat, geo: _Geo, tol_m: float, err) -> None:
    geo.index()
    by_geom_sem = defaultdict(list)
    for s, (g, sem) in enumerate(zip(f.surf_geom, f.surf_sem)):
        if sem >= 0:
            by_geom_sem[(g, sem)].append(s)
    geoms_with_openings = set()
    geom_surfaces = defaultdict(list)
    for s, g in enumerate(f.surf_geom):
        if s in geo._by_s:
            geom_surfaces[g].append(s)
    openings_of_geom = defaultdict(list)
    for s, (g, sem) in enumerate(zip(f.surf_geom, f.surf_sem)):
        if sem >= 0:
            so = f.geoms[g][2]["semantics"]["surfaces"][sem]
            if isinstance(so, dict) and so.get("type") in OPENING_TYPES and s in geo._by_s:
                openings_of_geom[g].append(s)
    for s, (g, sem) in enumerate(zip(f.surf_geom, f.surf_sem)):
        if sem < 0:
            continue
        so = f.geoms[g][2]["semantics"]["surfaces"][sem]
        if not isinstance(so, dict) or so.get("type") not in OPENING_TYPES:
            continue
        geoms_with_openings.add(g)
        p = so.get("parent")
        if not isinstance(p, int) or s not in geo._by_s or not geo.plane_ok[s]:
            continue
        cands = [c for c in by_geom_sem.get((g, p), []) if geo.plane_ok[c] and c != s]
        if not cands:
            if not by_geom_sem.get((g, p)):
                err(s, "parent_children", f"parent semantic surface {p} is carried by no surface")
            continue
        pts = geo.surface_points(s)
        dists = [np.abs((pts - geo.centre[c]) @ geo.normal[c]).max() for c in cands]
        best = cands[int(np.argmin(dists))]
        dmin = float(np.min(dists))
        if dmin > tol_m:
            err(s, "opening_not_coplanar", f"{so['type']} is {dmin * 1000:.1f} mm off the plane of its parent (tolerance {tol_m * 1000:.1f} mm)")
            continue
        if geo.normal[s] @ geo.normal[best] < 0:
            err(s, "opening_orientation", f"{so['type']} faces the other way from its parent (flipped)")
        same_plane = [c for c, d in zip(cands, dists) if d <= tol_m]
        O = geo.polygon_in(best, s)
        if not O.is_valid:
            continue  # invalid rings are reported by the ring/hole rules
        walls = [geo.polygon_in(best, c) for c in same_plane]
        if not walls or not all(w.is_valid for w in walls):
            continue  # an invalid parent is reported by the ring/hole rules
        walls = [w for w in walls if not w.is_empty]
        # wall pieces do not overlap each other: the overlap is the sum over pieces
        overlap = sum(O.intersection(w).area for w in walls if O.intersects(w))
        if overlap > max(tol_m * O.length, 1e-6):
            err(s, "opening_without_hole", f"its parent still covers {overlap:.3f} m² of the {so['type']} (a hole is missing or does not match)")
            continue
        if min(O.distance(w) for w in walls) > tol_m:
            # a piece of an opening split over several wall pieces may touch only the
            # other pieces of openings in the same plane: that is attached too
            others = [
                o for o in openings_of_geom[g]
                if o != s and geo.plane_ok[o] and np.abs((geo.surface_points(o) - geo.centre[best]) @ geo.normal[best]).max() <= tol_m
            ]
            near = [q for q in (geo.polygon_in(best, o) for o in others) if q.is_valid and q.distance(O) <= tol_m]
            if not near:
                err(s, "opening_outside_parent", f"{so['type']} neither touches nor overlaps its parent surface")

    # holes of LOD3 walls/roofs must be filled by openings
    for s, (g, sem) in enumerate(zip(f.surf_geom, f.surf_sem)):
        if g not in geoms_with_openings or s not in geo._by_s or not geo.plane_ok[s]:
            continue
        rr = geo._by_s[s]
        if len(rr) < 2:
            continue
        so = f.geoms[g][2]["semantics"]["surfaces"][sem] if sem >= 0 else {}
        if not isinstance(so, dict) or so.get("type") in OPENING_TYPES or not so.get("children"):
            continue  # only surfaces that carry openings: other holes are the shell check's
        # what may fill a hole: the surface's openings, or any other surface in its plane
        # (a wall piece of the source model that fills it)
        same = [
            c for c in geom_surfaces[g]
            if c != s and geo.plane_ok[c] and abs(float(geo.normal[c] @ geo.normal[s])) > 0.99
            and abs(float((geo.centre[c] - geo.centre[s]) @ geo.normal[s])) <= tol_m
        ]
        fill_parts = [q for q in (geo.polygon_in(s, c) for c in same) if q.is_valid]
        try:
            fill = shapely.union_all(fill_parts) if fill_parts else shapely.Polygon()
        except shapely.errors.GEOSException:
            continue
        c0, a, b = geo.centre[s], geo.e1[s], geo.e2[s]
        for k, r in enumerate(rr[1:], 1):
            ring = geo.P[geo.rstart[r]: geo.rstart[r] + geo.rlen[r]]
            H = shapely.Polygon(np.stack([(ring - c0) @ a, (ring - c0) @ b], axis=1))
            if not H.is_valid:
                continue
            left = H.difference(fill).area if not fill.is_empty else H.area
            if left > max(tol_m * H.length, 1e-6):
                err(s, "hole_not_filled", f"inner ring {k}: {left:.3f} m² of the hole is covered by no Window/Door of this surface")


# --------------------------------------------------------------------------- entry point


def validate(document_or_path, *, schema: bool = True, geometry: bool = True, tol_m: float = 0.01) -> list[ValidationError]:
    """Check a CityJSON 2.0 document (or CityJSONSeq file) against the schema and geometry rules.

    Parameters
    ----------
    document_or_path : dict, list of dict, str or Path
        A parsed CityJSON document; a list ``[header, feature, ...]`` for CityJSONSeq; or a
        path to a ``.city.json``/``.json`` or ``.city.jsonl``/``.jsonl`` file.
    schema : bool
        Check the CityJSON 2.0.2 schemas (bundled, no network).
    geometry : bool
        Run the geometric and semantic checks (see the module docstring for the rules).
    tol_m : float
        Tolerance in metres for planarity and for openings against their parents.

    Returns
    -------
    list of ValidationError
        Empty when the file is valid.

    Raises
    ------
    CityModelError
        When a path cannot be read or is not JSON, or the input is not a CityJSON object.
    """
    if isinstance(document_or_path, (str, Path)):
        docs = load_cityjson_any(document_or_path)
    elif isinstance(document_or_path, dict):
        docs = [document_or_path]
    elif isinstance(document_or_path, list):
        docs = list(document_or_path)
    else:
        raise CityModelError(f"validate() takes a CityJSON dict, a list of them or a path; got {type(document_or_path).__name__}")
    if not docs or not isinstance(docs[0], dict) or docs[0].get("type") != "CityJSON":
        raise CityModelError("not a CityJSON document: its 'type' must be 'CityJSON'")
    header, features = docs[0], docs[1:]
    errors: list[ValidationError] = []
    for i, feat in enumerate(features):
        if not isinstance(feat, dict) or feat.get("type") != "CityJSONFeature":
            raise CityModelError(f"CityJSONSeq line {i + 2} is not a CityJSONFeature")

    if schema:
        errors += _schema_errors_top(header, "CityJSON")
        if isinstance(header.get("CityObjects"), dict):
            errors += _schema_errors_objects(header["CityObjects"])
        for feat in features:
            errors += [
                ValidationError(e.object_id, e.geometry_index, e.surface, e.rule, f"feature {feat.get('id')!r}: {e.message}")
                for e in _schema_errors_top(feat, "CityJSONFeature")
            ]
            if isinstance(feat.get("CityObjects"), dict):
                errors += _schema_errors_objects(feat["CityObjects"])

    if geometry:
        transform = header.get("transform")
        if transform is not None and not (
            isinstance(transform, dict) and len(transform.get("scale", [])) == 3 and len(transform.get("translate", [])) == 3
        ):
            errors.append(ValidationError(None, None, None, "schema", "transform needs 3 scale and 3 translate values"))
            return errors
        try:
            parts = [_decode_vertices(d, transform) for d in [header, *features]]
        except (TypeError, ValueError) as exc:
            errors.append(ValidationError(None, None, None, "schema", f"vertices cannot be read as numbers ({exc})"))
            return errors
        offsets = np.concatenate([[0], np.cumsum([len(p) for p in parts])])
        V = np.concatenate(parts) if parts else np.zeros((0, 3))
        chunks = [
            (d.get("CityObjects") if isinstance(d.get("CityObjects"), dict) else {}, int(offsets[i]), len(parts[i]))
            for i, d in enumerate([header, *features])
        ]
        errors += _geometry_errors(chunks, V, tol_m)
    return errors


def summarize(errors: list[ValidationError]) -> dict[str, int]:
    """Count of errors per rule.

    >>> summarize([ValidationError("a", 0, (0, 1), "non_planar", "x")] * 2)
    {'non_planar': 2}
    """
    out: dict[str, int] = {}
    for e in errors:
        out[e.rule] = out.get(e.rule, 0) + 1
    return out
