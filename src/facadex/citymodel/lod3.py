"""Write LOD3 CityJSON: the original model plus an LOD3 geometry with the openings punched in.

:func:`build_lod3_document` returns a CityJSON 2.0 document (a dict); :func:`write_lod3`
writes it atomically as CityJSON (``.city.json``/``.json``) or CityJSONSeq
(``.city.jsonl``/``.jsonl``). What the output holds (docs/formats.md, "LOD3 CityJSON out"):

* every original object, attribute and geometry, upgraded to the CityJSON 2.0 structure
  (``version`` "2.0", ``lod`` values as strings, ``metadata.referenceSystem`` in the OGC
  URL form, integer vertices with a ``transform``: scale 1 mm, translate near the model's
  local origin and on the source's millimetre grid);
* for every (object, geometry) that the given façades came from, one more geometry: a copy
  of it with ``lod`` "3.0" (default) in which

  - a window (or a door off the ground) is an inner ring of its wall surface, and the
    window polygon fills the hole as a surface with semantics ``Window``/``Door``;
  - a door whose sill is within ``door_ground_tol_m`` (5 cm) of the bottom of the façade
    is extended down to the wall's lower edge: it becomes a notch of the wall's outer ring;
  - the wall pieces an opening covers are merged into one surface where they are one wall
    (same shell, same semantic object, every vertex within ``MERGE_PLANE_TOL_M`` of one
    plane), so that the opening is one polygon; where they are not (the segments of a
    chained or curved façade, pieces of a twisted wall), the opening is split at their
    shared edges into one polygon per piece, all of them pointing at the opening's one
    semantic object;
  - openings are clipped to the façade; an opening whose clipped remainder is smaller than
    ``min_opening_area_m2`` or than ``min_kept_fraction`` of its own area is dropped
    (counted in ``facadex_openings_dropped``); opening vertices within ``snap_m`` (2 cm)
    of a wall edge are snapped onto it (no slivers); an opening that overlaps, touches or
    comes within ``snap_m`` of an earlier one (by score) is cut back so that a wall strip
    ``snap_m`` wide separates them (openings never share an edge, so each reads back as
    one opening);
  - rings follow the source surface's orientation (CityJSON: outer rings counter-clockwise
    seen from outside, inner rings clockwise); an opening surface is oriented like its wall,
    so over a closed shell every edge is used twice in opposite directions;
  - each façade's walls that carry openings get their own copy of their semantic object
    with ``children`` → the openings; each opening has one semantic object (``Window`` or
    ``Door``, with ``parent`` → that wall, ``facadex_opening_id``, ``facadex_score``) that
    all its polygons share. Textures and materials are not carried over to the LOD3 copy.

* attributes on the top-level Building and on every object that carries façades
  (``facadex_wwr``, ``facadex_wwr_by_facade``, counts, areas, ``facadex_provenance``;
  ``facadex_openings_not_cut`` names a façade whose openings GEOS could not overlay).

How the cutting works
---------------------
Each façade is one planar arrangement in its (u, v) frame: its wall pieces and openings
are overlaid with shapely's set operations on one precision grid, :data:`GRID_M` (2 mm),
so every piece of wall and every part of an opening comes out of the same noded linework
and neighbours share their edges vertex for vertex. A vertex of the arrangement is a source
vertex where it is the grid point of one; otherwise it is new: lifted onto the source edge
it lies on (interpolated between the edge's 3D ends) or onto the wall's plane. New vertices
on a source edge are inserted into every other ring of the geometry that uses that edge
(the ground under a door, the neighbour of a split wall, the roof over a clipped window),
so the shell stays closed. Vertices are welded on the output grid itself (1 mm cells of
the ``transform``): two vertices are one exactly when the file would hold one integer
triple for both. Two grid points of the arrangement are at least 2 mm apart, so they never
fall into one 1 mm cell.

Everything up to the weld depends on one façade's surfaces and openings only, so it can
run where the building ran (:func:`cut_facades`, on a part of the model,
:func:`lod3_source`): the record holds each ring as source vertex ids and the integer
grid cells of its new points, and the writer (``precut``) only gives those points their
ids on the one vertex list, in the order it would itself, and inserts the new vertices
on shared source edges. The document is the same either way.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import hashlib
import itertools
import json
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import shapely.errors
from shapely.geometry import MultiPolygon, Polygon, box
from shapely.geometry.polygon import orient

from facadex import __version__
from facadex.citymodel.boundaries import (
    INDEX_DEPTH,
    SURFACE_DEPTH,
    GridVertices,
    flatten,
    iter_surfaces,
    surface_at,
    unflatten,
    value_skeleton,
)
from facadex.citymodel.facade import Facade, SurfaceRef
from facadex.citymodel.lod import normalise_lod
from facadex.citymodel.model import CityModel
from facadex.citymodel.part import renumbered_boundaries
from facadex.errors import CityModelError, InputError, OutputError
from facadex.fileio import atomic_text_writer

__all__ = [
    "DEFAULT_LOD3",
    "CutOptions",
    "Lod3Source",
    "build_lod3_document",
    "cut_facades",
    "lod3_source",
    "reference_system_url",
    "write_lod3",
]

DEFAULT_LOD3 = "3.0"
#: Output vertex grid (m): the ``transform`` scale.
SCALE = 0.001
#: Precision grid (m) of every set operation of a façade's arrangement (the weld grid).
GRID_M = 0.002
#: Wall pieces under one opening merge into one surface when every vertex of the merged
#: surface lies within this distance (m) of one plane.
MERGE_PLANE_TOL_M = 0.002
#: Parts of an opening or a wall smaller than this (m²) are dropped as overlay dust.
_DUST_M2 = 1e-4
#: A geometry whose edge comes this close (m) to a façade's source edge may get that
#: façade's new vertices (a T-junction: a point in the millimetre cell of one of its
#: vertices); far more than the 1.7 mm a cell spans: a streamed writer only holds it longer.
_NEAR_EDGE_M = 0.01
#: Façade edges looked up at a time for the geometries they touch (bounds the pairs held).
_NEAR_CHUNK = 8192


def reference_system_url(crs: str | None) -> str | None:
    """``"EPSG:7415"`` → ``"https://www.opengis.net/def/crs/EPSG/0/7415"`` (None stays None).

    >>> reference_system_url("EPSG:7415")
    'https://www.opengis.net/def/crs/EPSG/0/7415'
    """
    if not crs:
        return None
    auth, _, code = crs.partition(":")
    if not code or not code.isdigit():
        return None
    return f"https://www.opengis.net/def/crs/{auth.upper()}/0/{code}"


# --------------------------------------------------------------------------- wall pieces


@dataclasses.dataclass(frozen=True)
class _Piece:
    """One source wall surface of a façade, in the façade's (u, v) frame."""

    ref: SurfaceRef
    seg: int
    rings: list[np.ndarray]  # vertex indices per ring (outer first)
    uv: list[np.ndarray]  # (n, 2) per ring
    xyz: list[np.ndarray]  # (n, 3) local per ring
    polygon: Polygon  # on the grid, in façade (u, v); None (and no rings) for a piece of a cut record
    ccw: bool  # outer ring counter-clockwise in (u, v)
    semantic: int | None  # the surface's semantics value in the source
    semantic_object: dict | None

    @property
    def container(self) -> tuple:
        """The shell (or MultiSurface) that holds the surface."""
        return (self.ref.object_id, self.ref.geometry_index, tuple(self.ref.path[:-1]))


def _grid_points(uv: np.ndarray) -> np.ndarray:
    """(n, 2) points as GEOS puts them on the grid (integers: multiples of GRID_M)."""
    snapped = shapely.get_coordinates(shapely.set_precision(shapely.points(uv), GRID_M))
    return np.rint(snapped / GRID_M).astype(np.int64)


def _claim(facade: Facade, claimed: set) -> list[tuple[int, SurfaceRef]]:
    """The façade's source surfaces (segment index, ref) that no earlier façade (nor an
    earlier segment of this one) took, now taken: each surface is cut once."""
    out = []
    for k, seg in enumerate(facade.segments):
        for ref in seg.surfaces:
            key = (ref.object_id, ref.geometry_index, tuple(ref.path))
            if key not in claimed:
                claimed.add(key)
                out.append((k, ref))
    return out


def _surface_of(model: CityModel, facade: Facade, ref: SurfaceRef) -> tuple[list, int | None, dict | None]:
    """A source surface's rings (vertex ids), its semantics value and semantic object."""
    obj = model.city_objects.get(ref.object_id)
    if obj is None:
        raise CityModelError(f"façade {facade.facade_id}: object {ref.object_id!r} is not in the model")
    try:
        geom = obj["geometry"][ref.geometry_index]
        rings = surface_at(geom["boundaries"], ref.path)
    except (KeyError, IndexError, TypeError) as exc:
        raise CityModelError(f"façade {facade.facade_id}: surface {ref} is not in the model") from exc
    sem = geom.get("semantics") or {}
    values = sem.get("values")
    try:
        value = surface_at(values, ref.path) if values is not None else None
    except (IndexError, TypeError):
        value = None
    value = value if isinstance(value, int) and 0 <= value < len(sem.get("surfaces", [])) else None
    return rings, value, sem["surfaces"][value] if value is not None else None


def _pieces_of(model: CityModel, facade: Facade, refs: list[tuple[int, SurfaceRef]]) -> list[_Piece]:
    """The façade's source surfaces ``refs`` (:func:`_claim`) in its (u, v) frame; a
    surface that is no polygon there is left out."""
    out = []
    V = model.vertices_local
    for k, ref in refs:
        seg = facade.segments[k]
        rings, value, sem_object = _surface_of(model, facade, ref)
        rings = [np.asarray(r, dtype=np.int64) for r in rings]
        xyz = [V[r] for r in rings]
        uv = [np.stack([(p - seg.origin) @ seg.u_axis + seg.u_start, (p - seg.origin) @ seg.v_axis], axis=1) for p in xyz]
        poly = shapely.make_valid(shapely.set_precision(Polygon(uv[0], uv[1:]), GRID_M))
        if poly.geom_type != "Polygon" or poly.area <= 1e-6:
            continue
        x, y = uv[0][:, 0], uv[0][:, 1]
        ccw = float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) > 0
        out.append(_Piece(ref, k, rings, uv, xyz, poly, ccw, value, sem_object))
    return out


# --------------------------------------------------------------------------- openings


def _polygons(geom) -> list[Polygon]:
    if geom.is_empty:
        return []
    if geom.geom_type == "Polygon":
        return [geom]
    if hasattr(geom, "geoms"):
        return [p for g in geom.geoms for p in _polygons(g)]
    return []


def _areal(geom):
    """Only the polygonal parts of an overlay result (lines and points dropped)."""
    polys = _polygons(geom)
    if not polys:
        return Polygon()
    return polys[0] if len(polys) == 1 else MultiPolygon(polys)


def _segments(lines) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points (K, 2) of every segment of a (multi)line geometry."""
    starts, ends = [], []
    for part in shapely.get_parts(lines):
        if part.geom_type in ("LineString", "LinearRing"):
            c = np.asarray(part.coords)[:, :2]
            if len(c) >= 2:
                starts.append(c[:-1])
                ends.append(c[1:])
    if not starts:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(starts), np.concatenate(ends)


def _snap_to_edges(geom, edges, tol: float):
    """Each vertex of a polygonal ``geom`` within ``tol`` of a wall edge moved onto the
    nearest edge (GEOS's snap only snaps to vertices; this snaps to segments, so an opening
    1 cm from a wall edge lands on it), then onto the edges' vertices within ``tol``."""
    A, B = _segments(edges)
    if not len(A):
        return geom
    ab = B - A
    L2 = np.maximum((ab * ab).sum(axis=1), 1e-18)

    def ring(coords):
        xy = np.asarray(coords)[:, :2].copy()
        t = np.clip(((xy[:, None, :] - A[None]) * ab[None]).sum(axis=2) / L2[None], 0.0, 1.0)
        proj = A[None] + t[..., None] * ab[None]
        d = np.linalg.norm(xy[:, None, :] - proj, axis=2)
        j = np.argmin(d, axis=1)
        dj = d[np.arange(len(xy)), j]
        move = (dj < tol) & (dj > 0)
        xy[move] = proj[np.arange(len(xy)), j][move]
        return xy

    out = []
    for p in _polygons(geom):
        q = shapely.make_valid(Polygon(ring(p.exterior.coords), [ring(h.coords) for h in p.interiors]))
        out.extend(_polygons(shapely.make_valid(shapely.snap(_areal(q), edges, tol))))
    return _areal(MultiPolygon(out)) if out else Polygon()


@dataclasses.dataclass(frozen=True)
class _Placed:
    key: tuple[int, int]  # (façade index, opening index within the façade)
    kind: str
    polygon: Any  # clipped polygon(s) in façade (u, v), off the grid
    area: float
    opening: Any


def _place_openings(pieces: list[_Piece], openings: list, opts: dict) -> tuple[list[_Placed], int]:
    """Clip, snap and de-overlap a façade's openings; return the kept ones and the dropped count.

    This works in floating point, off the grid: an opening vertex snapped onto a wall edge
    stays exactly on it, so the arrangement (on the grid) makes it a node of that edge
    instead of a free vertex a grid cell away from it (a sliver).
    """
    if not pieces:
        return [], len(openings)
    region = shapely.union_all([p.polygon for p in pieces], grid_size=GRID_M)
    edges = shapely.union_all([p.polygon.boundary for p in pieces], grid_size=GRID_M)
    snap, gap = opts["snap_m"], opts["snap_m"]
    order = sorted(range(len(openings)), key=lambda i: -float(openings[i][1].score))
    placed: list[_Placed] = []
    dropped = 0
    for i in order:
        fi, op = openings[i]
        poly = shapely.make_valid(Polygon(op.polygon_uv))
        own_area = poly.area
        if own_area <= 0:
            dropped += 1
            continue
        if op.kind == "door":
            u0, v0, u1, _ = poly.bounds
            strip = shapely.intersection(region, box(u0, -1e6, u1, 1e6))
            ground = strip.bounds[1] if not strip.is_empty else 0.0
            if v0 - ground < opts["door_ground_tol_m"]:
                poly = shapely.union(poly, box(u0, ground - 1.0, u1, v0 + 1e-9))
        clipped = _areal(shapely.intersection(poly, region))
        if not clipped.is_empty:
            # collinear leftovers (a door's old bottom corner) would be pulled onto the edge
            clipped = _areal(shapely.intersection(_snap_to_edges(clipped.simplify(0.0), edges, snap), region))
        # an earlier opening closer than snap_m (touching and overlapping included) keeps a
        # wall strip snap_m wide between it and this one: two openings sharing an edge
        # would read back as one, and a narrower strip would be a sliver
        taken = [q.polygon for q in placed if not clipped.is_empty and q.polygon.distance(clipped) < gap]
        if taken:
            keep_out = shapely.union_all([shapely.buffer(t, gap, join_style="mitre") for t in taken])
            clipped = _areal(shapely.difference(clipped, keep_out))
            # the cut can leave a hair of the opening between the keep-out and a wall edge,
            # or a spike where it grazes the opening's own edge; narrower than two grid
            # cells, either would fold on the output's 1 mm grid. An opening (erode, dilate;
            # mitred, so that straight edges and right angles stay) removes them, and a
            # corner of the cut that ends a hair off a wall edge goes onto it
            w = 2 * GRID_M
            clipped = _areal(shapely.buffer(shapely.buffer(clipped, -w, join_style="mitre"), w, join_style="mitre"))
            clipped = _areal(shapely.intersection(_snap_to_edges(clipped, edges, w), region))
        parts = [p for p in _polygons(clipped) if p.area > _DUST_M2]
        area = sum(p.area for p in parts)
        if area < opts["min_opening_area_m2"] or area < opts["min_kept_fraction"] * min(own_area, poly.area):
            dropped += 1
            continue
        placed.append(_Placed((fi, i), op.kind, shapely.union_all(parts), area, op))
    return placed, dropped


# --------------------------------------------------------------------------- the arrangement


@dataclasses.dataclass
class _Group:
    """Wall pieces written as one surface: one piece, or coplanar pieces merged under an opening."""

    pieces: list[_Piece]
    polygon: Polygon  # on the grid, in façade (u, v)
    normal: np.ndarray  # (3,) unit normal of the (merged) plane, oriented like the first piece
    centre: np.ndarray  # (3,) a point of the plane


def _plane(pieces: Sequence[_Piece]) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares plane of the pieces' vertices: normal (oriented like the first piece's
    Newell normal), centre and the largest distance of a vertex from it."""
    P = np.concatenate([x for p in pieces for x in p.xyz])
    centre = P.mean(axis=0)
    normal = np.linalg.svd(P - centre, full_matrices=False)[2][2]
    q = pieces[0].xyz[0] - pieces[0].xyz[0][0]
    if normal @ np.cross(q, np.roll(q, -1, axis=0)).sum(axis=0) < 0:
        normal = -normal
    return normal, centre, float(np.abs((P - centre) @ normal).max())


def _group(pieces: list[_Piece]) -> _Group | None:
    """The pieces as one surface, or None where they are not one wall."""
    first = pieces[0]
    if any(p.container != first.container or p.seg != first.seg or p.ccw != first.ccw
           or p.semantic_object != first.semantic_object for p in pieces[1:]):
        return None
    normal, centre, off = _plane(pieces)
    if off > MERGE_PLANE_TOL_M:
        return None
    poly = shapely.union_all([p.polygon for p in pieces], grid_size=GRID_M) if len(pieces) > 1 else first.polygon
    if poly.geom_type != "Polygon":
        return None
    return _Group(list(pieces), poly, normal, centre)


def _group_pieces(pieces: list[_Piece], placed: list[_Placed], near_m: float) -> list[_Group]:
    """One group per piece, merged where an opening covers or comes within ``near_m`` of
    several pieces of one wall (so that the strip of wall between two openings on either
    side of a seam stays one with its wall)."""
    groups: dict[int, _Group] = {}
    of_piece = list(range(len(pieces)))
    for i, p in enumerate(pieces):
        g = _group([p])
        if g is not None:
            groups[i] = g
    polys = np.array([p.polygon for p in pieces], dtype=object)
    for o in placed:
        under = [int(i) for i in np.flatnonzero(shapely.dwithin(polys, o.polygon, near_m))]
        for a, b in itertools.pairwise(under):
            ga, gb = of_piece[a], of_piece[b]
            if ga == gb or ga not in groups or gb not in groups:
                continue
            merged = _group(groups[ga].pieces + groups[gb].pieces)
            if merged is None:
                continue
            groups[ga] = merged
            del groups[gb]
            of_piece = [ga if k == gb else k for k in of_piece]
    return list(groups.values())


def _hand_over_strips(walls: list[Polygon], parts: list[tuple[_Placed, Polygon]], width: float, given: dict
                      ) -> tuple[list[Polygon], list[tuple[_Placed, Polygon]]]:
    """Where an opening's part touches no wall of its piece but strips narrower than
    ``width`` (cut off between two openings and the piece's edge), the strip goes to the
    opening cut back around it (the lower score; ``given`` adds up the area each opening
    gets), so that the part hangs on an opening of its plane. Alone, the strip is a surface
    a few centimetres wide whose plane the 1 mm output grid tilts by degrees, and the part
    it holds would hang on nothing in its plane."""
    if len(walls) < 2:
        return walls, parts
    # the radius of the largest circle inside (a negative buffer of exactly half the width
    # can drop a whole polygon in GEOS)
    thin = [bool(shapely.maximum_inscribed_circle(w, 0.25 * GRID_M).length < 0.5 * width) for w in walls]
    thin[int(np.argmax([w.area for w in walls]))] = False
    solid = [w for w, t in zip(walls, thin) if not t]
    parts = list(parts)
    kept = list(solid)
    for w in (w for w, t in zip(walls, thin) if t):
        touching = [i for i, (_, q) in enumerate(parts) if shapely.intersection(w.boundary, q.boundary).length > 0]
        stranded = [i for i in touching if not any(shapely.dwithin(parts[i][1], x, 1e-9) for x in solid)]
        if not stranded:
            kept.append(w)
            continue
        i = min(touching, key=lambda k: (parts[k][0].opening.score, -shapely.intersection(w.boundary, parts[k][1].boundary).length))
        merged = shapely.union(parts[i][1], w, grid_size=GRID_M)
        if merged.geom_type != "Polygon":
            kept.append(w)
            continue
        parts[i] = (parts[i][0], merged)
        given[parts[i][0].key] += w.area
    return kept, parts


def _cut(groups: list[_Group], placed: list[_Placed], strip_m: float) -> tuple[list[_Placed], dict[int, tuple[list, list]]]:
    """Walls and opening parts of every group that openings reach; an opening that would
    leave a group without wall is dropped (its parts would have no wall to hang on). An
    opening's area is its clipped polygon's (off the grid) plus the wall strips it got."""
    while True:
        out: dict[int, tuple[list, list]] = {}
        if not placed:
            return placed, out
        # off the grid: each opening vertex is rounded once, in the operation that cuts it,
        # so the wall's hole and the opening's part get the same nodes
        union = shapely.union_all([o.polygon for o in placed])
        killers: set[tuple[int, int]] = set()
        given: dict[tuple[int, int], float] = defaultdict(float)
        for k, g in enumerate(groups):
            if not g.polygon.intersects(union):
                continue
            parts = [(o, q) for o in placed if o.polygon.intersects(g.polygon)
                     for q in _polygons(shapely.intersection(o.polygon, g.polygon, grid_size=GRID_M))]
            if not parts:
                continue
            walls, parts = _hand_over_strips(_polygons(shapely.difference(g.polygon, union, grid_size=GRID_M)), parts,
                                             1.5 * strip_m, given)
            if not walls:
                killers.update(o.key for o, _ in parts)
            out[k] = (walls, parts)
        if not killers:
            return [dataclasses.replace(o, area=o.area + given[o.key]) if o.key in given else o for o in placed], out
        placed = [o for o in placed if o.key not in killers]


# --------------------------------------------------------------------------- vertices


class _Lifted:
    """A façade's arrangement lifted to 3D, before it meets the shared vertex list.

    A ring is a list of entries: ``e >= 0`` is the model's source vertex ``e``; ``e < 0``
    is new point ``-e - 1`` of :attr:`keys`, the point's cell on the output grid (what the
    file writes). :attr:`on_edges` names the new points that lie on a source edge:
    ``(point, a, b, t)`` with ``a``, ``b`` the model's ids of the edge's ends and ``t``
    measured from ``a``. Only integers and the ``t`` values: it travels as JSON from the
    worker that cut the façade (:func:`cut_facades`) to the writer, which only welds the
    points onto its vertex list (:func:`_resolve`).
    """

    def __init__(self):
        self.keys: list[list[int]] = []
        self.on_edges: list[tuple[int, int, int, float]] = []


class _Lifter:
    """(u, v) of a group's arrangement → ring entries of a :class:`_Lifted`.

    A grid point of a source vertex is that vertex (every source vertex on it, in ring
    order, where the grid merged some); a point on an outline edge of the group is
    interpolated between the edge's 3D ends and noted on that edge; any other point goes
    onto the group's plane. ``source`` gives the source vertices on the output grid (their
    welds) and their ids in the model.
    """

    def __init__(self, group: _Group, facade: Facade, source: Lod3Source, lifted: _Lifted):
        verts = source.grid
        self.verts = verts
        self.model_ids = source.vertex_ids
        self.lifted = lifted
        self.seg = facade.segments[group.pieces[0].seg]
        self.group = group
        self.source: dict[tuple[int, int], list[int]] = {}
        seen: dict[tuple[int, int], set[int]] = defaultdict(set)  # canonical ids per grid point
        edge_uses: dict[tuple[int, int], int] = defaultdict(int)
        edges = []
        for p in group.pieces:
            for ids, uv, xyz in zip(p.rings, p.uv, p.xyz):
                keys = _grid_points(uv)
                canon = verts.canonical(ids)
                for key, i, c in zip(map(tuple, keys.tolist()), ids.tolist(), canon.tolist()):
                    if c not in seen[key]:
                        seen[key].add(c)
                        self.source.setdefault(key, []).append(int(self.model_ids[i]))
                nxt = np.roll(np.arange(len(ids)), -1)
                for a, b in zip(range(len(ids)), nxt.tolist()):
                    if canon[a] == canon[b]:
                        continue
                    edge_uses[(min(canon[a], canon[b]), max(canon[a], canon[b]))] += 1
                    edges.append((keys[a] * GRID_M, keys[b] * GRID_M, xyz[a], xyz[b], int(canon[a]), int(canon[b])))
        outline = [e for e in edges if edge_uses[(min(e[4], e[5]), max(e[4], e[5]))] == 1]
        self.A = np.array([e[0] for e in outline]).reshape(-1, 2)
        self.B = np.array([e[1] for e in outline]).reshape(-1, 2)
        self.XA = np.array([e[2] for e in outline]).reshape(-1, 3)
        self.XB = np.array([e[3] for e in outline]).reshape(-1, 3)
        # the ends of each outline edge, as the model numbers them (the writer welds them)
        self.ends = [(int(self.model_ids[e[4]]), int(self.model_ids[e[5]])) for e in outline]

    def _lift(self, uv: np.ndarray) -> tuple[np.ndarray, list[tuple[int, float] | None]]:
        seg, g = self.seg, self.group
        X = seg.origin + (uv[:, :1] - seg.u_start) * seg.u_axis + uv[:, 1:2] * seg.v_axis
        X = X - (((X - g.centre) @ g.normal) / float(seg.normal @ g.normal))[:, None] * seg.normal
        where: list[tuple[int, float] | None] = [None] * len(uv)
        if len(self.A):
            ab = self.B - self.A
            L2 = np.maximum((ab * ab).sum(axis=1), 1e-18)
            t = np.clip(((uv[:, None, :] - self.A[None]) * ab[None]).sum(axis=2) / L2[None], 0.0, 1.0)
            d = np.linalg.norm(uv[:, None, :] - (self.A[None] + t[..., None] * ab[None]), axis=2)
            j = np.argmin(d, axis=1)
            for k in np.flatnonzero(d[np.arange(len(uv)), j] <= GRID_M):
                jk, tk = int(j[k]), float(t[k, j[k]])
                X[k] = self.XA[jk] + tk * (self.XB[jk] - self.XA[jk])
                where[k] = (jk, tk)
        return X, where

    def ring(self, coords: np.ndarray) -> list[int]:
        """The entries of one ring of the arrangement (not closed; repeats are dropped
        once the entries are vertex ids, :func:`_resolve`)."""
        keys = list(map(tuple, np.rint(coords / GRID_M).astype(np.int64).tolist()))
        slots: list[list[int]] = [self.source.get(k, []) for k in keys]
        fresh = [k for k, s in enumerate(slots) if not s]
        if fresh:
            X, where = self._lift(np.asarray([keys[k] for k in fresh], dtype=np.float64) * GRID_M)
            inside = np.array([w is None for w in where])
            if inside.any():
                X[inside] = _round_to_plane(X[inside], self.group.normal, self.verts)
            cells = self.verts.cells(X).tolist()
            table = self.lifted
            for k, cell, w in zip(fresh, cells, where):
                n = len(table.keys)
                table.keys.append(cell)
                slots[k] = [-n - 1]
                if w is not None:
                    a, b = self.ends[w[0]]
                    table.on_edges.append((n, a, b, w[1]))
        return [i for s in slots for i in s]


def _resolve(lifted: _Lifted, rings_of: list, verts: GridVertices) -> tuple[list, dict]:
    """The lifted façade on the shared vertex list: ``rings_of`` (surfaces, each a list of
    ring entries, :class:`_Lifted`) as vertex-id rings, and the new vertices on source
    edges ((a, b) canonical with a < b → {vertex id: t from a}).

    Consecutive repeats are dropped from each ring, rings of fewer than 3 vertices and
    surfaces left without rings are dropped (``None`` in their place).
    """
    ids = verts.index_keys(np.asarray(lifted.keys, np.int64).reshape(-1, 3))
    on_edges: dict[tuple[int, int], dict[int, float]] = defaultdict(dict)
    if lifted.on_edges:
        pts, ends = zip(*((ids[n], (a, b)) for n, a, b, _ in lifted.on_edges))
        canon = verts.canonical(np.asarray(pts, np.int64)).tolist()
        end_canon = verts.canonical(np.asarray(ends, np.int64).reshape(-1)).tolist()
        for k, (_, _, _, t) in enumerate(lifted.on_edges):
            a, b = end_canon[2 * k], end_canon[2 * k + 1]
            if canon[k] not in (a, b):
                on_edges[(min(a, b), max(a, b))][pts[k]] = t if a < b else 1.0 - t
    out = []
    for rings in rings_of:
        kept = []
        for entries in rings:
            r = [e if e >= 0 else ids[-e - 1] for e in entries]
            r = [v for k, v in enumerate(r) if v != r[k - 1]] if len(r) > 1 else r
            if len(r) >= 3:
                kept.append(r)
        out.append(kept or None)
    return out, on_edges


def _round_to_plane(X: np.ndarray, normal: np.ndarray, verts: GridVertices) -> np.ndarray:
    """Points of a plane moved to the output grid point beside them that is nearest the plane.

    Rounding to the nearest grid point moves a point up to 0.87 mm off its plane; a thin
    surface (a 2 cm strip of wall between openings) would tilt by degrees. Among the eight
    corners of a point's grid cell, those within 0.99 mm of it along the plane (so that
    points 2 mm apart stay apart) are candidates, and the one nearest the plane wins.
    """
    cell = verts.cell_m
    Y = (X - verts.origin) / cell
    corners = np.floor(Y)[:, None, :] + np.array(list(np.ndindex(2, 2, 2)), dtype=np.float64)[None]
    D = corners - Y[:, None, :]
    off = D @ normal
    along = np.linalg.norm(D - off[..., None] * normal, axis=2)
    cost = np.where(along <= 0.99, np.abs(off), np.inf)
    best = corners[np.arange(len(Y)), np.argmin(cost, axis=1)]
    return best * cell + verts.origin


def _oriented_rings(poly: Polygon, ccw: bool) -> list[np.ndarray]:
    p = orient(poly, 1.0 if ccw else -1.0)
    return [np.asarray(p.exterior.coords)[:-1]] + [np.asarray(r.coords)[:-1] for r in p.interiors]


def _surface_entries(lifter: _Lifter, poly: Polygon, ccw: bool) -> list[list[int]]:
    return [lifter.ring(c) for c in _oriented_rings(poly, ccw)]


class _EdgeVertices:
    """The new vertices on each source edge, in order, for inserting into the rings that
    still use the whole edge (or a part of it).

    Filled façade by façade (:meth:`add`, in the writer's order): a lookup sees the edges
    in the order they were first noted, so a ring gets what it would get from the edges
    of every façade at once, once the façades that share its vertices are added.
    """

    def __init__(self, verts: GridVertices):
        self.verts = verts
        self.ts: dict[tuple[int, int], dict[int, float]] = {}
        self.rank: dict[tuple[int, int], int] = {}  # the order edges were first noted in
        self.chains: dict[tuple[int, int], list[int]] = {}
        self.at: dict[tuple[int, int], dict[int, int]] = {}
        self.of_vertex: dict[int, set[tuple[int, int]]] = defaultdict(set)
        # by vertex id: on some chain (its ends included); a released chain's vertices stay
        # marked, which only costs a lookup that finds nothing
        self.on_chain = np.zeros(0, bool)
        self.edges_of: dict[int, list[tuple[int, int]]] = {}  # façade → the edges it added to
        self.adders: dict[tuple[int, int], int] = {}  # edge → façades added and not released
        self._ranks = 0

    def add(self, on_edges: dict[tuple[int, int], dict[int, float]], facade: int = -1) -> None:
        """Note one façade's new vertices on source edges ((a, b) → {vertex: t from a});
        ``facade`` names it for :meth:`release`."""
        for (a, b), ts in on_edges.items():
            have = self.ts.get((a, b))
            if have is None:
                have = self.ts[(a, b)] = {}
                self.rank[(a, b)] = self._ranks
                self._ranks += 1
            if facade >= 0:
                self.edges_of.setdefault(facade, []).append((a, b))
                self.adders[(a, b)] = self.adders.get((a, b), 0) + 1
            have.update(ts)
            chain = [a, *sorted(have, key=lambda v: have[v]), b]
            welds = self.verts.canonical(np.asarray(chain))
            if welds.max() >= len(self.on_chain):
                grown = np.zeros(max(2 * len(self.on_chain), int(welds.max()) + 1), bool)
                grown[:len(self.on_chain)] = self.on_chain
                self.on_chain = grown
            self.on_chain[welds] = True
            canon = welds.tolist()
            self.chains[(a, b)] = chain
            self.at[(a, b)] = {c: k for k, c in enumerate(canon)}
            for c in canon[1:-1]:
                self.of_vertex[c].add((a, b))

    def release(self, facade: int) -> None:
        """Forget the edges ``facade`` added to once no other façade still holding them
        did: no ring still to be written runs along them (the writer's plan), and a
        district's edges are never all in memory."""
        for key in self.edges_of.pop(facade, ()):
            self.adders[key] -= 1
            if self.adders[key]:
                continue
            del self.adders[key]
            chain = self.chains.pop(key)
            for c in self.verts.canonical(np.asarray(chain[1:-1], np.int64)).tolist():
                held = self.of_vertex.get(c)
                if held is not None:
                    held.discard(key)
                    if not held:
                        del self.of_vertex[c]
            del self.ts[key], self.rank[key], self.at[key]

    def between(self, x: int, y: int) -> list[int]:
        """The new vertices strictly between canonical vertices x and y on a source edge."""
        near = self.of_vertex.get(x) or self.of_vertex.get(y)
        keys = sorted(near, key=self.rank.__getitem__) if near else [(min(x, y), max(x, y))]
        for key in keys:
            at = self.at.get(key)
            if at is None or x not in at or y not in at:
                continue
            p, q = at[x], at[y]
            chain = self.chains[key]
            return chain[p + 1:q] if p < q else chain[q + 1:p][::-1]
        return []

    def insert_into(self, boundaries: list, depth: int) -> None:
        """Put the new vertices into every ring of ``boundaries`` that runs along their edges."""
        if not self.chains:
            return
        rings = [ring for _, surface, _ in iter_surfaces(boundaries, depth) for ring in surface if len(ring)]
        if not rings:
            return
        if len({id(r) for r in rings}) < len(rings):  # one list at two places: ring by ring, in order
            for ring in rings:
                self._insert_many([ring])
        else:
            self._insert_many(rings)

    def _insert_many(self, rings: list[list[int]]) -> None:
        """:meth:`insert_into` of distinct rings, looked up all at once (a geometry has
        dozens; one ``canonical`` call each cost more than the insertion itself)."""
        lengths = np.fromiter((len(r) for r in rings), dtype=np.int64, count=len(rings))
        ends_at = np.cumsum(lengths)
        flat = np.fromiter((v for r in rings for v in r), dtype=np.int64, count=int(ends_at[-1]))
        canon = self.verts.canonical(flat)
        # only an edge whose two ends lie on one chain can get vertices
        on = np.zeros(len(canon), bool)
        known = canon < len(self.on_chain)
        on[known] = self.on_chain[canon[known]]
        following = np.arange(1, len(canon) + 1)
        following[ends_at - 1] = ends_at - lengths  # a ring's last vertex is followed by its first
        pairs = np.flatnonzero(on & on[following])
        if not len(pairs):
            return
        which = np.searchsorted(ends_at, pairs, side="right")
        starts = (ends_at - lengths).tolist()
        c, at = canon.tolist(), pairs.tolist()
        hit, first = np.unique(which, return_index=True)  # ``which`` is sorted
        for r_index, lo, hi in zip(hit.tolist(), first.tolist(), [*first[1:].tolist(), len(at)]):
            ring, s0 = rings[r_index], starts[r_index]
            n = len(ring)
            out: list[int] = []
            start = 0
            for k in (a - s0 for a in at[lo:hi]):
                out.extend(ring[start:k + 1])
                out.extend(self.between(c[s0 + k], c[s0 + (k + 1) % n]))
                start = k + 1
            out.extend(ring[start:])
            ring[:] = out


# --------------------------------------------------------------------------- geometry


@dataclasses.dataclass(frozen=True)
class _Written:
    """A group's surfaces as vertex-id rings: its walls and its openings' parts."""

    facade: Facade
    group: _Group
    walls: list[list[list[int]]]
    parts: list[tuple[_Placed, list[list[int]]]]


def _lod3_geometry(source: dict, written: list[_Written], lod: str, opening_info: dict,
                   facade_attributes: dict | None = None) -> dict:
    """A copy of ``source`` with the written groups in place of their pieces; each written
    façade's WallSurface gets its entries of ``facade_attributes`` (façade id → dict)."""
    depth = SURFACE_DEPTH[source["type"]]
    g = {k: copy.deepcopy(v) for k, v in source.items() if k not in ("texture", "material")}
    g["lod"] = lod
    sem = g.get("semantics")
    if sem is None:
        sem = {"surfaces": [], "values": value_skeleton(g["boundaries"], depth)}
    sem.setdefault("surfaces", [])
    g["semantics"] = sem
    surfaces = sem["surfaces"]
    wall_sem: dict[tuple[str, int], int] = {}
    opening_sem: dict[tuple[tuple[int, int], int], int] = {}
    replaced: dict[tuple, dict[int, tuple[list, int]]] = defaultdict(dict)
    deleted: dict[tuple, set[int]] = defaultdict(set)
    appended: dict[tuple, list[tuple[list, int]]] = defaultdict(list)
    for w in written:
        pieces = sorted(w.group.pieces, key=lambda p: p.ref.path[-1])
        first = pieces[0]
        cont = tuple(first.ref.path[:-1])
        key = (w.facade.facade_id, -1 if first.semantic is None else first.semantic)
        if key not in wall_sem:
            base = copy.deepcopy(first.semantic_object) if first.semantic_object is not None else {"type": "WallSurface"}
            base.pop("parent", None)
            base.update((facade_attributes or {}).get(w.facade.facade_id, {}))
            base["children"] = []
            surfaces.append(base)
            wall_sem[key] = len(surfaces) - 1
        wsem = wall_sem[key]
        replaced[cont][first.ref.path[-1]] = (w.walls[0], wsem)
        deleted[cont].update(p.ref.path[-1] for p in pieces[1:])
        appended[cont].extend((rings, wsem) for rings in w.walls[1:])
        for placed, rings in w.parts:
            if (placed.key, wsem) not in opening_sem:
                so = {"type": "Window" if placed.kind == "window" else "Door", "parent": wsem}
                so.update(opening_info[placed.key])
                surfaces.append(so)
                opening_sem[(placed.key, wsem)] = len(surfaces) - 1
                surfaces[wsem]["children"].append(len(surfaces) - 1)
            appended[cont].append((rings, opening_sem[(placed.key, wsem)]))
    for cont in set(replaced) | set(deleted) | set(appended):
        container = surface_at(g["boundaries"], cont)
        vals = surface_at(sem["values"], cont)
        for s, (rings, sidx) in replaced[cont].items():
            container[s] = rings
            vals[s] = sidx
        for s in sorted(deleted[cont], reverse=True):
            del container[s]
            del vals[s]
        for rings, sidx in appended[cont]:
            container.append(rings)
            vals.append(sidx)
    for s_obj in surfaces:
        if "children" in s_obj and not s_obj["children"]:
            del s_obj["children"]
    return g


# --------------------------------------------------------------------------- attributes


def _stats(facades: Sequence[Facade], placed_by_facade: dict, dropped_by_facade: dict) -> dict:
    wall = sum(f.area_m2 for f in facades)
    win = {f.facade_id: sum(p.area for p in placed_by_facade.get(f.facade_id, []) if p.kind == "window") for f in facades}
    door = sum(p.area for f in facades for p in placed_by_facade.get(f.facade_id, []) if p.kind == "door")
    placed = [p for f in facades for p in placed_by_facade.get(f.facade_id, [])]
    pano = sorted({p.opening.panorama_id for p in placed if p.opening.panorama_id})
    dates = sorted({p.opening.captured_at for p in placed if p.opening.captured_at})
    return {
        "facadex_wwr": round(sum(win.values()) / wall, 4) if wall > 0 else None,
        "facadex_wwr_by_facade": {f.facade_id: round(win[f.facade_id] / f.area_m2, 4) if f.area_m2 > 0 else None for f in facades},
        "facadex_window_count": sum(1 for p in placed if p.kind == "window"),
        "facadex_door_count": sum(1 for p in placed if p.kind == "door"),
        "facadex_window_area_m2": round(sum(win.values()), 3),
        "facadex_door_area_m2": round(door, 3),
        "facadex_facade_area_m2": round(wall, 3),
        "facadex_facade_count": len(facades),
        "facadex_openings_dropped": sum(dropped_by_facade.get(f.facade_id, 0) for f in facades),
        "_panoramas": pano,
        "_dates": dates,
    }


# --------------------------------------------------------------------------- document


def _translate(model: CityModel) -> np.ndarray:
    """Near the local origin, on the millimetre grid of the source vertices."""
    o = np.asarray(model.origin, dtype=np.float64)
    if len(model.vertices) == 0:
        return np.round(o / SCALE) * SCALE
    v0 = model.vertices[0]
    return v0 - np.round((v0 - o) / SCALE) * SCALE


def _arrange(pieces: list[_Piece], ops: list, opts: dict) -> tuple[list[_Group], list[_Placed], dict, int]:
    """A façade's arrangement off the vertex list: its groups, the openings kept, the cut
    (group index → walls and opening parts, polygons in (u, v)) and the openings dropped."""
    placed, dropped = _place_openings(pieces, ops, opts)
    groups = _group_pieces(pieces, placed, opts["snap_m"])
    kept, cut = _cut(groups, placed, opts["snap_m"])
    return groups, kept, cut, dropped + len(placed) - len(kept)


def _lift_facade(source: Lod3Source, facade: Facade, groups: list[_Group], cut: dict) -> tuple[_Lifted, list]:
    """The cut groups lifted to 3D: the façade's :class:`_Lifted` and, per group cut,
    ``(group index, ring entries of each wall, [(opening, ring entries of its part)])``."""
    lifted = _Lifted()
    out = []
    for k, (walls, parts) in cut.items():
        g = groups[k]
        lifter = _Lifter(g, facade, source, lifted)
        ccw = g.pieces[0].ccw
        out.append((k, [_surface_entries(lifter, q, ccw) for q in walls],
                    [(o, _surface_entries(lifter, q, ccw)) for o, q in parts]))
    return lifted, out


def _written(facade: Facade, groups: list[_Group], lifted: _Lifted, lifted_groups: list, verts: GridVertices
             ) -> tuple[list[_Written], dict]:
    """The lifted groups on the shared vertex list (:func:`_resolve`), and the new vertices
    on source edges."""
    surfaces = [rings for _, walls, parts in lifted_groups for rings in [*walls, *(part for _, part in parts)]]
    resolved, on_edges = _resolve(lifted, surfaces, verts)
    rings = iter(resolved)
    written = []
    for k, walls, parts in lifted_groups:
        wall_rings = [r for r in [next(rings) for _ in walls] if r]
        part_rings = [(o, r) for o, r in [(o, next(rings)) for o, _ in parts] if r]
        written.append(_Written(facade, groups[k], wall_rings, part_rings))
    return written, on_edges


def _write_facade(source: Lod3Source, facade: Facade, ops: list, opts: dict, refs: list, verts: GridVertices,
                  precut: dict | None = None) -> tuple[list[_Piece], list[_Placed], list[_Written], dict, int]:
    """One façade's arrangement as vertex-id rings.

    ``refs``: the façade's surfaces to cut (:func:`_claim`). ``precut``: the façade's
    :func:`cut_facades` record, made elsewhere (a worker) from the same surfaces and
    openings, already lifted to 3D; used when it matches (same pieces, options, openings
    and output grid), otherwise the arrangement is made here. Returns its pieces, the
    openings kept, the groups written, the new vertices on source edges and the number
    of openings dropped.
    """
    got = _from_record(precut, source, facade, refs, ops, opts) if precut is not None else None
    if got is None:
        pieces = _pieces_of(source.model, facade, refs)
        groups, kept, cut, dropped = _arrange(pieces, ops, opts)
        lifted, lifted_groups = _lift_facade(source, facade, groups, cut)
    else:
        pieces, groups, kept, lifted, lifted_groups, dropped = got
    written, on_edges = _written(facade, groups, lifted, lifted_groups, verts)
    return pieces, kept, written, on_edges, dropped


# --------------------------------------------------------------------------- cut elsewhere

#: Version of the :func:`cut_facades` record (2: the rings lifted to the output grid).
CUT_RECORD_VERSION = 2


def _piece_refs(pieces: list[_Piece]) -> list:
    return [[p.ref.object_id, p.ref.geometry_index, list(p.ref.path)] for p in pieces]


def _openings_digest(ops: list) -> str:
    """What a record's arrangement was made from: kind, outline and score of each opening, in order."""
    data = [[o.kind, np.asarray(o.polygon_uv, np.float64).tolist(), float(o.score)] for _, o in ops]
    return hashlib.sha256(json.dumps(data).encode()).hexdigest()[:24]


def _to_record(pieces, groups, kept, lifted: _Lifted, lifted_groups, dropped, ops, opts, translate) -> dict:
    # an opening is named by its place in the façade's list (the second half of its key)
    return {
        "v": CUT_RECORD_VERSION, "opts": dict(opts), "translate": [float(t) for t in translate],
        "pieces": _piece_refs(pieces), "ccw": [p.ccw for p in pieces], "openings": _openings_digest(ops),
        "dropped": int(dropped),
        "kept": [[p.key[1], float(p.area)] for p in kept],
        "cut": [{"pieces": [pieces.index(q) for q in groups[k].pieces],
                 "normal": [float(x) for x in groups[k].normal], "centre": [float(x) for x in groups[k].centre],
                 "walls": walls, "parts": [[o.key[1], e] for o, e in parts]} for k, walls, parts in lifted_groups],
        "new": lifted.keys, "on_edges": [list(e) for e in lifted.on_edges],
    }


def _from_record(rec: dict, source: Lod3Source, facade: Facade, refs: list, ops: list, opts: dict):
    """``(pieces, groups, kept, lifted, lifted groups, dropped)`` of a :func:`cut_facades`
    record, or None where it does not belong to these surfaces, openings, options and
    output grid.

    The pieces are taken as the record names them (a subsequence of ``refs``: the
    surfaces that are polygons in the façade's frame), with only what the document needs
    of them (ref and semantics): nothing is cut or lifted here.
    """
    if (rec.get("v") != CUT_RECORD_VERSION or rec.get("opts") != opts
            or rec.get("translate") != [float(t) for t in source.translate]
            or rec.get("openings") != _openings_digest(ops)):
        return None
    try:
        at = {(r.object_id, r.geometry_index, tuple(r.path)): n for n, (_, r) in enumerate(refs)}
        where = [at[(oid, gi, tuple(path))] for oid, gi, path in rec["pieces"]]
        if any(b <= a for a, b in itertools.pairwise(where)):
            return None
        pieces = []  # without their geometry: the document needs only their refs and semantics
        for n, ccw in zip(where, rec["ccw"], strict=True):
            k, ref = refs[n]
            _, value, sem_object = _surface_of(source.model, facade, ref)
            pieces.append(_Piece(ref, k, [], [], [], None, bool(ccw), value, sem_object))
        if any(not 0 <= i < len(ops) for i, _ in rec["kept"]):
            return None
        fi = ops[0][0] if ops else 0
        kept = [_Placed((fi, i), ops[i][1].kind, None, float(area), ops[i][1]) for i, area in rec["kept"]]
        by_i = {p.key[1]: p for p in kept}
        lifted = _Lifted()
        lifted.keys = [[int(c) for c in k] for k in rec["new"]]
        if any(len(k) != 3 for k in lifted.keys):
            return None
        n_new, n_vertices = len(lifted.keys), len(source.model.vertices)
        lifted.on_edges = [(int(n), int(a), int(b), float(t)) for n, a, b, t in rec["on_edges"]]
        if any(not (0 <= n < n_new and 0 <= a < n_vertices and 0 <= b < n_vertices) for n, a, b, _ in lifted.on_edges):
            return None
        groups, lifted_groups = [], []
        for entry in rec["cut"]:
            groups.append(_Group([pieces[j] for j in entry["pieces"]], None, np.asarray(entry["normal"], np.float64),
                                 np.asarray(entry["centre"], np.float64)))
            lifted_groups.append((len(groups) - 1, entry["walls"], [(by_i[i], e) for i, e in entry["parts"]]))
        flat = [int(e) for _, walls, parts in lifted_groups
                for surface in [*walls, *(e for _, e in parts)] for ring in surface for e in ring]
        if flat and not (-n_new <= min(flat) and max(flat) < n_vertices):
            return None
    except (KeyError, IndexError, TypeError, ValueError):
        return None
    return pieces, groups, kept, lifted, lifted_groups, int(rec["dropped"])


@dataclasses.dataclass(frozen=True)
class Lod3Source:
    """What cutting some façades reads (:func:`lod3_source`, :func:`cut_facades`).

    Attributes
    ----------
    model : CityModel
        The whole model, or the part of it the façades' surfaces lie in.
    vertex_ids : (n,) int64
        The whole model's id of each vertex of ``model``.
    translate : (3,) float64
        The output's ``transform`` translate (of the whole model): the grid the cut is
        lifted onto.
    """

    model: CityModel
    vertex_ids: np.ndarray
    translate: np.ndarray

    @functools.cached_property
    def grid(self) -> GridVertices:
        """``model``'s vertices on the output grid (their welds)."""
        return GridVertices(self.model.vertices_local, cell_m=SCALE,
                            origin=self.translate - np.asarray(self.model.origin, np.float64))

    def __getstate__(self):  # the grid is rebuilt where it is needed, not shipped
        return {k: v for k, v in self.__dict__.items() if k != "grid"}

    def __setstate__(self, state):
        self.__dict__.update(state)


def lod3_source(model: CityModel, facades: Sequence[Facade] | None = None) -> Lod3Source:
    """The part of ``model`` that cutting ``facades`` reads (default: all of it): the
    geometries their surfaces lie in, on the vertices those use (renumbered), so that a
    worker cuts a building's façades (:func:`cut_facades`) without the whole model. Other
    geometries of the objects are left empty (their places kept), attributes dropped."""
    translate = _translate(model)
    if facades is None:
        return Lod3Source(model, np.arange(len(model.vertices), dtype=np.int64), translate)
    wanted: dict[str, set[int]] = defaultdict(set)
    for f in facades:
        for r in f.surfaces:
            wanted[r.object_id].add(r.geometry_index)
    boundaries, used = renumbered_boundaries(model, wanted)
    objects = {}
    for oid, gis in wanted.items():
        geoms = model.city_objects[oid].get("geometry", [])
        out: list[dict] = [{} for _ in geoms]
        for gi in gis:
            g = geoms[gi]
            out[gi] = {"type": g["type"], "boundaries": boundaries[(oid, gi)],
                       **({"semantics": g["semantics"]} if "semantics" in g else {})}
        objects[oid] = {"type": model.city_objects[oid].get("type"), "geometry": out}
    part = CityModel({"CityObjects": objects}, model.vertices[used], model.origin, model.crs, model.version)
    return Lod3Source(part, used, translate)


@dataclasses.dataclass(frozen=True)
class CutOptions:
    """How openings are cut out of the walls (see the module docstring); the defaults of
    :func:`build_lod3_document` and :func:`cut_facades`."""

    door_ground_tol_m: float = 0.05
    snap_m: float = 0.02
    min_opening_area_m2: float = 0.05
    min_kept_fraction: float = 0.2


def cut_facades(source: Lod3Source | CityModel, facades: Sequence[Facade], openings: Iterable, *,
                door_ground_tol_m: float = CutOptions.door_ground_tol_m, snap_m: float = CutOptions.snap_m,
                min_opening_area_m2: float = CutOptions.min_opening_area_m2,
                min_kept_fraction: float = CutOptions.min_kept_fraction) -> dict:
    """The LOD3 arrangement of each façade (one building's, in the order the writer takes
    them), lifted onto the output's vertex grid, as JSON records for
    :func:`build_lod3_document`'s ``precut``.

    The costly part of writing LOD3 — clipping, snapping and de-overlapping the openings,
    cutting them out of the walls (shapely) and lifting every new vertex to 3D — depends
    only on a façade's own surfaces and openings, so it can run where the building ran;
    the writer then only welds the cut rings onto the shared vertex list. A record holds
    the pieces it was made for, the options and the output grid; the writer uses it only
    where all match, so the document is the one it would have made itself. ``source``:
    :func:`lod3_source` of these façades (or the whole model). A façade whose openings
    GEOS cannot overlay gets no record.
    """
    source = source if isinstance(source, Lod3Source) else lod3_source(source)
    opts = dataclasses.asdict(CutOptions(door_ground_tol_m, snap_m, min_opening_area_m2, min_kept_fraction))
    grouped = defaultdict(list)
    for op in openings:
        grouped[op.facade_id].append(op)
    claimed: set = set()
    out = {}
    for f in facades:
        ops = [(0, o) for o in grouped.get(f.facade_id, [])]
        refs = _claim(f, claimed)
        try:
            pieces = _pieces_of(source.model, f, refs)
            groups, kept, cut, dropped = _arrange(pieces, ops, opts)
            lifted, lifted_groups = _lift_facade(source, f, groups, cut)
        except shapely.errors.GEOSException:
            continue
        out[f.facade_id] = _to_record(pieces, groups, kept, lifted, lifted_groups, dropped, ops, opts, source.translate)
    return out


def build_lod3_document(
    model: CityModel,
    facades: Sequence[Facade],
    openings: Iterable,
    *,
    lod: str = DEFAULT_LOD3,
    provenance: dict | None = None,
    facade_attributes: dict | None = None,
    door_ground_tol_m: float = CutOptions.door_ground_tol_m,
    snap_m: float = CutOptions.snap_m,
    min_opening_area_m2: float = CutOptions.min_opening_area_m2,
    min_kept_fraction: float = CutOptions.min_kept_fraction,
    precut: dict | None = None,
    precut_of: Callable[[str], Mapping] | None = None,
) -> dict:
    """The LOD3 CityJSON 2.0 document of a model with openings (pure: inputs are not changed).

    Parameters
    ----------
    model : CityModel
    facades : sequence of Facade
        The façades the openings refer to (usually all façades of the buildings written:
        every (object, geometry) they come from gets an LOD3 geometry, with or without
        openings). Their order numbers the new vertices.
    openings : iterable of Opening
        ``facade_id`` must name one of ``facades``.
    lod : str
        The ``lod`` of the added geometries, one of "3", "3.0" … "3.3" (default "3.0").
    provenance : dict, optional
        Extra entries for each object's ``facadex_provenance`` attribute (JSON values).
    facade_attributes : dict, optional
        Façade id → attributes (JSON values) for the semantic WallSurface(s) of that
        façade in the LOD3 geometry (the pipeline's ``facadex_agreement`` and
        ``facadex_confidence``).
    door_ground_tol_m, snap_m, min_opening_area_m2, min_kept_fraction : float
        See the module docstring.
    precut : dict, optional
        Façade id → its :func:`cut_facades` record (made where the building ran): the
        façade's openings are not cut again here. A record that does not match the
        façade's surfaces, openings or these options is ignored; the document is
        the same either way.
    precut_of : callable, optional
        Instead of ``precut``: building id → its façades' records, asked when the
        building's façades are cut (so that a writer never holds every building's records;
        the pipeline reads them back from its result store).

    Returns
    -------
    dict
        A CityJSON 2.0 document with integer vertices and a ``transform``. A façade whose
        openings GEOS cannot overlay keeps its walls without openings; its openings count
        as dropped and the attribute ``facadex_openings_not_cut`` (façade id → reason) of
        its objects says so.

    Raises
    ------
    InputError
        An opening whose façade is not given, a façade id given twice, or a bad ``lod``.
    CityModelError
        A façade whose source surfaces are not in the model.
    """
    asm = _Lod3Assembly(model, facades, openings, lod=lod, provenance=provenance, facade_attributes=facade_attributes,
                        opts=CutOptions(door_ground_tol_m, snap_m, min_opening_area_m2, min_kept_fraction),
                        precut=precut, precut_of=precut_of)
    doc = dict(asm.head)
    doc["CityObjects"] = dict(asm.objects())
    doc["vertices"] = asm.integer_vertices().tolist()
    return doc


def _check_document_inputs(lod: str, provenance, facade_attributes) -> None:
    if lod not in ("3", "3.0", "3.1", "3.2", "3.3"):
        raise InputError(f"lod must be one of 3, 3.0, 3.1, 3.2, 3.3; got {lod!r}")
    if provenance is not None:
        if not isinstance(provenance, dict):
            raise InputError(f"provenance must be a dict; got {type(provenance).__name__}")
        try:
            json.dumps(provenance)
        except (TypeError, ValueError) as exc:
            raise InputError(f"provenance must hold JSON values only: {exc}") from exc
    if facade_attributes is not None:
        try:
            json.dumps(facade_attributes)
        except (TypeError, ValueError) as exc:
            raise InputError(f"facade_attributes must hold JSON values only: {exc}") from exc


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n,) distances of points ``p`` from segments ``a``–``b`` (each (n, 3))."""
    ab = b - a
    t = np.clip(((p - a) * ab).sum(axis=1) / np.maximum((ab * ab).sum(axis=1), 1e-18), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


class _Lod3Assembly:
    """The document of :func:`build_lod3_document`, made façade by façade and given out
    object by object, so that a writer streams it to the file (:func:`write_lod3`).

    The façades are cut in their given order (which numbers the new vertices) and the
    objects come out in the model's order (:meth:`objects`): an object is made once every
    façade it depends on is cut — its building's, for its LOD3 geometries and attributes,
    and those of every building sharing a (welded) source vertex with its geometries or
    whose source edges touch theirs (a T-junction), whose new vertices on a shared source
    edge go into its rings too. With façades in the model's order (the pipeline's) only a
    few buildings are held at a time; in any other order the document is the same, only
    more of it is held. What the head holds (:attr:`head`: every top-level member in the
    document's order, ``CityObjects`` and ``vertices`` as None) and the vertices
    (:meth:`integer_vertices`, complete once every object is out) make up the rest.
    """

    def __init__(self, model: CityModel, facades: Sequence[Facade], openings: Iterable, *, lod: str,
                 provenance: dict | None, facade_attributes: dict | None, opts: CutOptions,
                 precut: dict | None = None, precut_of: Callable[[str], Mapping] | None = None):
        lod = str(lod)
        _check_document_inputs(lod, provenance, facade_attributes)
        self.model, self.lod = model, lod
        self.facades = list(facades)
        self.provenance, self.facade_attributes = provenance, facade_attributes
        self.opts = dataclasses.asdict(opts)
        self.precut, self.precut_of = precut or {}, precut_of
        by_id = {f.facade_id: i for i, f in enumerate(self.facades)}
        if len(by_id) < len(self.facades):
            twice = sorted(k for k, n in Counter(f.facade_id for f in self.facades).items() if n > 1)
            raise InputError(f"façade ids must be unique; given more than once: {', '.join(map(repr, twice[:5]))}"
                             " (pass each façade once)")
        self.grouped: dict[str, list] = defaultdict(list)
        for op in openings:
            if op.facade_id not in by_id:
                raise InputError(f"opening on façade {op.facade_id!r}, which is not among the façades given")
            self.grouped[op.facade_id].append(op)
        self.whole = lod3_source(model)
        self.verts = GridVertices(model.vertices_local, cell_m=SCALE,
                                  origin=self.whole.translate - np.asarray(model.origin, np.float64))
        # one grid: the cutting looks up the source vertices' welds and the points' cells in
        # the writer's grid, which appends only new cells after the source's vertices
        self.whole.__dict__["grid"] = self.verts
        self.edges = _EdgeVertices(self.verts)
        self._edges_free_after: dict[int, list[int]] = defaultdict(list)  # object position → façades
        self.claimed: set = set()
        self.cut_count = 0
        self.records: tuple[str | None, Mapping] = (None, {})
        # per façade index, until the objects that use it are out
        self.placed: dict[int, list[_Placed]] = {}
        self.dropped: dict[int, int] = {}
        self.not_cut: dict[int, str] = {}
        self.opening_info: dict = {}
        self.geometries: dict[str, dict[int, list[_Written]]] = {}  # object id → geometry index → groups
        self.head, self.generic = self._head()
        self.need, self.targets, self.users, self._users_of = self._plan()

    # ------------------------------------------------------------------ the plan

    def _head(self) -> tuple[dict, bool]:
        doc: dict[str, Any] = {k: None if k == "CityObjects" else copy.deepcopy(v)
                               for k, v in self.model.document.items() if k not in ("vertices", "transform")}
        doc["type"] = "CityJSON"
        doc["version"] = "2.0"
        generic = _upgrade_document(doc)
        doc["transform"] = {"scale": [SCALE, SCALE, SCALE], "translate": [float(t) for t in self.whole.translate]}
        doc["vertices"] = None
        meta = doc.setdefault("metadata", {})
        url = reference_system_url(self.model.crs)
        if url:
            meta["referenceSystem"] = url
        elif "referenceSystem" in meta and not str(meta["referenceSystem"]).startswith(("http://www.opengis.net", "https://www.opengis.net")):
            del meta["referenceSystem"]
        if not meta:
            del doc["metadata"]
        return doc, generic

    def _plan(self) -> tuple[dict[str, int], dict[str, list[int]], dict[int, int], dict[str, list[int]]]:
        """Per object, the last façade to cut before it is made and the façades its
        attributes add up; per façade, how many objects use it (its records go when the
        last is out), and per object, the façades it uses."""
        objects = self.model.city_objects
        canon = self.verts.canonical(np.arange(len(self.model.vertices), dtype=np.int64))
        last = np.full(len(canon), -1, np.int64)  # the last façade whose geometries use each weld
        need: dict[str, int] = {}
        by_object: dict[str, list[int]] = defaultdict(list)
        by_building: dict[str, list[int]] = defaultdict(list)
        geometries: dict[tuple[str, int], np.ndarray] = {}
        users: dict[int, set[str]] = defaultdict(set)
        for i, f in enumerate(self.facades):
            by_building[f.building_id].append(i)
            for oid in f.object_ids:
                by_object[oid].append(i)
            for r in f.surfaces:
                key = (r.object_id, r.geometry_index)
                if key not in geometries:
                    geometries[key] = self._vertex_ids(*key)
                last[canon[geometries[key]]] = i
                users[i].add(r.object_id)
                need[r.object_id] = i
        targets = {**by_object, **by_building}
        for oid, fis in targets.items():
            need[oid] = max(need.get(oid, -1), max(fis))
            for i in fis:
                users[i].add(oid)
        for (oid, _), ids in geometries.items():
            if len(ids):
                need[oid] = max(need.get(oid, -1), int(last[canon[ids]].max()))
        near, edges_until = self._near_edges(geometries)
        for oid, i in near.items():
            need[oid] = max(need.get(oid, -1), i)
        # a façade's new edge vertices are let go once the last object whose rings may
        # take them is out (-1, no such object: kept to the end, as they cost nothing)
        for i, k in enumerate(edges_until.tolist()):
            if k >= 0:
                self._edges_free_after[k].append(i)
        users_of: dict[str, list[int]] = defaultdict(list)
        for i, oids in users.items():
            for oid in oids:
                if oid in objects:
                    users_of[oid].append(i)
        count = {i: sum(1 for oid in oids if oid in objects) for i, oids in users.items()}
        return need, {k: v for k, v in targets.items() if k in objects}, count, dict(users_of)

    def _near_edges(self, geometries: dict[tuple[str, int], np.ndarray]) -> tuple[dict[str, int], np.ndarray]:
        """Per object, the last façade whose source edges touch an edge of one of its
        geometries that get LOD3 versions (``geometries``), welded or not; and per façade,
        the position (in the document's object order) of the last object with such a
        geometry touching its edges (-1: none), after which its new edge vertices go.

        A façade's new point on its edge that lands in the cell of another building's
        vertex (a T-junction) is that vertex, and the new vertices beside it on the edge go
        into the other building's rings (:class:`_EdgeVertices`). Two edges touch where an
        end of one lies within ``_NEAR_EDGE_M`` of the other (so do collinear overlapping
        ones), found among the pairs whose boxes meet.
        """
        V = np.asarray(self.model.vertices_local, np.float64)
        position = {oid: k for k, oid in enumerate(self.model.city_objects)}
        facade_rings: list[np.ndarray] = []  # vertex ids of the façades' source rings
        facade_of_ring: list[int] = []
        for i, f in enumerate(self.facades):
            for r in f.surfaces:
                try:
                    rings = surface_at(self.model.city_objects[r.object_id]["geometry"][r.geometry_index]["boundaries"], r.path)
                except (KeyError, IndexError, TypeError):  # reported when the façade is cut
                    continue
                for ring in rings:
                    facade_rings.append(np.asarray(ring, np.int64))
                    facade_of_ring.append(i)
        geometry_rings: list[np.ndarray] = []  # vertex ids of the rings of those geometries
        geometry_of_ring: list[int] = []
        oids = [key for key, ids in geometries.items() if len(ids)]
        for n, (oid, gi) in enumerate(oids):
            g = self.model.city_objects[oid]["geometry"][gi]
            for _, surface, _ in iter_surfaces(g["boundaries"], SURFACE_DEPTH[g["type"]]):
                for ring in surface:
                    geometry_rings.append(np.asarray(ring, np.int64))
                    geometry_of_ring.append(n)
        until = np.full(len(self.facades), -1, np.int64)
        if not facade_rings or not geometry_rings:
            return {}, until

        def edges(rings: list[np.ndarray], owners: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            """Every edge of ``rings``: start and end points, and the owner of its ring."""
            return (V[np.concatenate(rings)], V[np.concatenate([np.roll(r, -1) for r in rings])],
                    np.repeat(np.asarray(owners, np.int64), [len(r) for r in rings]))

        f_start, f_end, f_facade = edges(facade_rings, facade_of_ring)
        g_start, g_end, g_geometry = edges(geometry_rings, geometry_of_ring)
        g_position = np.asarray([position[oid] for oid, _ in oids], np.int64)
        half = _NEAR_EDGE_M / 2

        def boxes(a, b):
            lo, hi = np.minimum(a, b) - half, np.maximum(a, b) + half
            return shapely.box(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1]), lo[:, 2], hi[:, 2]

        g_box, g_lo, g_hi = boxes(g_start, g_end)
        f_box, f_lo, f_hi = boxes(f_start, f_end)
        tree = shapely.STRtree(g_box)
        last = np.full(len(oids), -1, np.int64)  # per geometry
        for first in range(0, len(f_box), _NEAR_CHUNK):  # the pairs of a district's edges, a part at a time
            e, k = tree.query(f_box[first:first + _NEAR_CHUNK], predicate="intersects")
            e = e + first
            keep = (f_lo[e] <= g_hi[k]) & (g_lo[k] <= f_hi[e])
            e, k = e[keep], k[keep]
            near = np.minimum.reduce([
                _point_segment_distance(g_start[k], f_start[e], f_end[e]),
                _point_segment_distance(g_end[k], f_start[e], f_end[e]),
                _point_segment_distance(f_start[e], g_start[k], g_end[k]),
                _point_segment_distance(f_end[e], g_start[k], g_end[k])])
            touch = near <= _NEAR_EDGE_M
            np.maximum.at(last, g_geometry[k[touch]], f_facade[e[touch]])
            np.maximum.at(until, f_facade[e[touch]], g_position[g_geometry[k[touch]]])
        out: dict[str, int] = {}
        for (oid, _), fi in zip(oids, last.tolist()):
            if fi >= 0:
                out[oid] = max(out.get(oid, -1), fi)
        return out, until

    def _vertex_ids(self, oid: str, gi: int) -> np.ndarray:
        try:
            g = self.model.city_objects[oid]["geometry"][gi]
            return flatten(g["boundaries"], INDEX_DEPTH[g["type"]]).indices.astype(np.int64)
        except (KeyError, IndexError, TypeError):  # reported when the façade is cut
            return np.zeros(0, np.int64)

    # ------------------------------------------------------------------ cutting

    def _records_of(self, building_id: str) -> Mapping:
        if self.precut_of is None:
            return self.precut
        if self.records[0] != building_id:
            self.records = (building_id, self.precut_of(building_id) or {})
        return self.records[1]

    def _cut_up_to(self, last: int) -> None:
        while self.cut_count <= last:
            self._cut(self.cut_count)
            self.cut_count += 1

    def _cut(self, fi: int) -> None:
        f = self.facades[fi]
        ops = [(fi, o) for o in self.grouped.pop(f.facade_id, [])]
        refs = _claim(f, self.claimed)
        try:
            pieces, placed, written, edges_here, dropped = _write_facade(
                self.whole, f, ops, self.opts, refs, self.verts, self._records_of(f.building_id).get(f.facade_id))
        except shapely.errors.GEOSException as exc:
            # the façade keeps its walls as they are; the caller reads why in the attributes
            pieces = _pieces_of(self.model, f, refs)
            placed, written, edges_here, dropped = [], [], {}, len(ops)
            self.not_cut[fi] = f"GEOS could not overlay its openings ({exc}); {len(ops)} openings not cut"
        self.placed[fi] = placed
        self.dropped[fi] = dropped
        for p in placed:
            info = {"facadex_opening_id": f"{f.facade_id}#{p.key[1]}", "facadex_score": round(float(p.opening.score), 4),
                    "facadex_glazing_fraction": round(p.opening.glazing, 3)}
            if p.opening.panorama_id:
                info["facadex_panorama_id"] = str(p.opening.panorama_id)
            self.opening_info[p.key] = info
        self.edges.add(edges_here, fi)
        for w in written:
            ref = w.group.pieces[0].ref
            self.geometries.setdefault(ref.object_id, {}).setdefault(ref.geometry_index, []).append(w)
        for piece in pieces:
            self.geometries.setdefault(piece.ref.object_id, {}).setdefault(piece.ref.geometry_index, [])
        if not self.users.get(fi):
            self._release(fi)

    def _release(self, fi: int) -> None:
        for p in self.placed.pop(fi, []):
            self.opening_info.pop(p.key, None)
        self.dropped.pop(fi, None)
        self.not_cut.pop(fi, None)

    # ------------------------------------------------------------------ objects

    def objects(self, *, shared: bool = False) -> Iterator[tuple[str, dict]]:
        """``(object id, object)`` of every object of the model, in its order.

        ``shared``: an object shares what it has unchanged (its other geometries'
        boundaries, its children …) with the model instead of holding a copy, for a
        writer that turns it into text at once (then the model is not changed either).
        """
        for position, (oid, source) in enumerate(self.model.city_objects.items()):
            self._cut_up_to(self.need.get(oid, -1))
            obj = _own_members(source) if shared else copy.deepcopy(source)
            _upgrade_object(obj, self.generic)
            for gi, written in self.geometries.pop(oid, {}).items():
                g = _lod3_geometry(source["geometry"][gi], written, self.lod, self.opening_info, self.facade_attributes)
                self.edges.insert_into(g["boundaries"], SURFACE_DEPTH[g["type"]])
                obj.setdefault("geometry", []).append(g)
            fis = self.targets.get(oid)
            if fis:
                obj.setdefault("attributes", {}).update(self._attributes(fis, shared))
            yield oid, obj
            self._done_with(oid)
            for fi in self._edges_free_after.pop(position, ()):
                self.edges.release(fi)

    def _done_with(self, oid: str) -> None:
        for fi in self._users_of.pop(oid, ()):
            self.users[fi] -= 1
            if self.users[fi] == 0:
                self._release(fi)

    def _attributes(self, fis: list[int], shared: bool = False) -> dict:
        fs = [self.facades[i] for i in fis]
        st = _stats(fs, {self.facades[i].facade_id: self.placed[i] for i in fis},
                    {self.facades[i].facade_id: self.dropped[i] for i in fis})
        prov = {
            "facadex_version": __version__,
            "lod3_lod": self.lod,
            "source_lod": sorted({f.lod for f in fs}),
            "panorama_ids": st.pop("_panoramas"),
            "captured_at": st.pop("_dates"),
        }
        if self.provenance:  # shared: the same values in every object, turned into text at once
            prov.update(self.provenance if shared else copy.deepcopy(self.provenance))
        st["facadex_provenance"] = prov
        failed = {self.facades[i].facade_id: self.not_cut[i] for i in fis if i in self.not_cut}
        if failed:
            st["facadex_openings_not_cut"] = failed
        return st

    def integer_vertices(self) -> np.ndarray:
        """(n, 3) int64 every vertex on the output grid (complete once :meth:`objects` is done)."""
        return self.verts.integer_coordinates()


def _own_members(obj: dict) -> dict:
    """A copy of an object holding its own geometry dicts and attributes (what the
    writer changes: a geometry's ``lod``, the list it appends to, the attributes it
    adds); everything below them is the source's."""
    out = dict(obj)
    if isinstance(obj.get("geometry"), list):
        out["geometry"] = [dict(g) if isinstance(g, dict) else g for g in obj["geometry"]]
    if isinstance(obj.get("attributes"), dict):
        out["attributes"] = dict(obj["attributes"])
    return out


def _upgrade_document(doc: dict) -> bool:
    """CityJSON 1.x → 2.0 of a document's own members, in place: the metadata contact
    address as an object, the old Generic Extension dropped. Returns whether its
    ``+GenericCityObject`` objects become 2.0 ``GenericCityObject`` (:func:`_upgrade_object`)."""
    contact = (doc.get("metadata") or {}).get("pointOfContact")
    if isinstance(contact, dict) and isinstance(contact.get("address"), str):
        contact["address"] = {"address": contact["address"]}
    ext = doc.get("extensions") or {}
    generic = ext.get("Generic")
    if isinstance(generic, dict) and "generic.ext.json" in str(generic.get("url", "")):
        del ext["Generic"]
        if not ext:
            del doc["extensions"]
        return True
    return False


def _upgrade_object(obj: dict, generic: bool) -> None:
    """CityJSON 1.x → 2.0 of one object, in place: ``lod`` values as strings, and
    ``+GenericCityObject`` as ``GenericCityObject`` where the document used the old
    Generic Extension (the changes cjio's ``upgrade`` makes)."""
    for g in obj.get("geometry", []) or []:
        if isinstance(g, dict) and "lod" in g:
            g["lod"] = normalise_lod(g["lod"])
    if generic and obj.get("type") == "+GenericCityObject":
        obj["type"] = "GenericCityObject"


# --------------------------------------------------------------------------- CityJSONSeq


def _feature_roots(model: CityModel) -> list[tuple[str, list[str]]]:
    """``(feature id, object ids)`` of each CityJSONFeature: the source's features, or one
    per top-level object and its descendants (breadth first) for a plain file."""
    objects = model.city_objects
    roots = [list(r) for r in model.feature_roots if r]
    if model.source_format != "cityjsonseq" or not roots:
        roots = []
        for oid, obj in objects.items():
            if obj.get("parents"):
                continue
            ids, todo = [], [oid]
            while todo:
                x = todo.pop(0)
                if x in objects and x not in ids:
                    ids.append(x)
                    todo.extend(objects[x].get("children", []) or [])
            roots.append(ids)
    out = []
    for ids in roots:
        tops = [i for i in ids if not objects.get(i, {}).get("parents")]
        out.append((tops[0] if tops else ids[0], ids))
    return out


def _feature_line(fid: str, ids: list[str], objects: Mapping[str, dict], vertices: np.ndarray) -> str:
    """One CityJSONFeature line: the objects ``ids`` on the vertices they use, renumbered."""
    flat = {(i, k): flatten(g["boundaries"], INDEX_DEPTH[g["type"]])
            for i in ids for k, g in enumerate(objects[i].get("geometry", []) or [])
            if g.get("type") in INDEX_DEPTH and g.get("boundaries")}
    used = [f.indices for f in flat.values()]  # a GeometryInstance: its anchor
    uniq = np.unique(np.concatenate(used)) if used else np.zeros(0, np.int64)
    feat_objects = {}
    for i in ids:
        o = dict(objects[i])
        if o.get("geometry"):
            o["geometry"] = [{**g, "boundaries": unflatten(flat[(i, k)], np.searchsorted(uniq, flat[(i, k)].indices))}
                             if (i, k) in flat else g for k, g in enumerate(o["geometry"])]
        feat_objects[i] = o
    feature = {"type": "CityJSONFeature", "id": fid, "CityObjects": feat_objects,
               "vertices": vertices[uniq.astype(np.int64)].tolist()}
    return json.dumps(feature, separators=_COMPACT)


def _header_line(head: dict) -> str:
    header = {k: v for k, v in head.items() if k not in ("CityObjects", "vertices")}
    header["CityObjects"] = {}
    header["vertices"] = []
    return json.dumps(header, separators=_COMPACT)


def to_cityjsonseq_lines(doc: dict, model: CityModel) -> list[str]:
    """Split a document from :func:`build_lod3_document` into CityJSONSeq lines."""
    vertices = np.asarray(doc["vertices"], np.int64).reshape(-1, 3)
    return [_header_line(doc)] + [_feature_line(fid, ids, doc["CityObjects"], vertices)
                                  for fid, ids in _feature_roots(model)]


def _write_cityjsonseq(fh, asm: _Lod3Assembly) -> None:
    """The header, then each feature as soon as the assembly has given out its objects."""
    fh.write(_header_line(asm.head))
    features = _feature_roots(asm.model)
    uses: dict[str, int] = defaultdict(int)  # features still to write that hold each object
    for _, ids in features:
        for i in ids:
            uses[i] += 1
    made: dict[str, dict] = {}
    objects = asm.objects(shared=True)
    vertices = asm.verts
    for fid, ids in features:
        for oid, obj in objects:
            if uses.get(oid):
                made[oid] = obj
            if all(i in made for i in ids):
                break
        fh.write("\n" + _feature_line(fid, ids, made, vertices.integer_coordinates()))
        for i in ids:
            uses[i] -= 1
            if not uses[i]:
                made.pop(i, None)
    for _ in objects:  # the rest, in no feature: made (their façades cut) and left out, as before
        pass
    fh.write("\n")


def _write_cityjson(fh, asm: _Lod3Assembly) -> None:
    """``json.dumps(document, separators=(",", ":"))``, written member by member and
    object by object."""
    fh.write("{")
    for n, (key, value) in enumerate(asm.head.items()):
        fh.write(("," if n else "") + json.dumps(key) + ":")
        if key == "CityObjects":
            fh.write("{")
            for k, (oid, obj) in enumerate(asm.objects(shared=True)):
                fh.write(("," if k else "") + json.dumps(oid) + ":" + json.dumps(obj, separators=_COMPACT))
            fh.write("}")
        elif key == "vertices":
            coords = asm.integer_vertices()
            fh.write("[")
            for start in range(0, len(coords), _VERTEX_CHUNK):
                chunk = json.dumps(coords[start:start + _VERTEX_CHUNK].tolist(), separators=_COMPACT)
                fh.write(("," if start else "") + chunk[1:-1])
            fh.write("]")
        else:
            fh.write(json.dumps(value, separators=_COMPACT))
    fh.write("}")


_COMPACT = (",", ":")
#: Vertices turned into text at a time (a district's list is never one string).
_VERTEX_CHUNK = 65536


def write_lod3(model: CityModel, facades: Sequence[Facade], openings: Iterable, path, **kw) -> Path:
    """Write the LOD3 model to ``path``, atomically, object by object.

    ``.city.json``/``.json``: one CityJSON 2.0 document. ``.city.jsonl``/``.jsonl``:
    CityJSONSeq, a header line then one ``CityJSONFeature`` per feature of the source
    (per top-level object when the source was a plain file). Keyword arguments go to
    :func:`build_lod3_document`; the file holds the bytes of that document's
    ``json.dumps`` (or :func:`to_cityjsonseq_lines`), but the document is never whole in
    memory: each object is written once the façades it depends on are cut
    (:class:`_Lod3Assembly`), so a district's writer holds a few buildings at a time.

    Raises
    ------
    OutputError
        Unknown suffix, or the file cannot be written.
    """
    path = Path(path)
    name = path.name.lower()
    if name.endswith(".jsonl"):
        write = _write_cityjsonseq
    elif name.endswith(".json"):
        write = _write_cityjson
    else:
        raise OutputError(f"cannot tell the format of {path}: use .city.json/.json (CityJSON) or .city.jsonl/.jsonl (CityJSONSeq)")
    opts = {k: kw.pop(k) for k in ("door_ground_tol_m", "snap_m", "min_opening_area_m2", "min_kept_fraction") if k in kw}
    asm = _Lod3Assembly(model, facades, openings, lod=kw.pop("lod", DEFAULT_LOD3), opts=CutOptions(**opts),
                        provenance=kw.pop("provenance", None), facade_attributes=kw.pop("facade_attributes", None),
                        precut=kw.pop("precut", None), precut_of=kw.pop("precut_of", None))
    if kw:
        raise TypeError(f"write_lod3() got unexpected keyword arguments: {', '.join(sorted(kw))}")
    with atomic_text_writer(path) as fh:
        write(fh, asm)
    return path
