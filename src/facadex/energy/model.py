"""A building's storeys, openings and neighbours as a honeybee energy model (→ IDF).

:func:`build_energy_model` turns the storey zones of :mod:`facadex.energy.zoning` into
honeybee ``Room`` objects (one per storey), adds the windows and doors — either the LOD3
openings (:data:`VARIANT_LOD3`: each window's glazed part, the opening shrunk about its
centre to ``glazing_fraction`` of its area, the rest staying wall; doors opaque) or a
window of the baseline WWR on every exterior wall piece (:data:`VARIANT_BASELINE`) — and
the neighbouring buildings as detached shades. Loads, schedules and constructions come
from the :class:`~facadex.energy.programs.Program`; heating and cooling are ideal loads
with no capacity limit, so that the result is the building's demand, not a plant's.

honeybee is imported inside the functions that need it (an optional dependency:
``pip install 'facadex[energy]'``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from shapely import affinity
from shapely.geometry import Polygon, box
from shapely.geometry.polygon import orient

from facadex.energy.shell import BuildingShell, Opening
from facadex.energy.zoning import StoreyZone, ZoneFace, surface_frame, walls_with_frames
from facadex.errors import InputError

__all__ = ["VARIANT_BASELINE", "VARIANT_LOD3", "EnergyModel", "build_energy_model", "host_wall", "require_honeybee",
           "simple_outline"]

VARIANT_BASELINE = "baseline"
VARIANT_LOD3 = "lod3"
TOLERANCE_M = 0.01
_EPLUS_MERGE_M = 0.015  # EnergyPlus merges vertices under 1 cm apart; keep a margin for rounding
_HOST_TOL_M = 0.05  # an opening lies on the wall whose plane is this close


def require_honeybee() -> None:
    """Raise one clear :class:`InputError` when the energy extra is not installed."""
    try:
        import honeybee_energy  # noqa: F401
        import honeybee_energy_standards  # noqa: F401
    except ImportError as exc:
        raise InputError(f"the energy commands need honeybee-energy and its standards ({exc.name} is missing): "
                         "pip install 'facadex[energy]'") from None


@dataclass(frozen=True)
class EnergyModel:
    """A honeybee model and the areas it was built with.

    Attributes
    ----------
    model : honeybee.model.Model
    window_area_m2, door_area_m2, wall_area_m2 : float
        Glazed area, door area, gross exterior wall area (outdoors boundary) in the model.
    floor_area_m2 : float
    notes : tuple of str
    """

    model: object
    window_area_m2: float
    door_area_m2: float
    wall_area_m2: float
    floor_area_m2: float
    notes: tuple[str, ...]


def host_wall(shell: BuildingShell, opening: Opening) -> int | None:
    """Index of the shell wall an opening lies on (plane within 5 cm, centre inside)."""
    best, best_d = None, _HOST_TOL_M
    for i, s, frame in walls_with_frames(shell):
        d = float(np.abs((opening.points - frame.origin) @ frame.normal).max())
        if d > best_d:
            continue
        if Polygon(frame.to_2d(s.points)).buffer(1e-3).contains(Polygon(frame.to_2d(opening.points)).centroid):
            best, best_d = i, d
    return best


def _face3d(points: np.ndarray, holes: Sequence[np.ndarray] = ()):
    from ladybug_geometry.geometry3d import Face3D, Point3D

    pts = [Point3D(*map(float, p)) for p in points]
    hs = [[Point3D(*map(float, p)) for p in h] for h in holes] or None
    return Face3D(pts, holes=hs)


def merge_close_vertices(points: np.ndarray, tol_m: float = _EPLUS_MERGE_M) -> np.ndarray:
    """Drop vertices closer than ``tol_m`` to the next one or to the line through their neighbours.

    >>> merge_close_vertices(np.array([[0, 0, 0], [1, 0, 0], [1, 0.005, 0], [1, 1, 0], [0, 1, 0.]])).shape
    (4, 3)
    """
    pts = np.asarray(points, dtype=np.float64)
    while len(pts) >= 3:
        nxt, prv = np.roll(pts, -1, axis=0), np.roll(pts, 1, axis=0)
        gap = np.linalg.norm(nxt - pts, axis=1)
        chord = nxt - prv
        off = np.linalg.norm(np.cross(pts - prv, chord), axis=1) / np.maximum(np.linalg.norm(chord, axis=1), 1e-12)
        bad = (gap < tol_m) | (off < tol_m)
        if not bad.any():
            break
        pts = np.delete(pts, int(np.argmax(bad)), axis=0)
    return pts


def _clean_face3d(points: np.ndarray, holes: Sequence[np.ndarray] = ()):
    """The face with EnergyPlus's own vertex cleaning done first, or None when nothing is left.

    EnergyPlus deletes vertices within a centimetre of each other or of the line through
    their neighbours, and a surface left with fewer than 3 is a severe error.
    """
    outer = merge_close_vertices(points)
    inner = [h for h in (merge_close_vertices(h) for h in holes) if len(h) >= 3]
    if len(outer) < 3:
        return None
    try:
        face = _face3d(outer, inner)
    except (AssertionError, ValueError, ZeroDivisionError):
        return None
    return face if face.area >= 1e-3 else None


def _sound(face3d) -> bool:
    """Nothing EnergyPlus would merge away (see :func:`merge_close_vertices`)."""
    pts = np.array([(p.x, p.y, p.z) for p in face3d.vertices])
    return len(pts) >= 3 and len(merge_close_vertices(pts)) == len(pts)


def _convex_shades(points: np.ndarray) -> list:
    """A context surface as convex pieces (EnergyPlus flags non-convex shadow casters)."""
    face = _clean_face3d(points)
    if face is None:
        return []
    if face.is_convex:
        return [face]
    from ladybug_geometry.geometry3d import Face3D

    mesh = face.triangulated_mesh3d
    return [Face3D(f) for f in mesh.face_vertices]


def _glazed_outline(frame, opening: Opening) -> Polygon:
    poly = Polygon(frame.to_2d(opening.points)).buffer(0)
    if opening.kind != "window" or opening.glazing_fraction >= 1.0:
        return poly
    k = float(np.sqrt(opening.glazing_fraction))
    return affinity.scale(poly, k, k, origin=poly.centroid)


def build_energy_model(shell: BuildingShell, zones: Sequence[StoreyZone], program, climate_zone: str, *,
                       variant: str, baseline_wwr: float | None = None,
                       shades: Sequence[np.ndarray] = (), identifier: str = "building"):
    """The honeybee model of one building (see the module docstring).

    Parameters
    ----------
    shell, zones
        From :func:`~facadex.energy.shell.read_shell` and
        :func:`~facadex.energy.zoning.split_storeys`.
    program : Program
    climate_zone : str
        ASHRAE climate zone of the weather file (constructions).
    variant : {"baseline", "lod3"}
    baseline_wwr : float
        Window-to-wall ratio of the baseline (default: the program's).
    shades : sequence of (N, 3) arrays
        Neighbouring surfaces that cast shadows.
    """
    from honeybee.altnumber import no_limit
    from honeybee.aperture import Aperture
    from honeybee.boundarycondition import boundary_conditions
    from honeybee.door import Door
    from honeybee.face import Face
    from honeybee.facetype import face_types
    from honeybee.model import Model
    from honeybee.room import Room
    from honeybee.shade import Shade
    from honeybee_energy.hvac.idealair import IdealAirSystem

    if variant not in (VARIANT_BASELINE, VARIANT_LOD3):
        raise InputError(f"variant must be {VARIANT_BASELINE!r} or {VARIANT_LOD3!r}, got {variant!r}")
    wwr = program.default_wwr if baseline_wwr is None else float(baseline_wwr)
    if not 0.0 <= wwr < 1.0:
        raise InputError(f"the baseline WWR must be in [0, 1), got {wwr}")
    hb_program = program.honeybee_program()
    constructions = program.construction_set(climate_zone)
    notes: list[str] = []
    kinds = {"wall": face_types.wall, "roof": face_types.roof_ceiling, "ceiling": face_types.roof_ceiling,
             "ground": face_types.floor, "floor": face_types.floor}

    # openings: per host wall, the 2D outlines of glazed parts and doors
    frames = {}
    per_wall: dict[int, list[tuple[str, Polygon]]] = {}
    if variant == VARIANT_LOD3:
        for o in shell.openings:
            host = host_wall(shell, o)
            if host is None:
                notes.append(f"a {o.kind} of {o.area_m2:.2f} m² lies on no wall of the shell: left out")
                continue
            frame = frames.setdefault(host, surface_frame(shell.surfaces[host]))
            per_wall.setdefault(host, []).append((o.kind, _glazed_outline(frame, o)))

    rooms, n_ap, n_degenerate, n_unsound = [], 0, 0, 0
    window_area = door_area = wall_area = 0.0
    for zone in zones:
        faces = []
        for fi, zf in enumerate(zone.faces):
            geometry = _clean_face3d(zf.points, zf.holes)
            if geometry is None:
                n_degenerate += 1
                continue
            face = Face(f"{identifier}_s{zone.index}_f{fi}", geometry, kinds[zf.kind])
            if zf.boundary == "ground":
                face.boundary_condition = boundary_conditions.ground
            elif zf.boundary == "adiabatic":
                face.boundary_condition = boundary_conditions.adiabatic
            elif zf.boundary == "outdoors":
                face.boundary_condition = boundary_conditions.outdoors
            if zf.kind == "wall" and zf.boundary == "outdoors":
                wall_area += face.area
                if variant == VARIANT_BASELINE and wwr > 0:
                    face.apertures_by_ratio(wwr, TOLERANCE_M)
                    if not all(_sound(a.geometry) for a in face.apertures):
                        face.remove_apertures()  # a sliver of a wall: its window would be degenerate
                        n_unsound += 1
                    window_area += face.aperture_area
                elif zf.source in per_wall:
                    n_ap = _add_openings(face, zf, frames[zf.source], per_wall[zf.source], n_ap, Aperture, Door, _face3d)
                    window_area += sum(a.area for a in face.apertures)
                    door_area += sum(d.area for d in face.doors)
            faces.append(face)
        room = Room(f"{identifier}_storey{zone.index}", faces)
        room.properties.energy.program_type = hb_program
        room.properties.energy.construction_set = constructions
        room.properties.energy.hvac = IdealAirSystem(
            f"{identifier}_ideal{zone.index}", economizer_type="NoEconomizer",
            heating_limit=no_limit, cooling_limit=no_limit)
        room.story = f"storey{zone.index}"
        rooms.append(room)
    if len(rooms) > 1:
        Room.solve_adjacency(rooms, TOLERANCE_M)
    if n_degenerate:
        notes.append(f"{n_degenerate} face(s) degenerate at EnergyPlus's 1 cm tolerance left out")
    if n_unsound:
        notes.append(f"{n_unsound} wall piece(s) too thin for a baseline window left without")
    pieces = [f for p in shades for f in _convex_shades(p)]
    hb_shades = [Shade(f"{identifier}_ctx{i}", f, is_detached=True) for i, f in enumerate(pieces)]
    model = Model(identifier, rooms, orphaned_shades=hb_shades, tolerance=TOLERANCE_M, angle_tolerance=1.0)
    floor = float(sum(r.floor_area for r in rooms))
    return EnergyModel(model, window_area, door_area, wall_area, floor, tuple(notes))


def simple_outline(part: Polygon, within: Polygon) -> Polygon:
    """An opening piece EnergyPlus takes whole: at most 4 vertices, same area.

    EnergyPlus windows have 3 or 4 vertices; honeybee would split an arched or polygonal
    window into triangles (an arch into 9), which doubles the run time. Such a piece
    becomes the rectangle of equal area spanning its bounding box's width, centred in the
    box, unless that rectangle would leave ``within`` (the wall piece) by more than 0.1 %
    of its area; then the piece is kept as it is.

    >>> arch = Polygon([(0, 0), (2, 0), (2, 2), (1.5, 2.6), (1, 2.8), (0.5, 2.6), (0, 2)])
    >>> r = simple_outline(arch, box(-1, -1, 3, 4))
    >>> len(r.exterior.coords) - 1, round(r.area, 6) == round(arch.area, 6)
    (4, True)
    """
    if len(part.exterior.coords) <= 5 or part.interiors:
        return part
    x0, y0, x1, y1 = part.bounds
    h = part.area / (x1 - x0)
    cy = 0.5 * (y0 + y1)
    rect = box(x0, cy - h / 2, x1, cy + h / 2)
    return rect if rect.difference(within).area <= 1e-3 * rect.area else part


def _add_openings(face, zf: ZoneFace, frame, outlines, n_ap: int, Aperture, Door, face3d) -> int:
    """Clip each opening outline to this wall piece and add the pieces as sub-faces."""
    piece = Polygon(frame.to_2d(zf.points), [frame.to_2d(h) for h in zf.holes]).buffer(0)
    for kind, outline in outlines:
        part = piece.intersection(outline)
        for p in getattr(part, "geoms", [part]):
            if not isinstance(p, Polygon) or p.is_empty or p.area < 1e-4:
                continue
            p = orient(simple_outline(p, piece), 1.0)
            pts = frame.to_3d(np.asarray(p.exterior.coords)[:-1])
            if not _sound(face3d(pts)):
                continue  # a sliver cut off at a storey line or a wall's edge: under 1 cm wide
            n_ap += 1
            if kind == "window":
                face.add_aperture(Aperture(f"{face.identifier}_w{n_ap}", face3d(pts)))
            else:
                face.add_door(Door(f"{face.identifier}_d{n_ap}", face3d(pts)))
    return n_ap
