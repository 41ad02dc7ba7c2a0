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
    the ground surface (and every other surface sharing a split edge) gets the new
    vertices inserted on that edge, so the shell stays watertight;
  - an opening over several wall pieces (coplanar pieces merged into one façade, or the
    segments of a chained/curved façade) is split at the pieces' shared edges and written
    on each piece it covers; where the part touches the piece's edge it is a notch; the
    split vertices are inserted on both neighbours' rings;
  - openings are clipped to the façade (shapely); an opening whose clipped remainder is
    smaller than ``min_opening_area_m2`` or than ``min_kept_fraction`` of its own area is
    dropped (counted in ``facadex_openings_dropped``); opening vertices within ``snap_m``
    (2 cm) of a wall-piece edge are snapped onto it (no slivers); an opening that overlaps,
    touches or comes within ``snap_m`` of an earlier one (by score) is cut back so that a
    wall strip ``snap_m`` wide separates them (openings never share an edge, so each reads
    back as one opening);
  - rings follow the source surface's orientation (CityJSON: outer rings counter-clockwise
    seen from outside, inner rings clockwise); an opening surface is oriented like its wall,
    so over a closed shell every edge is used twice in opposite directions;
  - each wall piece that carries openings gets its own copy of its semantic object with
    ``children`` → its openings; each opening's semantic object has ``parent`` → that wall.
    Textures and materials are not carried over to the LOD3 copy.

* attributes on the top-level Building and on every object that carries façades
  (``facadex_wwr``, ``facadex_wwr_by_facade``, counts, areas, ``facadex_provenance``).
"""

from __future__ import annotations

import copy
import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from facadex.citymodel.facade import Facade, SurfaceRef
from facadex.citymodel.model import CityModel
from facadex.errors import CityModelError, InputError, OutputError

__all__ = [
    "DEFAULT_LOD3",
    "build_lod3_document",
    "write_lod3",
    "reference_system_url",
]

DEFAULT_LOD3 = "3.0"
SCALE = 0.001
#: New vertices closer than this (m) to an existing one are that vertex.
WELD_M = 0.002
#: A vertex closer than this (m) to an edge is inserted into it (T-junction repair).
ON_EDGE_M = 0.0015
#: Precision grid (m) of the overlay operations in the façade plane (robust clipping).
GRID_M = 1e-4
_DEPTH = {"MultiSurface": 1, "CompositeSurface": 1, "Solid": 2, "MultiSolid": 3, "CompositeSolid": 3}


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


# --------------------------------------------------------------------------- façade work


@dataclass
class _Piece:
    """One source wall surface of a façade, in the façade's (u, v) frame."""

    ref: SurfaceRef
    seg: int
    rings: list  # vertex indices per ring (outer first)
    uv: list  # (n, 2) per ring
    xyz: list  # (n, 3) local per ring
    polygon: Any  # shapely Polygon in façade (u, v)
    ccw: bool  # outer ring counter-clockwise in (u, v)
    normal: np.ndarray  # of the surface's own plane (Newell of the outer ring)
    centre: np.ndarray
    walls: list = field(default_factory=list)  # shapely Polygons left of the wall
    parts: list = field(default_factory=list)  # (opening key, kind, shapely Polygon)


def _surface(geom: dict, path: tuple[int, ...]):
    node = geom["boundaries"]
    for i in path:
        node = node[i]
    return node


def _pieces_of(model: CityModel, facade: Facade, claimed: set) -> list[_Piece]:
    """The façade's source surfaces in its (u, v) frame. A surface already claimed by an
    earlier façade (or earlier in this one) is left out: each surface is cut once."""
    import shapely
    from shapely.geometry import Polygon

    out = []
    V = model.vertices_local
    for k, seg in enumerate(facade.segments):
        for ref in seg.surfaces:
            key = (ref.object_id, ref.geometry_index, tuple(ref.path))
            if key in claimed:
                continue
            claimed.add(key)
            obj = model.city_objects.get(ref.object_id)
            if obj is None:
                raise CityModelError(f"façade {facade.facade_id}: object {ref.object_id!r} is not in the model")
            try:
                geom = obj["geometry"][ref.geometry_index]
                rings = [np.asarray(r, dtype=np.int64) for r in _surface(geom, ref.path)]
            except (KeyError, IndexError, TypeError) as exc:
                raise CityModelError(f"façade {facade.facade_id}: surface {ref} is not in the model") from exc
            xyz = [V[r] for r in rings]
            uv = []
            for p in xyz:
                d = p - seg.origin
                uv.append(np.stack([d @ seg.u_axis + seg.u_start, d @ seg.v_axis], axis=1))
            poly = shapely.make_valid(shapely.set_precision(Polygon(uv[0], uv[1:]), GRID_M))
            if poly.geom_type != "Polygon" or poly.area <= 1e-6:
                continue
            x, y = uv[0][:, 0], uv[0][:, 1]
            ccw = float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) > 0
            q = xyz[0] - xyz[0][0]
            nvec = np.cross(q, np.roll(q, -1, axis=0)).sum(axis=0)
            nrm = np.linalg.norm(nvec)
            if not nrm > 0:
                continue
            out.append(_Piece(ref, k, rings, uv, xyz, poly, ccw, nvec / nrm, xyz[0].mean(axis=0)))
    return out


def _polygons(geom) -> list:
    if geom.is_empty:
        return []
    if geom.geom_type == "Polygon":
        return [geom]
    if hasattr(geom, "geoms"):
        return [p for g in geom.geoms for p in _polygons(g)]
    return []


def _areal(geom):
    """Only the polygonal parts of an overlay result (lines and points dropped)."""
    from shapely.geometry import MultiPolygon, Polygon

    polys = _polygons(geom)
    if not polys:
        return Polygon()
    return polys[0] if len(polys) == 1 else MultiPolygon(polys)


def _segments(lines) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points (K, 2) of every segment of a (multi)line geometry."""
    import shapely

    starts, ends = [], []
    for part in shapely.get_parts(lines):
        for ring in ([part] if part.geom_type in ("LineString", "LinearRing") else []):
            c = np.asarray(ring.coords)[:, :2]
            if len(c) >= 2:
                starts.append(c[:-1])
                ends.append(c[1:])
    if not starts:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(starts), np.concatenate(ends)


def _snap_vertices(geom, ref, tol: float):
    """Move each vertex of a polygonal ``geom`` lying within ``tol`` of a segment of the
    lines ``ref`` onto the nearest such segment (GEOS's snap only snaps to the reference's
    vertices; this snaps to its segments, so an opening 1 mm from a wall edge or from a
    neighbouring opening lands on it)."""
    import shapely
    from shapely.geometry import MultiPolygon, Polygon

    A, B = _segments(ref)
    if not len(A):
        return geom

    def ring(coords):
        xy = np.asarray(coords)[:, :2].copy()
        ab = B - A
        L2 = np.maximum((ab * ab).sum(axis=1), 1e-18)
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
        q = Polygon(ring(p.exterior.coords), [ring(h.coords) for h in p.interiors])
        out.extend(_polygons(shapely.make_valid(q)))
    if not out:
        return Polygon()
    return out[0] if len(out) == 1 else MultiPolygon(out)


@dataclass
class _Placed:
    key: tuple[int, int]
    kind: str
    polygon: Any  # clipped polygon(s) in façade (u, v)
    area: float
    opening: Any


def _place_openings(facade: Facade, pieces: list[_Piece], openings: list, opts: dict) -> tuple[list[_Placed], int]:
    """Clip, snap and de-overlap a façade's openings; return the kept ones and the dropped count."""
    import shapely
    from shapely.geometry import Polygon, box

    if not pieces:
        return [], len(openings)
    region = shapely.union_all([p.polygon for p in pieces], grid_size=GRID_M)
    edges = shapely.union_all([p.polygon.boundary for p in pieces], grid_size=GRID_M)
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
            strip = shapely.intersection(region, box(u0, -1e6, u1, 1e6), grid_size=GRID_M)
            ground = strip.bounds[1] if not strip.is_empty else 0.0
            if v0 - ground < opts["door_ground_tol_m"]:
                poly = shapely.union(poly, box(u0, ground - 1.0, u1, v0 + 1e-9), grid_size=GRID_M)
        clipped = _areal(shapely.intersection(poly, region, grid_size=GRID_M))
        if not clipped.is_empty:
            # collinear leftovers (a door's old bottom corner) would be pulled onto the edge
            snapped = _snap_vertices(clipped.simplify(0.0), edges, opts["snap_m"])
            snapped = _areal(shapely.make_valid(shapely.snap(snapped, edges, opts["snap_m"])))
            clipped = _areal(shapely.intersection(snapped, region, grid_size=GRID_M))
        # an earlier opening closer than snap_m (touching and overlapping included) keeps a
        # wall strip snap_m wide between it and this one: two openings sharing an edge
        # would read back as one (a reader merges the parts of an opening split over wall
        # pieces), and a narrower strip would be a sliver
        gap = opts["snap_m"]
        taken = [q.polygon for q in placed if not clipped.is_empty and q.polygon.distance(clipped) < gap]
        if taken:
            keep_out = shapely.union_all([shapely.buffer(t, gap, join_style="mitre") for t in taken], grid_size=GRID_M)
            clipped = _areal(shapely.difference(clipped, keep_out, grid_size=GRID_M))
            if not clipped.is_empty:
                # where the cut grazes an edge of the opening it leaves spikes narrower than
                # the weld distance (they would fold when welded): an opening (erode,
                # dilate; mitred, so straight edges and right angles stay) removes them
                clipped = _areal(shapely.buffer(shapely.buffer(clipped, -WELD_M, join_style="mitre"), WELD_M,
                                                join_style="mitre"))
            if not clipped.is_empty:
                # a corner of the cut a hair off a wall edge (the buffer of a slanted edge)
                # goes onto it; only within a few weld distances, so that the strip stays
                clipped = _areal(shapely.intersection(_snap_vertices(clipped, edges, 2 * WELD_M), region,
                                                      grid_size=GRID_M))
        parts = [p for p in _polygons(clipped) if p.area > 1e-4]
        area = sum(p.area for p in parts)
        if area < opts["min_opening_area_m2"] or area < opts["min_kept_fraction"] * min(own_area, poly.area):
            dropped += 1
            continue
        geom = shapely.union_all(parts, grid_size=GRID_M)
        placed.append(_Placed((fi, i), op.kind, geom, area, op))
    return placed, dropped


def _open_touching_holes(poly) -> list:
    """A hole that touches the outer ring (after the overlay grid) becomes a notch: the
    ring is cut open there, so no ring of the output touches another."""
    import shapely
    from shapely.geometry import Polygon

    holes = list(poly.interiors)
    touching = [h for h in holes if h.distance(poly.exterior) < WELD_M]
    if not touching:
        return [poly]
    keep = [h for h in holes if h not in touching]
    base = Polygon(poly.exterior, keep)
    # a hole closer than the weld distance is snapped onto the outer ring first (welding
    # would make them touch anyway), then cut out
    cut = shapely.union_all(
        [_areal(shapely.make_valid(shapely.snap(Polygon(h), poly.exterior, WELD_M))) for h in touching],
        grid_size=GRID_M,
    )
    return [q for q in _polygons(shapely.difference(base, cut, grid_size=GRID_M)) if q.area > 1e-9]


def _thin(poly) -> bool:
    """Narrower than the weld distance (area / perimeter is half the width of a strip)."""
    return poly.area < 0.5 * WELD_M * poly.length


def _absorb_slivers(rest: list, parts: list) -> tuple[list, list]:
    """Give each sliver (narrower than the weld distance, which would collapse when its
    vertices are welded) to the neighbour it shares most boundary with, wall or opening."""
    import shapely
    import shapely.errors

    def merge_into(sliver, targets) -> bool:
        best, best_len = None, 0.0
        for i, t in enumerate(targets):
            try:
                shared = shapely.intersection(sliver.boundary, t.boundary.buffer(WELD_M)).length
            except shapely.errors.GEOSException:
                continue
            if shared > best_len:
                best, best_len = i, shared
        if best is None:
            return False
        try:
            merged = _areal(shapely.union(targets[best], sliver, grid_size=GRID_M))
        except shapely.errors.GEOSException:
            return False
        if merged.geom_type != "Polygon":
            return False
        targets[best] = merged
        return True

    walls = [w for w in rest if not _thin(w)]
    for w in [w for w in rest if _thin(w)]:
        polys = [q for _, _, q in parts]
        if merge_into(w, polys):
            for item, q in zip(parts, polys):
                item[2] = q
        elif not merge_into(w, walls) and w.area > 1e-6:
            walls.append(w)
    kept = [item for item in parts if not _thin(item[2])]
    for item in [item for item in parts if _thin(item[2])]:
        polys = [q for _, _, q in kept]
        if merge_into(item[2], walls):
            continue
        if merge_into(item[2], polys):
            for it, q in zip(kept, polys):
                it[2] = q
        elif item[2].area > 1e-6:
            kept.append(item)
    return walls, [tuple(item) for item in kept]


def _cut_pieces(pieces: list[_Piece], placed: list[_Placed]) -> list[_Placed]:
    """Split the openings over the pieces; drop openings that would leave a wall empty."""
    import shapely

    while True:
        for p in pieces:
            p.walls, p.parts = [], []
        if not placed:
            return placed
        union = shapely.union_all([o.polygon for o in placed], grid_size=GRID_M)
        killers = set()
        for p in pieces:
            if not p.polygon.intersects(union):
                p.walls = [p.polygon]
                continue
            rest = [w for w in _polygons(shapely.difference(p.polygon, union, grid_size=GRID_M)) if w.area > 1e-9]
            parts = []
            for o in placed:
                if not o.polygon.intersects(p.polygon):
                    continue
                for q in _polygons(shapely.intersection(o.polygon, p.polygon, grid_size=GRID_M)):
                    if q.area > 1e-9:
                        parts.append([o.key, o.kind, q])
            rest, parts = _absorb_slivers([q for w in rest for q in _open_touching_holes(w)], parts)
            if parts and not rest:
                killers.update(k for k, _, _ in parts)
            p.walls, p.parts = rest, parts
        if not killers:
            return placed
        placed = [o for o in placed if o.key not in killers]


# --------------------------------------------------------------------------- vertices


class _Vertices:
    """Original vertices plus the new ones; a new vertex within ``WELD_M`` of an existing
    one (original or new) is that vertex."""

    def __init__(self, world: np.ndarray, origin: np.ndarray):
        from scipy.spatial import cKDTree

        self.origin = origin
        self.orig = world
        self.tree = cKDTree(world - origin) if len(world) else None
        self.new: list[tuple[float, float, float]] = []
        self.cells: dict[tuple[int, int, int], list[int]] = {}
        self._new_arr: np.ndarray | None = None

    def index_many(self, pts_local: np.ndarray) -> list[int]:
        """:meth:`index` of each point; the original vertices are searched in one query."""
        pts_local = np.asarray(pts_local, dtype=np.float64).reshape(-1, 3)
        if self.tree is not None and len(pts_local):
            d, i = self.tree.query(pts_local, distance_upper_bound=WELD_M)
        else:
            d = np.full(len(pts_local), np.inf)
            i = np.zeros(len(pts_local), np.int64)
        return [int(ii) if np.isfinite(dd) else self._index_new(p) for p, dd, ii in zip(pts_local, d, i)]

    def index(self, p_local: np.ndarray) -> int:
        return self.index_many(p_local)[0]

    _CELL = 8 * WELD_M

    def _index_new(self, p_local: np.ndarray) -> int:
        x, y, z = (float(t) for t in p_local)
        q = (x / self._CELL, y / self._CELL, z / self._CELL)
        c = tuple(int(np.floor(t)) for t in q)
        # the neighbour cells that the weld ball reaches (usually none)
        lim = WELD_M / self._CELL
        offs = []
        for t, ci in zip(q, c):
            f = t - ci
            offs.append((0,) + ((-1,) if f < lim else ()) + ((1,) if f > 1 - lim else ()))
        best, best_d2 = -1, WELD_M * WELD_M
        for dx in offs[0]:
            for dy in offs[1]:
                for dz in offs[2]:
                    for j in self.cells.get((c[0] + dx, c[1] + dy, c[2] + dz), ()):
                        px, py, pz = self.new[j]
                        d2 = (px - x) ** 2 + (py - y) ** 2 + (pz - z) ** 2
                        if d2 <= best_d2:
                            best, best_d2 = j, d2
        if best >= 0:
            return len(self.orig) + best
        self.new.append((x, y, z))
        self.cells.setdefault(c, []).append(len(self.new) - 1)
        return len(self.orig) + len(self.new) - 1

    @property
    def n_orig(self) -> int:
        return len(self.orig)

    def local(self, idx) -> np.ndarray:
        idx = np.asarray(idx, dtype=np.int64)
        n = len(self.orig)
        out = np.empty((len(idx), 3))
        old = idx < n
        out[old] = self.orig[idx[old]] - self.origin
        if (~old).any():
            if self._new_arr is None or len(self._new_arr) != len(self.new):
                self._new_arr = np.asarray(self.new, dtype=np.float64).reshape(-1, 3)
            out[~old] = self._new_arr[idx[~old] - n]
        return out

    def world_all(self) -> np.ndarray:
        if not self.new:
            return self.orig
        return np.vstack([self.orig, np.asarray(self.new) + self.origin])


def _lift(piece: _Piece, facade: Facade, uv: np.ndarray) -> np.ndarray:
    """(u, v) of this piece → local 3D: on a source edge by interpolating the edge's
    endpoints (so neighbours see the same point), else on the piece's own plane."""
    seg = facade.segments[piece.seg]
    X = seg.origin + (uv[:, :1] - seg.u_start) * seg.u_axis + uv[:, 1:2] * seg.v_axis
    denom = float(seg.normal @ piece.normal)
    if abs(denom) > 1e-6:
        X = X - (((X - piece.centre) @ piece.normal) / denom)[:, None] * seg.normal
    for ruv, rxyz in zip(piece.uv, piece.xyz):
        a, b = ruv, np.roll(ruv, -1, axis=0)
        A, B = rxyz, np.roll(rxyz, -1, axis=0)
        ab = b - a
        L2 = np.maximum((ab * ab).sum(axis=1), 1e-18)
        t = np.clip(((uv[:, None, :] - a[None]) * ab[None]).sum(axis=2) / L2[None], 0.0, 1.0)
        proj = a[None] + t[..., None] * ab[None]
        dist = np.linalg.norm(uv[:, None, :] - proj, axis=2)
        j = np.argmin(dist, axis=1)
        on = dist[np.arange(len(uv)), j] < 2 * GRID_M
        if on.any():
            tj = t[np.arange(len(uv)), j][on]
            X[on] = A[j[on]] + tj[:, None] * (B[j[on]] - A[j[on]])
    return X


def _ring_ids(piece, facade, ring_uv: np.ndarray, verts: _Vertices) -> list[int]:
    """Vertex ids of a ring in (u, v): the piece's own vertices where the point is one of
    them (within the overlay grid), new (welded) vertices elsewhere."""
    src_uv = np.concatenate(piece.uv)
    src_id = np.concatenate(piece.rings)
    d = np.linalg.norm(ring_uv[:, None, :] - src_uv[None], axis=2)
    j = np.argmin(d, axis=1)
    is_src = d[np.arange(len(ring_uv)), j] < 2 * GRID_M
    out = np.empty(len(ring_uv), np.int64)
    out[is_src] = src_id[j[is_src]]
    if (~is_src).any():
        out[~is_src] = verts.index_many(_lift(piece, facade, ring_uv[~is_src]))
    return _clean_ring(out.tolist())


def _clean_ring(ring: list[int]) -> list[int]:
    """Drop repeated vertices and the needles (``a b a``) that welding leaves behind.

    >>> _clean_ring([1, 2, 2, 3, 4, 3, 5, 1])
    [1, 2, 3, 5]
    """
    ids: list[int] = []
    for v in ring:
        if not ids or ids[-1] != v:
            ids.append(v)
    while len(ids) > 1 and ids[0] == ids[-1]:
        ids.pop()
    changed = True
    while changed and len(ids) >= 3:
        changed = False
        n = len(ids)
        for i in range(n):
            if ids[(i - 1) % n] == ids[(i + 1) % n]:
                # remove the tip and one copy of its base
                drop = {i, (i + 1) % n}
                ids = [v for k, v in enumerate(ids) if k not in drop]
                changed = True
                break
    return ids


def _split_pinched(rings: list[list[int]], verts: _Vertices) -> list[list[list[int]]]:
    """Surfaces (lists of rings) from rings that welding made touch themselves.

    Where an outer ring passes twice through one vertex it is cut there: a loop turning
    like the ring is a surface of its own, a loop turning the other way is a hole of it.
    An inner ring that touches itself becomes two holes.
    """
    if all(len(set(r)) == len(r) for r in rings):
        return [rings]

    def area_vec(ids):
        P = verts.local(ids)
        P = P - P[0]
        return 0.5 * np.cross(P, np.roll(P, -1, axis=0)).sum(axis=0)

    def cut(ids):
        seen = {}
        for k, v in enumerate(ids):
            if v in seen:
                i = seen[v]
                return ids[i:k], ids[:i] + ids[k:]
            seen[v] = k
        return None

    outer, holes = rings[0], list(rings[1:])
    ref = area_vec(outer)
    todo = [outer]
    outers = []
    while todo:
        r = todo.pop()
        c = cut(r)
        if c is None:
            if len(r) >= 3:
                outers.append(r)
            continue
        a, b = c
        for loop in (a, b):
            if len(loop) < 3:
                continue
            if area_vec(loop) @ ref < 0:
                holes.append(loop)
            else:
                todo.append(loop)
    flat_holes = []
    while holes:
        h = holes.pop()
        c = cut(h)
        if c is None:
            if len(h) >= 3:
                flat_holes.append(h)
        else:
            holes.extend(x for x in c if len(x) >= 3)
    if len(outers) == 1:
        return [[outers[0], *flat_holes]]
    # holes go to the outer ring whose plane polygon holds them
    from shapely.geometry import Polygon

    n = ref / max(np.linalg.norm(ref), 1e-12)
    e1 = np.cross(n, [0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)

    def flat(ids):
        P = verts.local(ids)
        return np.stack([P @ e1, P @ e2], axis=1)

    polys = [Polygon(flat(o)) for o in outers]
    surfaces = [[o] for o in outers]
    for h in flat_holes:
        c = Polygon(flat(h)).representative_point()
        k = next((i for i, p in enumerate(polys) if p.buffer(1e-6).contains(c)), 0)
        surfaces[k].append(h)
    return surfaces


def _oriented_rings(poly, ccw: bool):
    from shapely.geometry.polygon import orient

    p = orient(poly, 1.0 if ccw else -1.0)
    return [np.asarray(p.exterior.coords)[:-1]] + [np.asarray(r.coords)[:-1] for r in p.interiors]


# --------------------------------------------------------------------------- geometry


def _value_skeleton(boundaries, depth):
    if depth == 1:
        return [None] * len(boundaries)
    return [_value_skeleton(b, depth - 1) for b in boundaries]


def _container(root, path):
    node = root
    for i in path:
        node = node[i]
    return node


def _repair_t_junctions(boundaries, depth, verts: _Vertices, source_ids: np.ndarray) -> None:
    """Insert every vertex new to the geometry (not used by its source) that lies inside
    an edge into that edge (the ground under a door notch, neighbours of a split edge, a
    roof over a clipped window), and every other vertex that lies inside an edge the writer
    made, so that each edge is shared whole by its two surfaces."""
    from scipy.spatial import cKDTree

    rings = []

    def walk(node, d):
        if d == 0:
            rings.extend(node)
            return
        for child in node:
            walk(child, d - 1)

    walk(boundaries, depth)
    rings = [r for r in rings if len(r) >= 2]
    if not rings:
        return
    lens = np.array([len(r) for r in rings])
    ids = np.concatenate([np.asarray(r, np.int64) for r in rings])
    fresh = ~np.isin(ids, source_ids)  # vertices the source geometry did not use
    if not fresh.any():
        return
    cand = np.unique(ids)
    C = verts.local(cand)
    tree = cKDTree(C)
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
    nxt = np.arange(len(ids)) + 1
    nxt[starts + lens - 1] = starts
    A = verts.local(ids)
    B = A[nxt]
    mid = 0.5 * (A + B)
    L = np.linalg.norm(B - A, axis=1)
    near = tree.query_ball_point(mid, r=0.5 * L + ON_EDGE_M)
    counts = np.array([len(n) for n in near])
    if counts.sum() == 0:
        return
    e_idx = np.repeat(np.arange(len(ids)), counts)
    c_idx = np.concatenate([np.asarray(n, np.int64) for n in near if len(n)])
    ab = (B - A)[e_idx]
    t = ((C[c_idx] - A[e_idx]) * ab).sum(axis=1) / np.maximum((ab * ab).sum(axis=1), 1e-18)
    dist = np.linalg.norm(C[c_idx] - (A[e_idx] + t[:, None] * ab), axis=1)
    Le = L[e_idx]
    hit = (dist < ON_EDGE_M) & (t * Le > ON_EDGE_M) & ((1 - t) * Le > ON_EDGE_M)
    hit &= (cand[c_idx] != ids[e_idx]) & (cand[c_idx] != ids[nxt][e_idx])
    # new vertices go into any edge; original vertices only into edges the writer made
    cand_fresh = ~np.isin(cand, source_ids)
    new_edge = fresh | fresh[nxt]
    hit &= cand_fresh[c_idx] | new_edge[e_idx]
    if not hit.any():
        return
    ring_of = np.repeat(np.arange(len(rings)), lens)
    # a vertex goes into one edge per ring: the nearest (thin source slivers have two)
    nearest: dict[tuple[int, int], tuple[float, int, float]] = {}
    for e, c, tt, dd in zip(e_idx[hit], c_idx[hit], t[hit], dist[hit]):
        key = (int(ring_of[e]), int(c))
        if key not in nearest or dd < nearest[key][0]:
            nearest[key] = (float(dd), int(e), float(tt))
    inserts = defaultdict(list)
    for (_, c), (_, e, tt) in nearest.items():
        inserts[e].append((tt, int(cand[c])))
    for r in sorted({int(ring_of[e]) for e in inserts}):
        new_ring = []
        for k in range(lens[r]):
            e = starts[r] + k
            new_ring.append(int(ids[e]))
            for _, vid in sorted(inserts.get(int(e), [])):
                if vid != new_ring[-1]:
                    new_ring.append(vid)
        rings[r][:] = new_ring


def _lod3_geometry(source: dict, facade_pieces: list, lod: str, verts: _Vertices, opening_info: dict) -> dict:
    """A copy of ``source`` with the openings of the given pieces cut into their walls."""
    gtype = source["type"]
    depth = _DEPTH[gtype]
    g = {k: copy.deepcopy(v) for k, v in source.items() if k not in ("texture", "material")}
    g["lod"] = lod
    sem = g.get("semantics")
    if sem is None:
        sem = {"surfaces": [], "values": _value_skeleton(g["boundaries"], depth)}
    sem.setdefault("surfaces", [])
    g["semantics"] = sem
    surfaces = sem["surfaces"]
    values = sem["values"]
    wall_sem: dict[tuple[int, int], int] = {}
    appended = defaultdict(list)  # container path -> [(rings, sem)]
    for facade, piece in facade_pieces:
        if not piece.parts:
            continue
        path = piece.ref.path
        cont = path[:-1]
        s = path[-1]
        vals = _container(values, cont) if cont else values
        orig_sem = vals[s]
        key = (id(facade), piece.seg, -1 if orig_sem is None else int(orig_sem))
        if key not in wall_sem:
            base = copy.deepcopy(surfaces[orig_sem]) if orig_sem is not None else {"type": "WallSurface"}
            base.pop("parent", None)
            base["children"] = []
            surfaces.append(base)
            wall_sem[key] = len(surfaces) - 1
        wsem = wall_sem[key]
        new_walls = []
        for w in piece.walls:
            rings = [_ring_ids(piece, facade, r, verts) for r in _oriented_rings(w, piece.ccw)]
            if len(rings[0]) >= 3:
                new_walls.extend(_split_pinched([r for r in rings if len(r) >= 3], verts))
        container = _container(g["boundaries"], cont) if cont else g["boundaries"]
        container[s] = new_walls[0] if new_walls else container[s]
        vals[s] = wsem
        for extra in new_walls[1:]:
            appended[cont].append((extra, wsem))
        for okey, kind, q in piece.parts:
            rings = [_ring_ids(piece, facade, r, verts) for r in _oriented_rings(q, piece.ccw)]
            rings = [r for r in rings if len(r) >= 3]
            if len(rings) == 0 or len(rings[0]) < 3:
                continue
            for part in _split_pinched(rings, verts):
                so = {"type": "Window" if kind == "window" else "Door", "parent": wsem}
                so.update(opening_info.get(okey, {}))
                surfaces.append(so)
                osem = len(surfaces) - 1
                surfaces[wsem]["children"].append(osem)
                appended[cont].append((part, osem))
    for cont, items in appended.items():
        container = _container(g["boundaries"], cont) if cont else g["boundaries"]
        vals = _container(values, cont) if cont else values
        for rings, sidx in items:
            container.append(rings)
            vals.append(sidx)
    for s_obj in surfaces:
        if "children" in s_obj and not s_obj["children"]:
            del s_obj["children"]
    src_ids: list[int] = []
    _collect(source["boundaries"], src_ids)
    _repair_t_junctions(g["boundaries"], depth, verts, np.unique(np.asarray(src_ids, np.int64)))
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


def _upgrade_to_v2(doc: dict) -> None:
    """CityJSON 1.x → 2.0 in place: ``lod`` values as strings, the metadata contact
    address as an object, ``+GenericCityObject`` of the old Generic Extension as the 2.0
    ``GenericCityObject`` (the changes cjio's ``upgrade`` makes)."""
    from facadex.citymodel.lod import normalise_lod

    for obj in doc["CityObjects"].values():
        for g in obj.get("geometry", []) or []:
            if isinstance(g, dict) and "lod" in g:
                g["lod"] = normalise_lod(g["lod"])
    contact = (doc.get("metadata") or {}).get("pointOfContact")
    if isinstance(contact, dict) and isinstance(contact.get("address"), str):
        contact["address"] = {"address": contact["address"]}
    ext = doc.get("extensions") or {}
    generic = ext.get("Generic")
    if isinstance(generic, dict) and "generic.ext.json" in str(generic.get("url", "")):
        for obj in doc["CityObjects"].values():
            if obj.get("type") == "+GenericCityObject":
                obj["type"] = "GenericCityObject"
        del ext["Generic"]
        if not ext:
            del doc["extensions"]


def _translate(model: CityModel) -> np.ndarray:
    """Near the local origin, on the millimetre grid of the source vertices."""
    o = np.asarray(model.origin, dtype=np.float64)
    if len(model.vertices) == 0:
        return np.round(o / SCALE) * SCALE
    v0 = model.vertices[0]
    return v0 - np.round((v0 - o) / SCALE) * SCALE


def build_lod3_document(
    model: CityModel,
    facades: Sequence[Facade],
    openings: Iterable,
    *,
    lod: str = DEFAULT_LOD3,
    provenance: dict | None = None,
    door_ground_tol_m: float = 0.05,
    snap_m: float = 0.02,
    min_opening_area_m2: float = 0.05,
    min_kept_fraction: float = 0.2,
) -> dict:
    """The LOD3 CityJSON 2.0 document of a model with openings (pure: inputs are not changed).

    Parameters
    ----------
    model : CityModel
    facades : sequence of Facade
        The façades the openings refer to (usually all façades of the buildings written:
        every (object, geometry) they come from gets an LOD3 geometry, with or without
        openings).
    openings : iterable of Opening
        ``facade_id`` must name one of ``facades``.
    lod : str
        The ``lod`` of the added geometries, one of "3", "3.0" … "3.3" (default "3.0").
    provenance : dict, optional
        Extra entries for each object's ``facadex_provenance`` attribute (JSON values).
    door_ground_tol_m, snap_m, min_opening_area_m2, min_kept_fraction : float
        See the module docstring.

    Returns
    -------
    dict
        A CityJSON 2.0 document with integer vertices and a ``transform``.

    Raises
    ------
    InputError
        An opening whose façade is not given, or a bad ``lod``.
    CityModelError
        A façade whose source surfaces are not in the model.
    """
    import shapely.errors

    from facadex import __version__

    lod = str(lod)
    if lod not in ("3", "3.0", "3.1", "3.2", "3.3"):
        raise InputError(f"lod must be one of 3, 3.0, 3.1, 3.2, 3.3; got {lod!r}")
    if provenance is not None:
        if not isinstance(provenance, dict):
            raise InputError(f"provenance must be a dict; got {type(provenance).__name__}")
        try:
            json.dumps(provenance)
        except (TypeError, ValueError) as exc:
            raise InputError(f"provenance must hold JSON values only: {exc}") from exc
    opts = dict(door_ground_tol_m=door_ground_tol_m, snap_m=snap_m, min_opening_area_m2=min_opening_area_m2,
                min_kept_fraction=min_kept_fraction)
    by_id = {f.facade_id: f for f in facades}
    grouped = defaultdict(list)
    for op in openings:
        if op.facade_id not in by_id:
            raise InputError(f"opening on façade {op.facade_id!r}, which is not among the façades given")
        grouped[op.facade_id].append(op)

    verts = _Vertices(np.asarray(model.vertices, dtype=np.float64), np.asarray(model.origin, dtype=np.float64))
    placed_by_facade: dict[str, list[_Placed]] = {}
    dropped_by_facade: dict[str, int] = {}
    geom_pieces = defaultdict(list)  # (object_id, geometry_index) -> [(facade, piece)]
    claimed: set = set()
    opening_info: dict = {}
    for fi, f in enumerate(facades):
        pieces = _pieces_of(model, f, claimed)
        ops = [(fi, o) for o in grouped.get(f.facade_id, [])]
        try:
            placed, dropped = _place_openings(f, pieces, ops, opts)
            before = len(placed)
            placed = _cut_pieces(pieces, placed)
        except shapely.errors.GEOSException:
            # a façade whose polygons GEOS cannot overlay keeps its wall, without openings
            placed, dropped, before = [], len(ops), 0
            for p in pieces:
                p.walls, p.parts = [p.polygon], []
        placed_by_facade[f.facade_id] = placed
        for p in placed:
            info = {"facadex_opening_id": f"{f.facade_id}#{p.key[1]}", "facadex_score": round(float(p.opening.score), 4),
                    "facadex_glazing_fraction": round(p.opening.glazing, 3)}
            if p.opening.panorama_id:
                info["facadex_panorama_id"] = str(p.opening.panorama_id)
            opening_info[p.key] = info
        dropped_by_facade[f.facade_id] = dropped + before - len(placed)
        for p in pieces:
            geom_pieces[(p.ref.object_id, p.ref.geometry_index)].append((f, p))

    doc = {k: copy.deepcopy(v) for k, v in model.document.items() if k not in ("vertices", "transform")}
    doc["type"] = "CityJSON"
    doc["version"] = "2.0"
    objects = doc["CityObjects"]
    _upgrade_to_v2(doc)
    # the LOD3 geometries
    for (oid, gi), items in geom_pieces.items():
        source = model.city_objects[oid]["geometry"][gi]
        g = _lod3_geometry(source, items, lod, verts, opening_info)
        objects[oid].setdefault("geometry", []).append(g)

    # attributes on the Building and on every object carrying façades
    by_building = defaultdict(list)
    by_object = defaultdict(list)
    for f in facades:
        by_building[f.building_id].append(f)
        for oid in f.object_ids:
            by_object[oid].append(f)
    targets = dict(by_object)
    for bid, fs in by_building.items():
        targets[bid] = fs
    for oid, fs in targets.items():
        if oid not in objects:
            continue
        st = _stats(fs, placed_by_facade, dropped_by_facade)
        prov = {
            "facadex_version": __version__,
            "lod3_lod": lod,
            "source_lod": sorted({f.lod for f in fs}),
            "panorama_ids": st.pop("_panoramas"),
            "captured_at": st.pop("_dates"),
        }
        if provenance:
            prov.update(copy.deepcopy(provenance))
        st["facadex_provenance"] = prov
        objects[oid].setdefault("attributes", {}).update(st)

    # vertices, transform, reference system
    translate = _translate(model)
    world = verts.world_all()
    q = np.rint((world - translate) / SCALE).astype(np.int64)
    doc["transform"] = {"scale": [SCALE, SCALE, SCALE], "translate": [float(t) for t in translate]}
    doc["vertices"] = q.tolist()
    meta = doc.setdefault("metadata", {})
    url = reference_system_url(model.crs)
    if url:
        meta["referenceSystem"] = url
    elif "referenceSystem" in meta and not str(meta["referenceSystem"]).startswith(("http://www.opengis.net", "https://www.opengis.net")):
        del meta["referenceSystem"]
    if not meta:
        del doc["metadata"]
    return doc


# --------------------------------------------------------------------------- CityJSONSeq


def _remap(node, table):
    if isinstance(node, list):
        return [_remap(n, table) for n in node]
    if isinstance(node, int) and not isinstance(node, bool):
        return int(table[node])
    return node


def _collect(node, out: list) -> None:
    if isinstance(node, list):
        for n in node:
            _collect(n, out)
    elif isinstance(node, int) and not isinstance(node, bool):
        out.append(node)


def _features(doc: dict, model: CityModel) -> list[tuple[str, list[str]]]:
    objects = doc["CityObjects"]
    roots = [list(r) for r in model.feature_roots if r]
    if model.source_format != "cityjsonseq" or not roots:
        # one feature per top-level object and its descendants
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


def to_cityjsonseq_lines(doc: dict, model: CityModel) -> list[str]:
    """Split a document from :func:`build_lod3_document` into CityJSONSeq lines."""
    header = {k: v for k, v in doc.items() if k not in ("CityObjects", "vertices")}
    header["CityObjects"] = {}
    header["vertices"] = []
    lines = [json.dumps(header, separators=(",", ":"))]
    verts = doc["vertices"]
    objects = doc["CityObjects"]
    for fid, ids in _features(doc, model):
        used: list[int] = []
        for i in ids:
            for g in objects[i].get("geometry", []) or []:
                _collect(g.get("boundaries", []), used)  # a GeometryInstance: its anchor
        uniq = sorted(set(used))
        table = {v: k for k, v in enumerate(uniq)}
        feat_objects = {}
        for i in ids:
            o = dict(objects[i])
            if o.get("geometry"):
                o["geometry"] = [{**g, "boundaries": _remap(g["boundaries"], table)} for g in o["geometry"]]
            feat_objects[i] = o
        feature = {"type": "CityJSONFeature", "id": fid, "CityObjects": feat_objects, "vertices": [verts[v] for v in uniq]}
        lines.append(json.dumps(feature, separators=(",", ":")))
    return lines


def write_lod3(model: CityModel, facades: Sequence[Facade], openings: Iterable, path, **kw) -> Path:
    """Write the LOD3 model to ``path``, atomically.

    ``.city.json``/``.json``: one CityJSON 2.0 document. ``.city.jsonl``/``.jsonl``:
    CityJSONSeq, a header line then one ``CityJSONFeature`` per feature of the source
    (per top-level object when the source was a plain file). Keyword arguments go to
    :func:`build_lod3_document`.

    Raises
    ------
    OutputError
        Unknown suffix, or the file cannot be written.
    """
    from facadex.fileio import atomic_write_text

    path = Path(path)
    name = path.name.lower()
    doc = build_lod3_document(model, facades, openings, **kw)
    if name.endswith(".jsonl"):
        text = "\n".join(to_cityjsonseq_lines(doc, model)) + "\n"
    elif name.endswith(".json"):
        text = json.dumps(doc, separators=(",", ":"))
    else:
        raise OutputError(f"cannot tell the format of {path}: use .city.json/.json (CityJSON) or .city.jsonl/.jsonl (CityJSONSeq)")
    return atomic_write_text(path, text)
