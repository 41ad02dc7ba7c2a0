"""Façades from the walls of a city model.

:func:`extract_facades` turns the wall surfaces of each building (at the chosen LOD) into
:class:`~facadex.citymodel.facade.Facade` records. The steps, per building:

1. **Surfaces.** Every surface of the building's geometries (its own and its
   BuildingParts', see :func:`~facadex.citymodel.lod.building_geometries`): outer ring,
   inner rings, Newell area vector (:func:`~facadex.geometry.plane.ring_area_vectors`).
2. **Walls.** Surfaces whose semantic type is ``WallSurface``; where a surface has no
   semantics (the geometry has none, or its value is null), surfaces that are vertical
   (``|n_z| < VERTICAL_NZ`` ≈ sin 10°). Semantic walls tilted by more than about 44°
   (``|n_z| >= MAX_WALL_NZ``) are dropped: their wall frame would be meaningless.
3. **Outward normals** (see :func:`outward_signs`). Per shell (a Solid's shell, or a whole
   MultiSurface/CompositeSurface geometry): a shell that is *closed and consistently
   oriented* (every edge used by exactly two of its surfaces, once in each direction) is
   trusted: its signed volume says whether the rings follow CityJSON's convention
   (counter-clockwise seen from outside, volume > 0) or are all reversed (volume < 0,
   every normal flipped). A shell that is not closed (MultiSurface models such as the
   Amsterdam conversion, clipped or broken solids) is checked surface by surface, first
   by ray parity: three slightly different rays leave the surface along +n and along −n
   and count how often they cross the building's other surfaces (triangulated); an odd
   count on one side only means that side is the inside. Where parity cannot decide
   (open shells, walls-only models), the footprint test: the xy union of the building's
   GroundSurfaces (else of its non-vertical surfaces) must contain the point 0.2 m behind
   the wall's centre and not the point 0.2 m in front of it. Where neither decides, the
   ring orientation of the file is kept.
4. **Coplanar merging.** Walls whose normals agree within ``coplanar_tol_deg`` and whose
   centres lie within ``plane_tol_m`` of each other's plane, and that share an edge (or
   have an edge running along the other's edge for at least ``MIN_SHARED_M``, within
   ``2 · plane_tol_m``: T-junctions) form one planar façade — 3DBAG cuts walls at every
   roof edge. A group whose vertices end up
   farther than ``2 · plane_tol_m`` from its fitted plane (slowly turning pieces) is not
   merged; its pieces go on to chaining.
   **Stacked pieces.** Wall pieces that share a *non-vertical* edge (one above the
   other, or cut along a slanted line, so that they cannot be chained along ``u``) merge
   when their normals differ by at most ``stack_tol_deg`` and all their vertices lie
   within ``stack_plane_tol_m`` of the union's least-squares plane.
5. **Chaining.** Planar façades (near-vertical ones) that share a vertical edge (its two
   ends at the same xy within ``plane_tol_m``; the edge within ``2 · plane_tol_m`` of the
   right end of one and the left end of the other) and whose normals differ by at most
   ``chain_tol_deg`` are joined left to right (seen from outside) into one façade with
   an *unrolled* frame: one :class:`~facadex.citymodel.facade.FacadeSegment` per planar
   piece, ``u`` the distance along the footprint polyline, ``v`` the height above the
   chain's lowest point. A closed ring (a round tower) is cut at the piece whose normal
   has the smallest azimuth (clockwise from grid north).
   **Interior walls** (the wall between two touching BuildingParts, drawn once by each,
   with opposite normals) are dropped when at least 90 % of a piece is covered.
6. **Outline.** ``polygon_uv`` is the union of the pieces' polygons in the façade's
   (u, v) frame, exterior only, counter-clockwise, collinear vertices removed. Façades
   smaller than ``min_area_m2`` are dropped.

Façades are numbered per building in the order of their first source surface in the file
(geometry order, then boundary path): ``facade_id = f"{building_id}/{index}"``, stable for
a given model, LOD and options.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from facadex.citymodel.boundaries import SURFACE_DEPTH, weld_ids
from facadex.citymodel.facade import Facade, FacadeSegment, SurfaceRef
from facadex.citymodel.lod import building_geometries, normalise_lod
from facadex.citymodel.lod import building_ids as _all_building_ids
from facadex.citymodel.model import DEFAULT_LOD_PREFERENCE, CityModel
from facadex.citymodel.triangulate import triangulate_surfaces
from facadex.errors import CityModelError, GeometryError, InputError, UnsupportedGeometryError
from facadex.geometry.plane import ring_area_vectors, wall_frame

__all__ = [
    "VERTICAL_NZ",
    "MAX_WALL_NZ",
    "MIN_SHARED_M",
    "WELD_TOL_M",
    "BuildingSurfaces",
    "collect_surfaces",
    "outward_signs",
    "SurfaceGeometry",
    "surface_geometry",
    "extract_facades",
]

#: |n_z| below which a surface without semantics counts as a wall (sin 10°).
VERTICAL_NZ = 0.17
#: Semantic walls at or above this |n_z| are dropped (no usable wall frame).
MAX_WALL_NZ = 0.7
#: Coplanar pieces touching along at least this length (m) merge even without a shared edge.
MIN_SHARED_M = 0.2
#: Vertices closer than this (m) are the same vertex for edge sharing and closedness.
WELD_TOL_M = 1e-3
#: Distance (m) in front of / behind a wall used by the footprint orientation test.
PROBE_M = 0.2


# --------------------------------------------------------------------------- surfaces
@dataclass
class BuildingSurfaces:
    """Every surface of one building's chosen geometries, rings stored back to back.

    Attributes
    ----------
    refs : list of SurfaceRef
        One per surface, in file order.
    semantic : list of (str or None)
        Semantic type of each surface (None: no semantics).
    shell : (S,) int
        Shell id: a Solid's shell, or one id for a whole MultiSurface/CompositeSurface.
    shell_is_solid : (n_shells,) bool
        Whether the shell comes from a Solid/MultiSolid/CompositeSolid.
    vertex_index : (P,) int
        Global vertex indices of all rings, ring after ring.
    ring_starts : (R,) int
    ring_surface : (R,) int
    ring_is_outer : (R,) bool
    lod : str
    """

    refs: list[SurfaceRef] = field(default_factory=list)
    semantic: list[str | None] = field(default_factory=list)
    shell: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    shell_is_solid: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    vertex_index: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    ring_starts: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    ring_surface: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    ring_is_outer: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    lod: str = ""
    rings: list[list[tuple[bool, int, int]]] = field(default_factory=list)
    """Per surface: (is_outer, start, end) of each ring in ``vertex_index``, outer first."""

    @property
    def n_surfaces(self) -> int:
        return len(self.refs)


def _semantic_lookup(geom: dict, depth: int):
    sem = geom.get("semantics") or {}
    surfaces = sem.get("surfaces") or []
    values = sem.get("values")

    def lookup(path: tuple[int, ...]) -> str | None:
        node = values
        for p in path:
            if not isinstance(node, list) or p >= len(node):
                return None
            node = node[p]
        if isinstance(node, int) and 0 <= node < len(surfaces):
            return surfaces[node].get("type")
        return None

    return lookup


def collect_surfaces(model: CityModel, geometries: Iterable[tuple[str, int]]) -> BuildingSurfaces:
    """Gather the surfaces of some geometries (per-surface Python, rings as arrays).

    Surfaces whose outer ring has fewer than 3 vertices are skipped.
    """
    out = BuildingSurfaces()
    objects = model.city_objects
    idx_parts: list[list[int]] = []
    ring_len: list[int] = []
    ring_surface: list[int] = []
    ring_outer: list[bool] = []
    shells: list[int] = []
    shell_solid: list[bool] = []
    lods = set()
    n_vertices = len(model.vertices)
    n_points = 0
    for oid, gi in geometries:
        geom = objects[oid]["geometry"][gi]
        gtype = geom.get("type")
        depth = SURFACE_DEPTH.get(gtype)
        if depth is None:
            continue
        lods.add(normalise_lod(geom.get("lod", "")))
        lookup = _semantic_lookup(geom, depth)
        boundaries = geom.get("boundaries") or []
        shell_items: list[tuple[tuple[int, ...], list]]
        if depth == 1:
            shell_items = [((), boundaries)]
        elif depth == 2:
            shell_items = [((h,), shell) for h, shell in enumerate(boundaries)]
        else:
            shell_items = [((a, h), shell) for a, solid in enumerate(boundaries) for h, shell in enumerate(solid)]
        for prefix, surfaces in shell_items:
            shell_id = len(shell_solid)
            shell_solid.append(depth > 1)
            for s, surface in enumerate(surfaces):
                if not surface or len(surface[0]) < 3:
                    continue
                path = (*prefix, s)
                si = len(out.refs)
                out.refs.append(SurfaceRef(oid, gi, path))
                out.semantic.append(lookup(path))
                shells.append(shell_id)
                these = []
                for r, ring in enumerate(surface):
                    if len(ring) < 3:
                        continue
                    these.append((r == 0, n_points, n_points + len(ring)))
                    n_points += len(ring)
                    idx_parts.append(ring)
                    ring_len.append(len(ring))
                    ring_surface.append(si)
                    ring_outer.append(r == 0)
                out.rings.append(these)
    flat_list: list[int] = []
    for ring in idx_parts:  # list.extend per ring, no per-vertex Python
        flat_list.extend(ring)
    flat = np.asarray(flat_list, dtype=np.int64)
    if len(flat) and (flat.min() < 0 or flat.max() >= n_vertices):
        bad = flat[(flat < 0) | (flat >= n_vertices)][0]
        raise CityModelError(
            f"a boundary of {[g[0] for g in geometries]} indexes vertex {bad}, but the model has "
            f"{n_vertices} vertices; the file is corrupt"
        )
    lengths = np.asarray(ring_len, dtype=np.int64)
    out.vertex_index = flat
    out.ring_starts = np.cumsum(lengths) - lengths
    out.ring_surface = np.asarray(ring_surface, dtype=np.int64)
    out.ring_is_outer = np.asarray(ring_outer, dtype=bool)
    out.shell = np.asarray(shells, dtype=np.int64)
    out.shell_is_solid = np.asarray(shell_solid, dtype=bool)
    out.lod = ",".join(sorted(lods))
    return out


@dataclass
class SurfaceGeometry:
    """Per-surface geometry of a BuildingSurfaces (local frame)."""

    points: np.ndarray  # (P, 3)
    welded: np.ndarray  # (P,) compact welded vertex ids, 0..n-1 within the building
    nxt: np.ndarray  # (P,) index of the next vertex in the same ring
    ring_of: np.ndarray  # (P,) ring of each vertex
    normal: np.ndarray  # (S, 3) unit, file orientation
    area: np.ndarray  # (S,)
    centre: np.ndarray  # (S, 3) mean of the outer ring's vertices
    ring_area: np.ndarray  # (R, 3)


def surface_geometry(surf: BuildingSurfaces, vertices_local: np.ndarray, welded_all: np.ndarray) -> SurfaceGeometry:
    """Points, Newell normals, areas and centres of the surfaces (vectorised over rings).

    ``welded_all`` is :func:`~facadex.citymodel.boundaries.weld_ids` of the model's vertices
    (``WELD_TOL_M`` cells).
    """
    pts = vertices_local[surf.vertex_index]
    starts = surf.ring_starts
    ends = np.append(starts[1:], len(pts))
    counts = ends - starts
    ring_of = np.repeat(np.arange(len(starts)), counts)
    nxt = np.arange(len(pts)) + 1
    if len(starts):
        nxt[ends - 1] = starts
    ring_area = ring_area_vectors(pts, starts) if len(starts) else np.zeros((0, 3))
    S = surf.n_surfaces
    outer = surf.ring_is_outer
    A_outer = np.zeros((S, 3))
    A_outer[surf.ring_surface[outer]] = ring_area[outer]
    norm_outer = np.linalg.norm(A_outer, axis=1)
    holes = np.bincount(surf.ring_surface[~outer], weights=np.linalg.norm(ring_area[~outer], axis=1), minlength=S)
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = A_outer / norm_outer[:, None]
    normal[~np.isfinite(normal)] = 0.0
    sums = np.zeros((S, 3))
    n_out = np.zeros(S)
    outer_pts = outer[ring_of]
    np.add.at(sums, surf.ring_surface[ring_of[outer_pts]], pts[outer_pts])
    np.add.at(n_out, surf.ring_surface[ring_of[outer_pts]], 1.0)
    centre = sums / np.maximum(n_out, 1)[:, None]
    return SurfaceGeometry(
        points=pts,
        welded=np.unique(welded_all[surf.vertex_index], return_inverse=True)[1].reshape(-1),
        nxt=nxt,
        ring_of=ring_of,
        normal=normal,
        area=np.maximum(norm_outer - holes, 0.0),
        centre=centre,
        ring_area=ring_area,
    )


def _edges(surf: BuildingSurfaces, geo: SurfaceGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Directed welded edges (a, b) and the surface of each; degenerate edges dropped."""
    a = geo.welded
    b = geo.welded[geo.nxt]
    s = surf.ring_surface[geo.ring_of]
    keep = a != b
    return a[keep], b[keep], s[keep]


# --------------------------------------------------------------------------- orientation
def _footprint(surf: BuildingSurfaces, geo: SurfaceGeometry):
    ground = np.array([t == "GroundSurface" for t in surf.semantic], dtype=bool)
    flat = np.abs(geo.normal[:, 2]) >= VERTICAL_NZ
    pick = ground if ground.any() else flat
    polys = []
    for si in np.flatnonzero(pick & (geo.area > 0)):
        outer = [geo.points[a:b, :2] for is_outer, a, b in surf.rings[si] if is_outer]
        inner = [geo.points[a:b, :2] for is_outer, a, b in surf.rings[si] if not is_outer]
        if not outer:
            continue
        poly = shapely.make_valid(Polygon(outer[0], inner))
        if poly.area > 0:
            polys.append(poly)
    if not polys:
        return None
    return shapely.unary_union(polys)


def _ray_parity(tri_pts, tri_surface, origins, dirs, own) -> np.ndarray:
    """Number of triangles hit by each ray (two-sided Möller–Trumbore), own surface excluded.

    tri_pts (K, 3, 3); origins, dirs (W, 3); own (W,) surface of each ray.
    """
    v0 = tri_pts[:, 0]
    e1 = tri_pts[:, 1] - v0
    e2 = tri_pts[:, 2] - v0
    p = np.cross(dirs[:, None, :], e2[None, :, :])  # (W, K, 3)
    det = np.einsum("kj,wkj->wk", e1, p)
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    ok = np.abs(det) > 1e-12 * scale[None, :]
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    t_vec = origins[:, None, :] - v0[None, :, :]
    a = np.einsum("wkj,wkj->wk", t_vec, p) * inv
    q = np.cross(t_vec, e1[None, :, :])
    b = np.einsum("wj,wkj->wk", dirs, q) * inv
    t = np.einsum("kj,wkj->wk", e2, q) * inv
    hit = ok & (a >= 0) & (b >= 0) & (a + b <= 1) & (t > 1e-6)
    hit &= tri_surface[None, :] != own[:, None]
    return hit.sum(axis=1)


_PERTURB = np.array([[0.0, 0.0, 0.0], [0.031, -0.047, 0.023], [-0.043, 0.029, -0.037]])


def _parity_votes(surf, geo, todo, triangles) -> np.ndarray:
    """+1 (file normal points out), −1 (points in) or 0 (undecided) per surface in ``todo``.

    Three slightly different rays leave the centre of each surface's largest triangle
    along +n and −n; an odd number of crossings of the building's other surfaces on one
    side only says that side is inside. The vote is the sign of the sum over the rays.
    """
    if triangles is None:
        triangles = triangulate_surfaces(surf, geo)
    tri, tri_surface = triangles
    if len(tri) == 0:
        return np.zeros(len(todo))
    tp = geo.points[tri]
    areas = 0.5 * np.linalg.norm(np.cross(tp[:, 1] - tp[:, 0], tp[:, 2] - tp[:, 0]), axis=1)
    order = np.lexsort((-areas, tri_surface))
    first = np.full(surf.n_surfaces, -1, np.int64)
    srt = tri_surface[order]
    is_first = np.r_[True, srt[1:] != srt[:-1]]
    first[srt[is_first]] = order[is_first]
    rep = first[todo]
    votes = np.zeros(len(todo))
    have = rep >= 0
    if not have.any():
        return votes
    sel = todo[have]
    origins = tp[rep[have]].mean(axis=1)
    n = geo.normal[sel]
    total = np.zeros(len(sel))
    chunk = max(1, 200_000 // max(len(tp), 1))  # bounds the (rays, triangles, 3) temporaries
    for pert in _PERTURB:
        d = n + pert
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        plus = np.concatenate([_ray_parity(tp, tri_surface, origins[k:k + chunk], d[k:k + chunk], sel[k:k + chunk])
                               for k in range(0, len(sel), chunk)]) % 2
        minus = np.concatenate([_ray_parity(tp, tri_surface, origins[k:k + chunk], -d[k:k + chunk], sel[k:k + chunk])
                                for k in range(0, len(sel), chunk)]) % 2
        total += np.where((plus == 0) & (minus == 1), 1.0, np.where((plus == 1) & (minus == 0), -1.0, 0.0))
    votes[have] = np.sign(total)
    return votes


def outward_signs(surf: BuildingSurfaces, geo: SurfaceGeometry, triangles=None, only=None) -> tuple[np.ndarray, np.ndarray]:
    """+1/−1 per surface: the factor that turns the file's ring normal into the outward one.

    Parameters
    ----------
    surf, geo : the building's surfaces and their geometry
    triangles : (tri, tri_surface), optional
        :func:`~facadex.citymodel.triangulate.triangulate_surfaces` of the same surfaces, when
        already computed.
    only : (S,) bool, optional
        Surfaces whose sign is needed (the per-surface tests run on these only; the
        others of untrusted shells keep +1).

    Returns
    -------
    sign : (S,) float
    shell_closed : (n_shells,) bool
        Shells that were closed and consistently oriented (signed-volume rule); the others
        used the footprint test (see the module docstring).
    """
    S = surf.n_surfaces
    n_shells = len(surf.shell_is_solid)
    sign = np.ones(S)
    if S == 0:
        return sign, np.zeros(n_shells, bool)
    a, b, s = _edges(surf, geo)
    sh = surf.shell[s]
    W = int(geo.welded.max()) + 1 if len(geo.welded) else 1
    directed = (sh * W + a) * W + b
    reverse = (sh * W + b) * W + a
    undirected = (sh * W + np.minimum(a, b)) * W + np.maximum(a, b)
    _, d_inv, d_cnt = np.unique(directed, return_inverse=True, return_counts=True)
    _, u_inv, u_cnt = np.unique(undirected, return_inverse=True, return_counts=True)
    rev_present = np.isin(reverse, directed)
    edge_ok = (u_cnt[u_inv] == 2) & (d_cnt[d_inv] == 1) & rev_present
    bad = np.bincount(sh[~edge_ok], minlength=n_shells)
    has_edges = np.bincount(sh, minlength=n_shells) > 0
    closed = (bad == 0) & has_edges
    # signed volume per shell: (1/3) Σ_rings p0 · A_ring (exact for the fan triangulation)
    p0 = geo.points[surf.ring_starts]
    vol = np.bincount(surf.shell[surf.ring_surface], weights=np.einsum("ij,ij->i", p0, geo.ring_area) / 3.0, minlength=n_shells)
    shell_sign = np.where(vol < 0, -1.0, 1.0)
    trusted = closed[surf.shell]
    sign[trusted] = shell_sign[surf.shell[trusted]]
    todo = np.flatnonzero(~trusted & (geo.area > 0) & (True if only is None else np.asarray(only, bool)))
    if len(todo):
        votes = _parity_votes(surf, geo, todo, triangles)
        sign[todo[votes < 0]] = -1.0
        todo = todo[votes == 0]
    if len(todo):
        footprint = _footprint(surf, geo)
        if footprint is not None and not footprint.is_empty:
            nxy = geo.normal[todo, :2]
            length = np.linalg.norm(nxy, axis=1)
            ok = length > 1e-6
            step = np.zeros_like(nxy)
            step[ok] = nxy[ok] / length[ok, None] * PROBE_M
            c = geo.centre[todo, :2]
            front = shapely.contains_xy(footprint, c[:, 0] + step[:, 0], c[:, 1] + step[:, 1])
            back = shapely.contains_xy(footprint, c[:, 0] - step[:, 0], c[:, 1] - step[:, 1])
            flip = ok & front & ~back
            sign[todo[flip]] = -1.0
    return sign, closed


# --------------------------------------------------------------------------- grouping
@dataclass
class _Piece:
    """A planar façade candidate (one or more coplanar wall surfaces)."""

    surfaces: np.ndarray  # indices into BuildingSurfaces
    normal: np.ndarray
    u: np.ndarray
    v: np.ndarray
    origin: np.ndarray  # local point at (u=0, v=0) of this piece
    width: float
    height: float
    polygon: Polygon  # in the piece's own (u, v)
    order: int  # smallest surface index


def _ring_slices(surf: BuildingSurfaces, geo: SurfaceGeometry, si: int):
    return [(is_outer, slice(a, b)) for is_outer, a, b in surf.rings[si]]


def _polygon_uv(surf, geo, members, origin, u, v):
    """Union of the members' polygons projected on (u, v) about ``origin``."""
    polys = []
    for si in members:
        outer, inner = None, []
        for is_outer, sl in _ring_slices(surf, geo, si):
            d = geo.points[sl] - origin
            ring = np.stack([d @ u, d @ v], axis=1)
            if is_outer:
                outer = ring
            else:
                inner.append(ring)
        if outer is None:
            continue
        poly = shapely.make_valid(Polygon(outer, inner))
        if poly.area > 0:
            polys.append(poly)
    if not polys:
        return None
    merged = polys[0] if len(polys) == 1 else shapely.unary_union(polys)
    if merged.geom_type != "Polygon":
        eps = 1e-4
        merged = shapely.unary_union([p.buffer(eps, join_style="mitre") for p in polys]).buffer(-eps, join_style="mitre")
    if merged.geom_type == "MultiPolygon":
        merged = max(merged.geoms, key=lambda g: g.area)
    if merged.geom_type != "Polygon" or merged.is_empty:
        return None
    return merged


def _make_piece(surf, geo, members, sign) -> _Piece | None:
    members = np.asarray(sorted(members), dtype=np.int64)
    n_out = geo.normal[members] * sign[members, None]
    w = geo.area[members]
    normal = (n_out * w[:, None]).sum(axis=0)
    length = np.linalg.norm(normal)
    if not length > 0:
        return None
    normal = normal / length
    try:
        u, v, n = wall_frame(normal)
    except GeometryError:
        return None
    centre = (geo.centre[members] * w[:, None]).sum(axis=0) / w.sum()
    poly = _polygon_uv(surf, geo, members, centre, u, v)
    if poly is None:
        return None
    u0, v0, u1, v1 = poly.bounds
    poly = _translate(poly, -u0, -v0)
    return _Piece(
        surfaces=members,
        normal=n,
        u=u,
        v=v,
        origin=centre + u0 * u + v0 * v,
        width=float(u1 - u0),
        height=float(v1 - v0),
        polygon=poly,
        order=int(members.min()),
    )


def _translate(poly, du, dv):
    shift = np.array([du, dv], dtype=np.float64)
    return shapely.transform(poly, lambda xy: xy + shift)


def _box_pairs(lo: np.ndarray, hi: np.ndarray, tol: float) -> np.ndarray:
    """Pairs (i < j) of boxes that overlap within ``tol`` (sweep and prune on x, vectorised)."""
    W = len(lo)
    if W < 2:
        return np.zeros((0, 2), np.int64)
    order = np.argsort(lo[:, 0], kind="stable")
    lo_s, hi_s = lo[order], hi[order]
    stop = np.searchsorted(lo_s[:, 0], hi_s[:, 0] + tol, side="right")
    first = np.arange(W) + 1
    count = np.maximum(stop - first, 0)
    i = np.repeat(np.arange(W), count)
    j = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count) + np.repeat(first, count)
    ok = np.all((lo_s[i] <= hi_s[j] + tol) & (lo_s[j] <= hi_s[i] + tol), axis=1)
    pairs = np.stack([order[i[ok]], order[j[ok]]], axis=1)
    return np.sort(pairs, axis=1)


def _coplanar_groups(surf, geo, walls, sign, cos_tol, plane_tol) -> list[np.ndarray]:
    """Connected components of (coplanar & touching) among wall surfaces.

    Only pairs whose bounding boxes touch are compared (sparse, so large buildings with
    thousands of wall pieces stay linear in memory).
    """
    W = len(walls)
    if W == 0:
        return []
    n = geo.normal[walls] * sign[walls, None]
    c = geo.centre[walls]
    d = np.einsum("ij,ij->i", n, c)
    local = np.full(surf.n_surfaces, -1, np.int64)
    local[walls] = np.arange(W)
    # bounding boxes → candidate pairs
    lo = np.full((W, 3), np.inf)
    hi = np.full((W, 3), -np.inf)
    pw = local[surf.ring_surface[geo.ring_of]]
    sel = pw >= 0
    np.minimum.at(lo, pw[sel], geo.points[sel])
    np.maximum.at(hi, pw[sel], geo.points[sel])
    cand = _box_pairs(lo, hi, plane_tol)
    i, j = cand[:, 0], cand[:, 1]
    cos = np.einsum("ij,ij->i", n[i], n[j])
    dist_ij = np.abs(np.einsum("ij,ij->i", c[i], n[j]) - d[j])  # centre of i to plane of j
    dist_ji = np.abs(np.einsum("ij,ij->i", c[j], n[i]) - d[i])
    coplanar = (cos >= cos_tol) & (dist_ij <= plane_tol) & (dist_ji <= plane_tol)
    cand = cand[coplanar]
    # shared welded edges among the coplanar candidates
    a, b, s = _edges(surf, geo)
    keep = local[s] >= 0
    a, b, s = a[keep], b[keep], local[s[keep]]
    key = np.minimum(a, b) * (int(geo.welded.max()) + 1) + np.maximum(a, b)
    order = np.lexsort((s, key))
    key_sorted, s_sorted = key[order], s[order]
    same = (key_sorted[1:] == key_sorted[:-1]) & (s_sorted[1:] != s_sorted[:-1])
    edge_pairs = np.sort(np.stack([s_sorted[:-1][same], s_sorted[1:][same]], axis=1), axis=1)
    shares = np.isin(cand[:, 0] * W + cand[:, 1], edge_pairs[:, 0] * W + edge_pairs[:, 1])
    adjacent = cand[shares]
    # T-junctions: coplanar pieces with no shared edge but an edge along the other's edge
    rest = cand[~shares]
    if len(rest):
        wpos = _welded_positions(geo)
        touching = _collinear_overlap(wpos[a], wpos[b], s, rest, 2.0 * plane_tol)
        adjacent = np.concatenate([adjacent, rest[touching]])
    graph = coo_matrix((np.ones(len(adjacent), np.int8), (adjacent[:, 0], adjacent[:, 1])), shape=(W, W))
    n_comp, labels = connected_components(graph, directed=False)
    groups: list[np.ndarray] = []
    for k in range(n_comp):
        members = walls[labels == k]
        if len(members) > 1 and not _planar(surf, geo, members, plane_tol):
            groups.extend(np.array([m]) for m in members)
        else:
            groups.append(members)
    return groups


def _collinear_overlap(p, q, owner, pairs, tol) -> np.ndarray:
    """For each pair (i, j) of surfaces: does an edge of j run along an edge of i?

    ``p``, ``q`` (E, 3) are edge ends, ``owner`` (E,) the surface of each edge. An edge
    of j lies along an edge of i when both its ends are within ``tol`` of i's edge line
    and their projections overlap i's edge by at least ``MIN_SHARED_M`` (T-junctions,
    where one wall's edge is split by a vertex that the other lacks). Vectorised over
    all edge pairs of all surface pairs.
    """
    order = np.argsort(owner, kind="stable")
    p, q, owner = p[order], q[order], owner[order]
    n_s = int(owner.max()) + 1 if len(owner) else 0
    count = np.bincount(owner, minlength=n_s)
    start = np.cumsum(count) - count
    i, j = pairs[:, 0], pairs[:, 1]
    ci, cj = count[i], count[j]
    n_pairs = ci * cj
    pair_of = np.repeat(np.arange(len(pairs)), n_pairs)
    k = np.arange(n_pairs.sum()) - np.repeat(np.cumsum(n_pairs) - n_pairs, n_pairs)
    ei = start[i][pair_of] + k // cj[pair_of]
    ej = start[j][pair_of] + k % cj[pair_of]
    a0, d = p[ei], q[ei] - p[ei]
    length = np.linalg.norm(d, axis=1)
    t = d / np.maximum(length, 1e-12)[:, None]
    rp, rq = p[ej] - a0, q[ej] - a0
    sp, sq = np.einsum("ij,ij->i", rp, t), np.einsum("ij,ij->i", rq, t)
    off_p = np.linalg.norm(rp - sp[:, None] * t, axis=1)
    off_q = np.linalg.norm(rq - sq[:, None] * t, axis=1)
    overlap = np.minimum(np.maximum(sp, sq), length) - np.maximum(np.minimum(sp, sq), 0.0)
    ok = (off_p <= tol) & (off_q <= tol) & (overlap >= MIN_SHARED_M) & (length > 0)
    return np.bincount(pair_of[ok], minlength=len(pairs)) > 0


def _planar(surf, geo, members, plane_tol) -> bool:
    pick = np.isin(surf.ring_surface[geo.ring_of], members)
    pts = geo.points[pick]
    centred = pts - pts.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    return float(np.abs(centred @ vt[2]).max()) <= 2.0 * plane_tol


# --------------------------------------------------------------------------- chaining
def _welded_positions(geo: SurfaceGeometry) -> np.ndarray:
    wpos = np.zeros((int(geo.welded.max()) + 1 if len(geo.welded) else 0, 3))
    wpos[geo.welded] = geo.points
    return wpos


def _vertical_edges(wpos, a, b, plane_tol) -> np.ndarray:
    """Edges whose ends share their xy position within ``plane_tol`` (and rise ≥ 0.1 m)."""
    e = wpos[b] - wpos[a]
    return (np.linalg.norm(e[:, :2], axis=1) <= plane_tol) & (np.abs(e[:, 2]) >= 0.1)


def _stack_merge(groups, surf, geo, sign, cos_stack, stack_tol_m, plane_tol) -> list[np.ndarray]:
    """Merge groups that share a non-vertical edge and together fit one plane.

    Pieces stacked one above the other (or cut along a slanted line) cannot be chained
    along ``u``; when they are nearly coplanar (normals within the stack angle, all their
    vertices within ``stack_tol_m`` of the union's least-squares plane) they become one
    planar façade.
    """
    if len(groups) < 2 or stack_tol_m <= 0:
        return groups
    gid = np.full(surf.n_surfaces, -1, np.int64)
    for k, g in enumerate(groups):
        gid[g] = k
    a, b, s = _edges(surf, geo)
    keep = gid[s] >= 0
    a, b, g = a[keep], b[keep], gid[s[keep]]
    wpos = _welded_positions(geo)
    slanted = ~_vertical_edges(wpos, a, b, plane_tol)
    a, b, g = a[slanted], b[slanted], g[slanted]
    key = np.minimum(a, b) * (len(wpos) + 1) + np.maximum(a, b)
    order = np.lexsort((g, key))
    key, g = key[order], g[order]
    same = (key[1:] == key[:-1]) & (g[1:] != g[:-1])
    pairs = {(int(min(i, j)), int(max(i, j))) for i, j in zip(g[:-1][same], g[1:][same])}
    if not pairs:
        return groups
    unit = []
    for grp in groups:
        n = (geo.normal[grp] * (sign[grp] * geo.area[grp])[:, None]).sum(axis=0)
        unit.append(n / max(np.linalg.norm(n), 1e-300))
    normals = np.asarray(unit)
    parent = list(range(len(groups)))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    members = {k: np.asarray(grp) for k, grp in enumerate(groups)}
    for cos, i, j in sorted(((-float(normals[i] @ normals[j]), i, j) for i, j in pairs)):
        if -cos < cos_stack:
            continue
        ri, rj = root(i), root(j)
        if ri == rj:
            continue
        union = np.concatenate([members[ri], members[rj]])
        if not _planar(surf, geo, union, stack_tol_m / 2.0):
            continue
        parent[rj] = ri
        members[ri] = union
        del members[rj]
    return [np.sort(m) for _, m in sorted(members.items())]


def _chains(pieces: list[_Piece], surf, geo, cos_chain: float, join_tol: float) -> list[list[int]]:
    """Order pieces into chains (lists of piece indices, left to right seen from outside)."""
    P = len(pieces)
    if P == 0:
        return []
    vertical = np.array([abs(p.normal[2]) < VERTICAL_NZ for p in pieces])
    # vertical welded edges shared between pieces
    piece_of = np.full(surf.n_surfaces, -1, np.int64)
    for k, p in enumerate(pieces):
        piece_of[p.surfaces] = k
    a, b, s = _edges(surf, geo)
    pk = piece_of[s]
    keep = pk >= 0
    a, b, pk = a[keep], b[keep], pk[keep]
    # coordinates of welded vertices: first occurrence
    wpos = _welded_positions(geo)
    wmax = len(wpos)
    is_vert = _vertical_edges(wpos, a, b, join_tol / 2.0)
    key = np.minimum(a, b) * wmax + np.maximum(a, b)
    key, pk, a_v = key[is_vert], pk[is_vert], np.minimum(a, b)[is_vert]
    order = np.lexsort((pk, key))
    key, pk, a_v = key[order], pk[order], a_v[order]
    same = (key[1:] == key[:-1]) & (pk[1:] != pk[:-1])
    pairs: dict[tuple[int, int], np.ndarray] = {}
    for i, j, w in zip(pk[:-1][same], pk[1:][same], a_v[:-1][same]):
        pairs.setdefault((min(i, j), max(i, j)), wpos[w, :2])
    succ: dict[int, tuple[float, int]] = {}
    pred: dict[int, tuple[float, int]] = {}
    links = []
    for (i, j), exy in pairs.items():
        if not (vertical[i] and vertical[j]):
            continue
        cos = float(pieces[i].normal @ pieces[j].normal)
        if cos < cos_chain:
            continue
        ends = {}
        for k in (i, j):
            p = pieces[k]
            ends[k] = (p.origin[:2], (p.origin + p.width * p.u)[:2])
        if np.linalg.norm(ends[i][1] - exy) <= join_tol and np.linalg.norm(ends[j][0] - exy) <= join_tol:
            links.append((-cos, i, j))
        elif np.linalg.norm(ends[j][1] - exy) <= join_tol and np.linalg.norm(ends[i][0] - exy) <= join_tol:
            links.append((-cos, j, i))
    for neg_cos, left, right in sorted(links):
        if left in succ or right in pred:
            continue
        succ[left] = (neg_cos, right)
        pred[right] = (neg_cos, left)
    chains, used = [], set()
    for k in sorted(range(P), key=lambda q: pieces[q].order):
        if k in used or k in pred:
            continue
        chain = [k]
        used.add(k)
        while chain[-1] in succ and succ[chain[-1]][1] not in used:
            nxt = succ[chain[-1]][1]
            chain.append(nxt)
            used.add(nxt)
        chains.append(chain)
    # closed rings: every member has a predecessor
    for k in sorted(range(P), key=lambda q: pieces[q].order):
        if k in used:
            continue
        ring = [k]
        while succ[ring[-1]][1] != k:
            ring.append(succ[ring[-1]][1])
        az = [np.arctan2(pieces[q].normal[0], pieces[q].normal[1]) % (2 * np.pi) for q in ring]
        start = int(np.argmin(az))
        ring = ring[start:] + ring[:start]
        used.update(ring)
        chains.append(ring)
    return chains


# --------------------------------------------------------------------------- façades
def _facade_from_chain(chain, pieces, surf, building_id, lod) -> tuple[int, Facade] | None:
    members = [pieces[k] for k in chain]
    z0 = min(float(p.origin[2]) for p in members)
    segments, polys = [], []
    u_start = 0.0
    for p in members:
        vz = float(p.v[2])
        shift = -(float(p.origin[2]) - z0) / vz if (len(members) > 1 and vz > 1e-9) else 0.0
        origin = p.origin + shift * p.v
        segments.append(
            FacadeSegment(
                origin=origin,
                u_axis=p.u,
                v_axis=p.v,
                normal=p.normal,
                u_start=u_start,
                u_end=u_start + p.width,
                surfaces=tuple(surf.refs[s] for s in p.surfaces),
            )
        )
        polys.append(_translate(p.polygon, u_start, -shift))
        u_start += p.width
    outline = shapely.unary_union(polys) if len(polys) > 1 else polys[0]
    if outline.geom_type != "Polygon":
        eps = 1e-4
        outline = shapely.unary_union([q.buffer(eps, join_style="mitre") for q in polys]).buffer(-eps, join_style="mitre")
        if outline.geom_type == "MultiPolygon":
            outline = max(outline.geoms, key=lambda g: g.area)
    if outline.is_empty or outline.geom_type != "Polygon":
        return None
    outline = orient(Polygon(outline.exterior), 1.0).simplify(WELD_TOL_M, preserve_topology=True)
    ring = np.asarray(outline.exterior.coords, dtype=np.float64)[:-1]
    if len(ring) < 3:
        return None
    # v = 0 at the lowest point; keep tiny negative noise out
    vmin = ring[:, 1].min()
    if abs(vmin) > 1e-9:
        ring[:, 1] -= vmin
        segments = [
            FacadeSegment(s.origin + vmin * s.v_axis, s.u_axis, s.v_axis, s.normal, s.u_start, s.u_end, s.surfaces) for s in segments
        ]
    object_ids = tuple(dict.fromkeys(r.object_id for s in segments for r in s.surfaces))
    facade = Facade(
        facade_id="",
        building_id=building_id,
        object_ids=object_ids,
        lod=lod,
        segments=tuple(segments),
        polygon_uv=ring,
    )
    return min(p.order for p in members), facade


def _interior(pieces: list[_Piece], cos_tol: float, plane_tol: float, min_cover: float = 0.9) -> set[int]:
    """Pieces that face another piece of the building in the same plane (interior walls).

    Two BuildingParts (or shells) that touch draw the wall between them twice, with
    opposite normals. A piece at least ``min_cover`` of whose area is covered by
    opposite, coplanar pieces is inside the building, not a façade.
    """
    P = len(pieces)
    if P < 2:
        return set()
    normals = np.array([p.normal for p in pieces])
    origins = np.array([p.origin for p in pieces])
    facing = (normals @ normals.T) <= -cos_tol
    offset = np.abs(np.einsum("jk,ik->ij", origins, normals) - np.einsum("ik,ik->i", origins, normals)[:, None])
    cand = np.argwhere(facing & (offset <= plane_tol))
    if len(cand) == 0:
        return set()
    covered: dict[int, list] = {}
    for i, j in cand:
        pi, pj = pieces[i], pieces[j]
        ring = np.asarray(pj.polygon.exterior.coords)
        pts = pj.origin + ring[:, :1] * pj.u + ring[:, 1:2] * pj.v
        d = pts - pi.origin
        other = shapely.make_valid(Polygon(np.stack([d @ pi.u, d @ pi.v], axis=1)))
        covered.setdefault(int(i), []).append(other)
    out = set()
    for i, others in covered.items():
        area = pieces[i].polygon.area
        if area > 0 and pieces[i].polygon.intersection(shapely.unary_union(others)).area >= min_cover * area:
            out.add(i)
    return out


def _facades_of_building(model, building_id, geoms, vertices_local, welded, opts) -> list[Facade]:
    surf = collect_surfaces(model, geoms)
    if surf.n_surfaces == 0:
        return []
    lod = normalise_lod(model.city_objects[geoms[0][0]]["geometry"][geoms[0][1]].get("lod", ""))
    geo = surface_geometry(surf, vertices_local, welded)
    nz = np.abs(geo.normal[:, 2])
    sem = surf.semantic
    is_wall = np.array(
        [(t == "WallSurface" and z < MAX_WALL_NZ) if t is not None else z < VERTICAL_NZ for t, z in zip(sem, nz)],
        dtype=bool,
    )
    is_wall &= geo.area > 1e-6
    walls = np.flatnonzero(is_wall)
    if len(walls) == 0:
        return []
    sign, _ = outward_signs(surf, geo, only=is_wall)
    groups = _coplanar_groups(surf, geo, walls, sign, opts["cos_coplanar"], opts["plane_tol"])
    groups = _stack_merge(groups, surf, geo, sign, opts["cos_stack"], opts["stack_tol"], opts["plane_tol"])
    pieces = [p for p in (_make_piece(surf, geo, g, sign) for g in groups) if p is not None]
    if opts["drop_interior"]:
        inside = _interior(pieces, opts["cos_coplanar"], opts["plane_tol"])
        pieces = [p for k, p in enumerate(pieces) if k not in inside]
    chains = _chains(pieces, surf, geo, opts["cos_chain"], opts["join_tol"])
    made = [f for f in (_facade_from_chain(c, pieces, surf, building_id, lod) for c in chains) if f is not None]
    made = [(o, f) for o, f in made if f.area_m2 >= opts["min_area"]]
    made.sort(key=lambda of: of[0])
    out = []
    for index, (_, f) in enumerate(made):
        out.append(
            Facade(
                facade_id=f"{building_id}/{index}",
                building_id=f.building_id,
                object_ids=f.object_ids,
                lod=f.lod,
                segments=f.segments,
                polygon_uv=f.polygon_uv,
            )
        )
    return out


def extract_facades(
    model: CityModel,
    building_ids: Sequence[str] | None = None,
    *,
    lod=None,
    coplanar_tol_deg: float = 1.0,
    plane_tol_m: float = 0.05,
    chain_tol_deg: float = 20.0,
    min_area_m2: float = 1.0,
    stack_tol_deg: float = 30.0,
    stack_plane_tol_m: float = 0.75,
    drop_interior_walls: bool = True,
    lod_preference: Sequence = DEFAULT_LOD_PREFERENCE,
) -> list[Facade]:
    """The façades of some (default: all) buildings of a model.

    Parameters
    ----------
    model : CityModel
    building_ids : sequence of str, optional
        Top-level buildings (see :func:`~facadex.citymodel.lod.building_ids`); default all.
    lod : str or number, optional
        Explicit LOD; default: ``lod_preference``. A building given in ``building_ids``
        that lacks it is an error; with ``building_ids=None`` such buildings are skipped
        (they have no façade at that LOD).
    coplanar_tol_deg : float
        Largest angle between the normals of two wall pieces merged into one plane.
    plane_tol_m : float
        Largest distance of a piece's centre from the other's plane for merging.
    chain_tol_deg : float
        Largest angle between neighbouring planar façades joined into a chain.
    min_area_m2 : float
        Smaller façades (area of ``polygon_uv``) are dropped.
    stack_tol_deg, stack_plane_tol_m : float
        Wall pieces that share a non-vertical edge (stacked, or cut along a slanted
        line) and whose normals differ by at most ``stack_tol_deg`` merge into one planar
        façade when all their vertices lie within ``stack_plane_tol_m`` of the union's
        least-squares plane (the Amsterdam conversion's leaning wall triangles). 0
        disables this step.
    drop_interior_walls : bool
        Drop wall pieces that are at least 90 % covered by an opposite, coplanar piece of
        the same building (the wall between two touching BuildingParts, drawn twice).
        Party walls between different buildings are kept.
    lod_preference : sequence of str
        Default 2.2 > 1.3 > 1.2 > highest present.

    Returns
    -------
    list of Facade
        Buildings in the order given (or document order), façades per building in file
        order of their first source surface; all coordinates in the local frame.

    Raises
    ------
    CityModelError
        Unknown building id, or an explicit LOD a requested building lacks.
    UnsupportedGeometryError
        A building (or part) drawn with a GeometryInstance.
    InputError
        Tolerances out of range.
    """
    for name, value, lo, hi in (
        ("coplanar_tol_deg", coplanar_tol_deg, 0.0, 45.0),
        ("chain_tol_deg", chain_tol_deg, 0.0, 89.0),
        ("plane_tol_m", plane_tol_m, 0.0, 10.0),
        ("min_area_m2", min_area_m2, 0.0, np.inf),
        ("stack_tol_deg", stack_tol_deg, 0.0, 89.0),
        ("stack_plane_tol_m", stack_plane_tol_m, 0.0, 10.0),
    ):
        if not (lo <= float(value) <= hi):
            raise InputError(f"{name} must be in [{lo}, {hi}]; got {value}")
    ids = list(_all_building_ids(model)) if building_ids is None else list(building_ids)
    for bid in ids:
        if bid not in model.city_objects:
            raise CityModelError(f"no city object with id {bid!r} in the model")
    opts = {
        "cos_coplanar": float(np.cos(np.radians(coplanar_tol_deg))),
        "cos_chain": float(np.cos(np.radians(chain_tol_deg))),
        "plane_tol": float(plane_tol_m),
        "join_tol": max(2.0 * float(plane_tol_m), 0.01),
        "min_area": float(min_area_m2),
        "cos_stack": float(np.cos(np.radians(stack_tol_deg))),
        "stack_tol": float(stack_plane_tol_m),
        "drop_interior": bool(drop_interior_walls),
    }
    vertices_local = model.vertices_local
    welded = weld_ids(model.vertices, WELD_TOL_M, anchor=model.weld_origin)
    out: list[Facade] = []
    for bid in ids:
        try:
            geoms = building_geometries(model, bid, lod=lod, lod_preference=lod_preference)
        except UnsupportedGeometryError:
            raise
        except CityModelError:
            if building_ids is None and lod is not None:
                continue  # whole model at an explicit LOD: buildings without it have no façades there
            raise
        if geoms:
            out.extend(_facades_of_building(model, bid, geoms, vertices_local, welded, opts))
    return out
