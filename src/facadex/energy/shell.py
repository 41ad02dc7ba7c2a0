"""The envelope of one building as the energy model needs it: surfaces and openings.

:func:`read_shell` takes a building of an LOD3 city model (as ``facadex reconstruct``
writes it: the original LOD2 geometry kept beside an LOD3 geometry with ``Window`` and
``Door`` surfaces) and returns

* the **surfaces** of the LOD2 shell (walls, roofs, ground), in the model's local frame;
  both the baseline and the LOD3 variant of a building share this shell, so the only
  difference between them is the openings;
* the **openings** of the LOD3 geometry: their outline (the hole in the wall, as
  docs/conventions.md defines an opening) and the glazed fraction of it, read from the
  opening's ``facadex_glazing_fraction`` attribute when present, else the default
  (:data:`DEFAULT_GLAZING_FRACTION`).

What EnergyPlus cannot use is mended or left out here, each with a note: repeated and
collinear vertices are removed, non-planar surfaces are split into planar triangles,
surfaces under :data:`MIN_SURFACE_AREA_M2` are dropped (after the closedness check: they
are part of the closed shell, and what they leave open is under a square centimetre wide).
A shell that is not closed (an edge used by one surface only, T-junctions allowed) raises
:class:`ShellError`, so that the batch records the building as skipped with the reason.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from facadex.citymodel.lod import (
    available_lods,
    building_geometries,
    building_ids,
)
from facadex.citymodel.model import CityModel
from facadex.citymodel.triangulate import triangulate_polygon
from facadex.errors import CityModelError, GeometryError
from facadex.geometry.plane import (
    newell_normal,
    plane_basis,
    project_to_plane,
    ring_area_vectors,
)

__all__ = [
    "DEFAULT_GLAZING_FRACTION",
    "MIN_SURFACE_AREA_M2",
    "BuildingShell",
    "Opening",
    "ShellError",
    "ShellSurface",
    "read_shell",
    "read_shells",
    "surface_kind",
]

#: Glazed share of an opening when the model does not say (``facadex_glazing_fraction``):
#: a frame fraction of 25 %, the middle of the 20-30 % usual for timber and PVC windows
#: (ISO 10077-1 takes 30 % as its default frame fraction for the window's U-value).
DEFAULT_GLAZING_FRACTION = 0.75
#: Surfaces smaller than this are dropped (EnergyPlus warns on, and mis-handles, slivers).
MIN_SURFACE_AREA_M2 = 0.01
#: Largest distance (m) of a vertex from its surface's plane before the surface is split
#: into triangles (EnergyPlus checks planarity and warns above a few millimetres).
PLANARITY_TOL_M = 0.01
_WELD_M = 1e-3  # vertices closer than this are one vertex (for the closedness check)

_WALL = {"WallSurface", "OuterWallSurface", "InteriorWallSurface", "ClosureSurface"}
_ROOF = {"RoofSurface", "OuterCeilingSurface"}
_GROUND = {"GroundSurface", "OuterFloorSurface", "FloorSurface"}
_OPENING = {"Window": "window", "Door": "door"}


class ShellError(CityModelError):
    """A building whose envelope cannot become an energy model (not closed, no surfaces)."""


@dataclass(frozen=True)
class ShellSurface:
    """One planar surface of the envelope.

    Attributes
    ----------
    kind : {"wall", "roof", "ground"}
    points : (N, 3) float64
        The outer ring in the local frame, counter-clockwise seen from outside.
    """

    kind: str
    points: np.ndarray

    @property
    def area_m2(self) -> float:
        return float(np.linalg.norm(ring_area_vectors(self.points, np.array([0]))[0]))

    @property
    def normal(self) -> np.ndarray:
        return newell_normal(self.points)


@dataclass(frozen=True)
class Opening:
    """A window or door of the LOD3 model.

    Attributes
    ----------
    kind : {"window", "door"}
    points : (N, 3) float64
        The opening's outline (the hole in the wall) in the local frame.
    glazing_fraction : float
        Glazed share of the opening's area, in [0, 1].
    glazing_from_attribute : bool
        True when the fraction came from the opening's ``facadex_glazing_fraction``.
    """

    kind: str
    points: np.ndarray
    glazing_fraction: float
    glazing_from_attribute: bool

    @property
    def area_m2(self) -> float:
        return float(np.linalg.norm(ring_area_vectors(self.points, np.array([0]))[0]))


@dataclass(frozen=True)
class BuildingShell:
    """The envelope of one building and what was mended on the way.

    Attributes
    ----------
    building_id : str
    surfaces : tuple of ShellSurface
    openings : tuple of Opening
    attributes : dict
        The building's CityJSON attributes (storey count and height are read from them).
    lod : str
        The LOD of the shell's surfaces.
    notes : tuple of str
        One line per mended or dropped surface.
    """

    building_id: str
    surfaces: tuple[ShellSurface, ...]
    openings: tuple[Opening, ...]
    attributes: dict
    lod: str
    notes: tuple[str, ...] = ()

    def area_of(self, kind: str) -> float:
        """Total area (m²) of the surfaces of one kind."""
        return float(sum(s.area_m2 for s in self.surfaces if s.kind == kind))

    @property
    def z_ground(self) -> float:
        return float(min(s.points[:, 2].min() for s in self.surfaces))

    @property
    def z_top(self) -> float:
        return float(max(s.points[:, 2].max() for s in self.surfaces))


def surface_kind(semantic_type: str | None, normal: np.ndarray) -> str | None:
    """``"wall"``, ``"roof"``, ``"ground"``, an opening kind, or None (not envelope).

    Semantics decide; surfaces without them are classified by their normal.

    >>> surface_kind("RoofSurface", np.array([0, 0, 1.0])), surface_kind(None, np.array([0, 0, -1.0]))
    ('roof', 'ground')
    """
    if semantic_type in _WALL:
        return "wall"
    if semantic_type in _ROOF:
        return "roof"
    if semantic_type in _GROUND:
        return "ground"
    if semantic_type in _OPENING:
        return _OPENING[semantic_type]
    if semantic_type is not None and semantic_type.startswith("+"):
        return None  # an extension's surface type: not part of the envelope
    if abs(normal[2]) < 0.1:
        return "wall"
    return "roof" if normal[2] > 0 else "ground"


def _iter_surfaces(geom: dict) -> Iterator[tuple[list, dict | None]]:
    """(rings, semantic surface or None) of every surface of a CityJSON geometry."""
    depth = {"MultiSurface": 1, "CompositeSurface": 1, "Solid": 2, "MultiSolid": 3, "CompositeSolid": 3}[geom["type"]]
    sem = geom.get("semantics") or {}
    table = sem.get("surfaces") or []

    def walk(node, values, d):
        if d == 0:
            idx = values if isinstance(values, int) else None
            yield node, (table[idx] if idx is not None and idx < len(table) else None)
            return
        for i, child in enumerate(node):
            sub = values[i] if isinstance(values, list) and i < len(values) else None
            yield from walk(child, sub, d - 1)

    yield from walk(geom.get("boundaries") or [], sem.get("values"), depth)


def _clean_ring(points: np.ndarray) -> np.ndarray:
    """Drop repeated and collinear vertices (they make EnergyPlus warn or fail)."""
    pts = points
    for _ in range(len(points)):
        if len(pts) < 3:
            return pts
        nxt = np.roll(pts, -1, axis=0)
        prv = np.roll(pts, 1, axis=0)
        a, b = pts - prv, nxt - pts
        cross = np.linalg.norm(np.cross(a, b), axis=1)
        span = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
        bad = (np.linalg.norm(a, axis=1) < _WELD_M) | (cross <= 1e-9 + 1e-6 * span)
        if not bad.any():
            return pts
        pts = np.delete(pts, int(np.argmax(bad)), axis=0)
    return pts


def _planar_pieces(ring: np.ndarray, holes: list[np.ndarray]) -> tuple[list[np.ndarray], str | None]:
    """The ring as one planar polygon, or as triangles when it is not planar.

    Holes of an LOD2 surface are not expected (LOD3 holes are the openings, read apart); a
    surface with holes is triangulated so that no area is lost or added.
    """
    normal = newell_normal(ring)
    dist = np.abs((ring - ring.mean(axis=0)) @ normal)
    if dist.max() <= PLANARITY_TOL_M and not holes:
        return [ring], None
    pts = np.vstack([ring, *holes]) if holes else ring
    ends = np.cumsum([len(ring)] + [len(h) for h in holes])
    e1, e2 = plane_basis(normal)
    tris = triangulate_polygon(project_to_plane(pts, pts[0], e1, e2), ends)
    pieces = [pts[t][::1] for t in tris]
    # keep each triangle's winding with the surface's normal
    pieces = [p if np.dot(ring_area_vectors(p, np.array([0]))[0], normal) > 0 else p[::-1] for p in pieces]
    why = "non-planar" if dist.max() > PLANARITY_TOL_M else "with holes"
    return pieces, f"a {why} surface split into {len(pieces)} triangles"


def _check_closed(surfaces: list[ShellSurface]) -> int:
    """Number of edges used by exactly one surface (0 for a closed shell).

    Vertices are welded at 1 mm. Edges split by a T-junction (a vertex of one surface on an
    edge of its neighbour) would count as open; the pieces of a split edge are matched by
    projecting every vertex onto the open edges first.
    """
    pts = np.vstack([s.points for s in surfaces])
    key = np.round(pts / _WELD_M).astype(np.int64)
    _, ids = np.unique(key, axis=0, return_inverse=True)
    ids = ids.reshape(-1)
    edges: dict[tuple[int, int], int] = {}
    start = 0
    for s in surfaces:
        n = len(s.points)
        ring = ids[start:start + n]
        start += n
        for a, b in zip(ring, np.roll(ring, -1)):
            if a != b:
                k = (min(a, b), max(a, b))
                edges[k] = edges.get(k, 0) + 1
    open_edges = [k for k, c in edges.items() if c == 1]
    if not open_edges:
        return 0
    # T-junctions: an open edge whose length is covered by other open edges along it is closed
    uniq = np.zeros((ids.max() + 1, 3))
    uniq[ids] = pts
    a = uniq[np.array([e[0] for e in open_edges])]
    b = uniq[np.array([e[1] for e in open_edges])]
    tol = 5 * _WELD_M
    remaining = 0
    for i in range(len(open_edges)):
        d = b[i] - a[i]
        length = float(np.linalg.norm(d))
        off_a = np.linalg.norm(np.cross(a - a[i], d), axis=1) / length
        off_b = np.linalg.norm(np.cross(b - a[i], d), axis=1) / length
        along = (off_a < tol) & (off_b < tol)
        along[i] = False
        t = np.sort(np.stack([(a[along] - a[i]) @ d, (b[along] - a[i]) @ d], axis=1) / (length * length), axis=1)
        covered = float(np.sum(np.clip(t[:, 1], 0, 1) - np.clip(t[:, 0], 0, 1))) * length
        if covered < length - tol:
            remaining += 1
    return remaining


def _lod3_geometries(model: CityModel, building_id: str) -> list[tuple[str, int]]:
    lods = [lod for lod in available_lods(model, building_id) if lod.startswith("3")]
    if not lods:
        return []
    return building_geometries(model, building_id, lod=lods[-1])


def _lod2_geometries(model: CityModel, building_id: str) -> tuple[list[tuple[str, int]], str]:
    lods = [lod for lod in available_lods(model, building_id) if lod[:1] in ("1", "2")]
    if not lods:
        raise ShellError(f"building {building_id!r} has no LOD1/LOD2 geometry to build the energy model's shell from")
    for preferred in ("2.2", "1.3", "1.2"):
        if preferred in lods:
            return building_geometries(model, building_id, lod=preferred), preferred
    return building_geometries(model, building_id, lod=lods[-1]), lods[-1]  # the highest LOD1/LOD2


def read_shell(model: CityModel, building_id: str, *,
               default_glazing_fraction: float = DEFAULT_GLAZING_FRACTION) -> BuildingShell:
    """The energy-model envelope of one building (see the module docstring).

    Raises
    ------
    ShellError
        No LOD1/LOD2 geometry, no envelope surface left, or a shell that is not closed.
    """
    if not 0.0 <= default_glazing_fraction <= 1.0:
        raise CityModelError(f"the default glazing fraction must be in [0, 1], got {default_glazing_fraction}")
    vl = model.vertices_local
    objects = model.city_objects
    notes: list[str] = []
    surfaces: list[ShellSurface] = []
    geoms, lod = _lod2_geometries(model, building_id)
    for oid, gi in geoms:
        for rings, sem in _iter_surfaces(objects[oid]["geometry"][gi]):
            outer = _clean_ring(vl[np.asarray(rings[0], dtype=np.int64)])
            holes = [_clean_ring(vl[np.asarray(r, dtype=np.int64)]) for r in rings[1:]]
            holes = [h for h in holes if len(h) >= 3]
            if len(outer) < 3:
                notes.append(f"{oid}: a degenerate surface (fewer than 3 distinct vertices) dropped")
                continue
            try:
                normal = newell_normal(outer)
            except GeometryError:
                notes.append(f"{oid}: a surface without area dropped")
                continue
            kind = surface_kind((sem or {}).get("type"), normal)
            if kind not in ("wall", "roof", "ground"):
                continue
            pieces, why = _planar_pieces(outer, holes)
            if why:
                notes.append(f"{oid}: {why}")
            surfaces.extend(ShellSurface(kind, p) for p in pieces)
    if not surfaces:
        raise ShellError(f"building {building_id!r} has no wall, roof or ground surface")
    n_open = _check_closed(surfaces)  # before slivers are dropped: they are part of the closed shell
    kept = [s for s in surfaces if s.area_m2 >= MIN_SURFACE_AREA_M2]
    if len(kept) < len(surfaces):
        small = [s for s in surfaces if s.area_m2 < MIN_SURFACE_AREA_M2]
        notes.append(f"{len(small)} surface(s) under {MIN_SURFACE_AREA_M2} m² dropped (too small for EnergyPlus; "
                     f"{sum(s.area_m2 for s in small) * 1e4:.0f} cm² in all)")
    surfaces = kept
    if not surfaces:
        raise ShellError(f"building {building_id!r} has only surfaces under {MIN_SURFACE_AREA_M2} m²")
    if n_open:
        raise ShellError(f"building {building_id!r}: the LOD{lod} shell is not closed ({n_open} open edge(s)); "
                         "an energy zone needs a closed volume (repair it, e.g. with val3dity's report)")
    openings: list[Opening] = []
    for oid, gi in _lod3_geometries(model, building_id):
        for rings, sem in _iter_surfaces(objects[oid]["geometry"][gi]):
            kind = _OPENING.get((sem or {}).get("type"))
            if kind is None:
                continue
            ring = _clean_ring(vl[np.asarray(rings[0], dtype=np.int64)])
            if len(ring) < 3:
                notes.append(f"{oid}: a degenerate {kind} dropped")
                continue
            frac = (sem or {}).get("facadex_glazing_fraction")
            from_attr = isinstance(frac, (int, float)) and 0.0 <= float(frac) <= 1.0
            if frac is not None and not from_attr:
                notes.append(f"{oid}: facadex_glazing_fraction {frac!r} is not in [0, 1]; default used")
            openings.append(Opening(kind, ring, float(frac) if from_attr else default_glazing_fraction, bool(from_attr)))
    return BuildingShell(building_id, tuple(surfaces), tuple(openings), dict(objects[building_id].get("attributes") or {}),
                         lod, tuple(notes))


def read_shells(model: CityModel, *, default_glazing_fraction: float = DEFAULT_GLAZING_FRACTION
                ) -> tuple[dict[str, BuildingShell], dict[str, str]]:
    """The shells of every building of the model, and why the others have none.

    Returns ``(shells by building id, reason by building id)``; a building is in one of them.
    """
    shells: dict[str, BuildingShell] = {}
    reasons: dict[str, str] = {}
    for b in building_ids(model):
        try:
            shells[b] = read_shell(model, b, default_glazing_fraction=default_glazing_fraction)
        except ShellError as exc:
            reasons[b] = str(exc)
    return shells, reasons
