"""One thermal zone per storey, cut from the building's shell.

The shell (:mod:`facadex.energy.shell`) is cut by horizontal planes at the storey levels
(:func:`storey_levels`): every wall and sloped roof is clipped to each storey's height band
in its own plane, horizontal roofs and the ground go whole to the storey they bound, and
the slab between two storeys is the building's horizontal section at that level (the
union of the plan views of the roof parts above it). For a building whose every vertical
line meets the envelope twice (all 3DBAG LOD1/LOD2 buildings) each storey is closed.

Walls that touch a neighbouring building (coplanar, facing each other) are party walls:
their shared part is adiabatic and gets no window (:func:`party_wall_regions`).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon, box
from shapely.ops import unary_union

from facadex.citymodel.triangulate import triangulate_polygon
from facadex.energy.shell import MIN_SURFACE_AREA_M2, BuildingShell, ShellSurface
from facadex.geometry.plane import project_to_plane

__all__ = [
    "DEFAULT_STOREY_HEIGHT_M",
    "MIN_STOREY_HEIGHT_M",
    "StoreyLevels",
    "StoreyZone",
    "SurfaceFrame",
    "ZoneFace",
    "convex_pieces",
    "neighbours_within",
    "party_wall_regions",
    "split_storeys",
    "storey_levels",
    "surface_frame",
    "walls_with_frames",
]

#: Storey height when the model gives neither heights nor a storey count.
DEFAULT_STOREY_HEIGHT_M = 3.0
#: A storey count that would make storeys lower than this is reduced.
MIN_STOREY_HEIGHT_M = 2.2
_GRID_M = 1e-4  # precision of the planar cuts (shapely set_precision grid)
_PARTY_TOL_M = 0.05  # plane distance under which two facing walls touch
_GAP_M = 0.005  # gaps between roof parts narrower than twice this are closed in a slab


@dataclass(frozen=True)
class SurfaceFrame:
    """A plane basis with ``e1`` horizontal, so that height depends on ``t`` only.

    ``point = origin + s·e1 + t·e2`` and ``z = origin_z + t·e2_z``; ``e1 × e2 = n``, so a
    counter-clockwise polygon in (s, t) faces along ``n``.
    """

    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    normal: np.ndarray

    def to_2d(self, points: np.ndarray) -> np.ndarray:
        return project_to_plane(points, self.origin, self.e1, self.e2)

    def to_3d(self, st: np.ndarray) -> np.ndarray:
        st = np.asarray(st, dtype=np.float64)
        return self.origin + st[:, :1] * self.e1 + st[:, 1:2] * self.e2


def surface_frame(surface: ShellSurface) -> SurfaceFrame | None:
    """The frame of a non-horizontal surface; None for a horizontal one."""
    n = surface.normal
    horiz = np.hypot(n[0], n[1])
    if horiz < 1e-6:
        return None
    e1 = np.array([-n[1], n[0], 0.0]) / horiz
    e2 = np.cross(n, e1)
    return SurfaceFrame(surface.points[0].copy(), e1, e2, n)


@dataclass(frozen=True)
class StoreyLevels:
    """Where the storeys are.

    Attributes
    ----------
    z_ground : float
        Lowest point of the shell (local frame).
    cuts : (K,) float64
        Heights of the slabs between storeys, increasing; ``K + 1`` storeys.
    storey_height_m : float
    source : str
        Where the storey height came from (an attribute name or ``"default"``).
    """

    z_ground: float
    cuts: np.ndarray
    storey_height_m: float
    source: str

    @property
    def n_storeys(self) -> int:
        return len(self.cuts) + 1

    def band_of(self, z: float) -> int:
        """Storey index of height ``z`` (a height on a cut belongs to the storey below)."""
        return int(np.searchsorted(self.cuts, z - 1e-6, side="left"))


def _number(value) -> float | None:
    if isinstance(value, list) and value:
        value = value[0]
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return out if np.isfinite(out) and out > 0 else None


def storey_levels(shell: BuildingShell, storey_height_m: float | None = None) -> StoreyLevels:
    """Storey levels from an explicit height, the model's attributes, or the default.

    Read in this order: ``storey_height_m``; the attribute ``storeyHeightsAboveGround``
    (CityGML; its first value); a storey count ``storeysAboveGround`` (CityGML) or
    ``b3_bouwlagen`` (3DBAG), spread over the roof's mean height; else
    :data:`DEFAULT_STOREY_HEIGHT_M`. The roof's mean height is the area-weighted mean
    height (of their vertices) of the roof surfaces above the ground: the roof for a flat roof, half-way
    up a pitched one, so that an attic counts as a storey as it does in the BAG's count.
    The top storey reaches up to the roof.
    """
    z0 = shell.z_ground
    roofs = [s for s in shell.surfaces if s.kind == "roof"]
    if roofs:
        w = np.array([s.area_m2 for s in roofs])
        spread = float(np.average([s.points[:, 2].mean() for s in roofs], weights=w)) - z0
    else:
        spread = shell.z_top - z0
    spread = max(spread, MIN_STOREY_HEIGHT_M)
    attrs = shell.attributes
    source = "default"
    height = None
    if storey_height_m is not None:
        height, source = float(storey_height_m), "option"
    elif _number(attrs.get("storeyHeightsAboveGround")) is not None:
        height, source = _number(attrs["storeyHeightsAboveGround"]), "storeyHeightsAboveGround"
    else:
        for key in ("storeysAboveGround", "b3_bouwlagen"):
            count = _number(attrs.get(key))
            if count is not None and count >= 1:
                n = round(count)
                n = max(1, min(n, int(spread // MIN_STOREY_HEIGHT_M) or 1))
                height, source = spread / n, key
                break
    if height is None:
        height = DEFAULT_STOREY_HEIGHT_M
    n = max(1, int(np.floor(spread / height + 0.5)))
    cuts = z0 + height * np.arange(1, n)
    return StoreyLevels(z0, cuts, float(height), source)


@dataclass(frozen=True)
class ZoneFace:
    """One face of a storey zone.

    Attributes
    ----------
    kind : {"wall", "roof", "ground", "floor", "ceiling"}
        ``floor``/``ceiling`` are slabs between storeys.
    points : (N, 3) float64
        Outer ring, counter-clockwise seen from outside the zone.
    holes : tuple of (M, 3) arrays
    boundary : {"outdoors", "ground", "adiabatic", "surface"}
        ``surface``: the slab's other side is the next storey.
    source : int or None
        Index of the shell surface the face was cut from (None for slabs).
    """

    kind: str
    points: np.ndarray
    holes: tuple = ()
    boundary: str = "outdoors"
    source: int | None = None


@dataclass(frozen=True)
class StoreyZone:
    """The faces of one storey."""

    index: int
    z_bottom: float
    z_top: float
    faces: tuple[ZoneFace, ...]

    @property
    def floor_area_m2(self) -> float:
        """Area of the storey's floor (ground or slab below)."""
        return float(sum(_ring_area(f.points) - sum(_ring_area(h) for h in f.holes)
                         for f in self.faces if f.kind in ("ground", "floor")))


def _ring_area(points: np.ndarray) -> float:
    d = points - points[0]
    return float(np.linalg.norm(np.cross(d[1:-1], d[2:]).sum(axis=0)) / 2) if len(points) >= 3 else 0.0


def _polygons(geom) -> list[Polygon]:
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    if isinstance(geom, MultiPolygon):
        return list(geom.geoms)
    return [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon) and not g.is_empty]


def walls_with_frames(shell: BuildingShell) -> Iterator[tuple[int, ShellSurface, SurfaceFrame]]:
    """``(index, surface, frame)`` of every wall of the shell that is not horizontal."""
    for i, s in enumerate(shell.surfaces):
        if s.kind != "wall":
            continue
        frame = surface_frame(s)
        if frame is not None:
            yield i, s, frame


def _plan_box(shell: BuildingShell) -> np.ndarray:
    pts = np.vstack([s.points for s in shell.surfaces])
    return np.concatenate([pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)])


def neighbours_within(shells: Mapping[str, BuildingShell], building_id: str, radius_m: float) -> list[BuildingShell]:
    """The other buildings whose plan bounding box lies within ``radius_m`` of this one's."""
    box_ = _plan_box(shells[building_id])
    out = []
    for other, nb in shells.items():
        if other == building_id:
            continue
        ob = _plan_box(nb)
        gap = np.maximum(0.0, np.maximum(ob[:2] - box_[2:], box_[:2] - ob[2:]))
        if float(np.hypot(*gap)) <= radius_m:
            out.append(nb)
    return out


def party_wall_regions(shell: BuildingShell, neighbours: Sequence[BuildingShell]) -> dict[int, Polygon]:
    """Parts of the shell's walls shared with a neighbour, in each wall's (s, t) frame.

    A neighbour's wall counts when it faces the wall (normals opposite within 5°) and
    lies within 5 cm of its plane.
    """
    out: dict[int, Polygon] = {}
    theirs = [s for nb in neighbours for s in nb.surfaces if s.kind == "wall"]
    if not theirs:
        return out
    their_normals = np.array([s.normal for s in theirs])
    their_lo = np.array([s.points.min(axis=0) for s in theirs])
    their_hi = np.array([s.points.max(axis=0) for s in theirs])
    for i, s, frame in walls_with_frames(shell):
        lo, hi = s.points.min(axis=0) - _PARTY_TOL_M, s.points.max(axis=0) + _PARTY_TOL_M
        near = np.all((their_hi >= lo) & (their_lo <= hi), axis=1) & (their_normals @ frame.normal < -0.996)
        if not near.any():
            continue
        mine = Polygon(frame.to_2d(s.points)).buffer(0)
        shared = []
        for j in np.flatnonzero(near):
            other = theirs[j].points
            if np.abs((other - frame.origin) @ frame.normal).max() > _PARTY_TOL_M:
                continue
            shared.append(mine.intersection(Polygon(frame.to_2d(other)).buffer(0)))
        region = shapely.set_precision(unary_union(shared), _GRID_M) if shared else None
        if region is not None and region.area > MIN_SURFACE_AREA_M2:
            out[i] = region
    return out


def _band_box(frame: SurfaceFrame, z_lo: float, z_hi: float, extent: float) -> Polygon:
    t = sorted(((z_lo - frame.origin[2]) / frame.e2[2], (z_hi - frame.origin[2]) / frame.e2[2]))
    return box(-extent, t[0], extent, t[1])


def _lifted(frame: SurfaceFrame, poly: Polygon) -> tuple[np.ndarray, tuple]:
    poly = shapely.geometry.polygon.orient(poly, 1.0)
    outer = frame.to_3d(np.asarray(poly.exterior.coords)[:-1])
    holes = tuple(frame.to_3d(np.asarray(r.coords)[:-1]) for r in poly.interiors)
    return outer, holes


def _flat(poly: Polygon, z: float, up: bool) -> tuple[np.ndarray, tuple]:
    poly = shapely.geometry.polygon.orient(poly, 1.0 if up else -1.0)

    def ring(coords):
        xy = np.asarray(coords)[:-1]
        return np.column_stack([xy, np.full(len(xy), z)])

    return ring(poly.exterior.coords), tuple(ring(r.coords) for r in poly.interiors)


def _plan_section(plans: list[Polygon]) -> Polygon:
    """The union of plan views, with the hairline gaps between roof parts closed.

    Roof pieces of a real model meet within millimetres, not exactly; their plain union
    keeps the gaps as slivers and pin-holes, which EnergyPlus cannot take in a floor.
    """
    if not plans:
        return Polygon()
    merged = unary_union([p.buffer(_GAP_M, join_style="mitre") for p in plans]).buffer(-_GAP_M, join_style="mitre")
    out = []
    for p in _polygons(shapely.set_precision(merged, _GRID_M)):
        holes = [r for r in p.interiors if Polygon(r).area >= MIN_SURFACE_AREA_M2]
        out.append(Polygon(p.exterior, holes))
    return unary_union(out) if out else Polygon()


def convex_pieces(poly: Polygon) -> list[Polygon]:
    """The polygon itself when convex, else triangles (EnergyPlus shades with convex casters only).

    >>> len(convex_pieces(box(0, 0, 2, 1))), len(convex_pieces(Polygon([(0, 0), (2, 0), (2, 2), (1, 2), (1, 1), (0, 1)])))
    (1, 4)
    """
    if not poly.interiors and poly.convex_hull.area - poly.area <= 1e-6 * max(poly.area, 1e-12):
        return [poly]
    rings = [np.asarray(poly.exterior.coords)[:-1]] + [np.asarray(r.coords)[:-1] for r in poly.interiors]
    pts = np.vstack(rings)
    tris = triangulate_polygon(pts, np.cumsum([len(r) for r in rings]))
    return [t for t in (Polygon(pts[tri]) for tri in tris) if t.area > 1e-9]


def split_storeys(shell: BuildingShell, levels: StoreyLevels,
                  party: dict[int, Polygon] | None = None) -> tuple[list[StoreyZone], list[str]]:
    """Cut the shell into one zone per storey (see the module docstring).

    Returns the zones, bottom first, and notes (pieces dropped as too small).
    """
    party = party or {}
    n = levels.n_storeys
    bounds = np.concatenate([[-np.inf], levels.cuts, [np.inf]])
    faces: list[list[ZoneFace]] = [[] for _ in range(n)]
    roof_plans: list[list[Polygon]] = [[] for _ in range(n)]  # plan view of the roof in each band
    notes: list[str] = []
    dropped = 0
    for i, s in enumerate(shell.surfaces):
        frame = surface_frame(s)
        if frame is None:  # horizontal: the whole surface goes to the storey it bounds
            z = float(s.points[:, 2].mean())
            k = 0 if s.kind == "ground" else levels.band_of(z)
            plan = Polygon(s.points[:, :2]).buffer(0)
            for q in convex_pieces(plan):
                outer, holes = _flat(q, z, up=s.kind == "roof")
                faces[k].append(ZoneFace(s.kind, outer, holes, "ground" if s.kind == "ground" else "outdoors", i))
            if s.kind == "roof":
                roof_plans[k].append(plan)
            continue
        poly = Polygon(frame.to_2d(s.points)).buffer(0)
        extent = float(np.abs(frame.to_2d(s.points)).max()) + 1.0
        parts = [(poly, "ground" if s.kind == "ground" else "outdoors")]
        if i in party:
            parts = [(poly.difference(party[i]), "outdoors"), (poly.intersection(party[i]), "adiabatic")]
        z_lo, z_hi = s.points[:, 2].min(), s.points[:, 2].max()
        for k in range(n):
            if bounds[k + 1] <= z_lo + 1e-9 or bounds[k] >= z_hi - 1e-9:
                continue
            band = _band_box(frame, max(bounds[k], z_lo - 1), min(bounds[k + 1], z_hi + 1), extent)
            for part, boundary in parts:
                piece = shapely.set_precision(part.intersection(band), _GRID_M)
                for p in _polygons(piece):
                    if p.area < MIN_SURFACE_AREA_M2:
                        dropped += 1
                        continue
                    if s.kind == "roof":
                        roof_plans[k].append(Polygon(_lifted(frame, p)[0][:, :2]).buffer(0))
                    for q in convex_pieces(p):
                        outer, holes = _lifted(frame, q)
                        faces[k].append(ZoneFace(s.kind, outer, holes, boundary, i))
    for j, z in enumerate(levels.cuts, start=1):  # slab j lies between storeys j-1 and j
        above = [p for k in range(j, n) for p in roof_plans[k]]
        section = _plan_section(above)
        for p in _polygons(section):
            if p.area < MIN_SURFACE_AREA_M2:
                dropped += 1
                continue
            for q in convex_pieces(p):  # both sides of the slab from the same pieces: they pair up
                outer, holes = _flat(q, float(z), up=True)
                faces[j - 1].append(ZoneFace("ceiling", outer, holes, "surface"))
                outer, holes = _flat(q, float(z), up=False)
                faces[j].append(ZoneFace("floor", outer, holes, "surface"))
    if dropped:
        notes.append(f"{dropped} piece(s) under {MIN_SURFACE_AREA_M2} m² left out when cutting storeys")
    zones = []
    for k in range(n):
        zb = levels.z_ground if k == 0 else float(levels.cuts[k - 1])
        zt = shell.z_top if k == n - 1 else float(levels.cuts[k])
        zones.append(StoreyZone(k, zb, zt, tuple(faces[k])))
    empty = [z.index for z in zones if not any(f.kind in ("ground", "floor") for f in z.faces)]
    if empty:
        notes.append(f"storey(s) {empty} have no floor")
    return zones, notes
